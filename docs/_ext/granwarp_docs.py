"""The pages' generated parts, made from the code at build time so that they cannot drift from it.

A page asks for one with a line of its own, an HTML comment (invisible where the Markdown is read
elsewhere, such as on GitHub)::

    <!-- generated: NAME -->

and the `source-read` event replaces that line with Markdown made from the code:

- ``commands``: every command of the Typer app (``granwarp.cli.main``), with its help text and every
  argument and option, read from the Click command Typer builds (what ``granwarp CMD --help`` prints);
- ``scene-keys``: every key a scene file may hold, with its type and default as the validator
  (``granwarp.scene.scene_from_dict``) reads them, what it allows, and its meaning from the schema in
  the module docstring of ``granwarp/scene.py``; a key the validator reads that the schema does not
  describe, or the reverse, is a build warning (an error under ``-W``);
- ``scenes``: the built-in scenes with their descriptions;
- ``outputs``: every variable of every kind of file granwarp writes (summary, response, compare,
  sweep, study), with its dimensions, units and meaning (its ``long_name``), from small runs made at
  build time, each file written by the function its command calls and read back;
- ``variables``: every variable and coordinate of the table in ``granwarp/stats/variables.py`` (the one
  place that gives each its unit, short name and description; the file writers read it), with its CF
  ``units``, its ``granwarp_units`` and how its standard error is estimated;
- ``api``: an autodoc entry for every name ``granwarp.__all__`` exports;
- ``modules``: every module of the package with the first sentence of its docstring.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import re
import tempfile
from functools import cache

from sphinx.util import logging

logger = logging.getLogger(__name__)
MARK = re.compile(r"^<!-- generated: ([a-z-]+) -->\s*$", re.MULTILINE)


def _cell(text) -> str:
    """Text for a Markdown table cell (pipes escaped, one line)."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _text(text) -> str:
    """Plain text (a help string, a docstring's sentence) for Markdown: rich's escapes undone, and <, *
    and _ escaped outside code spans."""
    parts = re.split(r"(`[^`]*`)", str(text).replace("\\[", "["))
    for i in range(0, len(parts), 2):
        for c in "<*_":
            parts[i] = parts[i].replace(c, "\\" + c)
    return "".join(parts)


def _code(text) -> str:
    text = str(text)
    return f"``{text}``" if "`" in text else f"`{text}`"


# ---- commands ---------------------------------------------------------------------------------------


def _kind(p) -> str:
    """What an option takes: flag, its metavar, or its type's name (Click's `type`, or what the Typer
    that vendors its own Click gives)."""
    if getattr(p, "is_flag", False):
        return "flag"
    if p.metavar:
        return p.metavar
    if getattr(p, "type", None) is not None:
        return p.type.name.upper()
    try:
        return str(p.bare_type()).upper()
    except Exception:  # noqa: BLE001  (a Typer or Click that has neither)
        return "VALUE"


def commands_md() -> str:
    import typer.main

    from granwarp.cli.main import app

    root = typer.main.get_command(app)
    out = []

    # duck-typed: Typer builds its commands on the Click it vendors (typer._click), not on `click`
    def walk(cmd, path: list[str]):
        if hasattr(cmd, "commands"):
            for name in sorted(cmd.commands):
                walk(cmd.commands[name], [*path, name])
            return
        ctx = cmd.make_context(" ".join(path), [], resilient_parsing=True)
        usage = " ".join(cmd.collect_usage_pieces(ctx))
        out.append(f"### `{' '.join(path)}`\n")
        out.append(f"```text\n{' '.join(path)} {usage}\n```\n")
        out.append(_text(inspect.cleandoc(cmd.help or "")) + "\n")
        rows = []
        for p in cmd.params:
            if p.param_type_name == "argument":
                name = getattr(p, "human_readable_name", p.name.upper())
                kind = "argument"
            else:
                if getattr(p, "hidden", False):
                    continue
                name = ", ".join(p.opts + p.secondary_opts)
                kind = _kind(p)
            default = p.default
            shown = "" if default in (None, False, ()) or callable(default) else _code(default)
            meaning = _text(getattr(p, "help", "") or "")
            rows.append(f"| {_cell(_code(name))} | {_cell(kind)} | {_cell(shown)} | {_cell(meaning)} |")
        out.append("| argument or option | value | default | meaning |\n|---|---|---|---|")
        out.append("\n".join(rows) + "\n")

    walk(root, ["granwarp"])
    return "\n".join(out)


# ---- scene keys -------------------------------------------------------------------------------------


def _schema_from_docstring(doc: str) -> dict[str, str]:
    """key (dotted) -> the meaning the schema block of scene.py's docstring gives it."""
    meanings: dict[str, list[str]] = {}
    section, last = "", None
    for line in doc.split("Schema", 1)[1].splitlines():
        s = line.strip()
        m = re.match(r"^\[(\w+)\]\s*(#\s*(.*))?$", s)
        if m:
            section, last = m.group(1), None
            if m.group(3):
                meanings[f"[{section}]"] = [m.group(3)]
                last = f"[{section}]"
            continue
        m = re.match(r"^(\w+)\s*=\s*(.*?)\s*(#\s*(.*))?$", s)
        if m:
            last = f"{section}.{m.group(1)}" if section else m.group(1)
            meanings[last] = [m.group(4) or ""]
            continue
        m = re.match(r"^#\s*(.*)$", s)
        if m and last:
            meanings[last].append(m.group(1))
    return {k: " ".join(v).strip() for k, v in meanings.items()}


def _type_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {bool: "boolean", int: "integer", float: "number", str: "string", list: "list"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


@cache
def scene_keys() -> list[tuple[str, str, object, str, str]]:
    """(key, type, default, allowed, meaning) of every scene key, in the order the validator reads them."""
    import granwarp.scene as S
    from granwarp.observables import REGISTRY

    calls: dict[str, tuple] = {}

    class Recorder(S._Checker):
        def get(self, key, default, kind, rule=None, allowed=""):
            calls.setdefault(key, (kind, default, allowed))
            return super().get(key, default, kind, rule, allowed)

    saved = S._Checker
    S._Checker = Recorder
    try:
        S.scene_from_dict({"name": "schema", "rows": 10})
        S.scene_from_dict({"name": "schema", "rows": 10, "geometry": "layer", "layer": {"width": 8}})
    finally:
        S._Checker = saved
    schema = _schema_from_docstring(S.__doc__)
    owner = {}
    for o in REGISTRY:
        for k in o.scene_keys:
            owner[f"observables.{k}"] = o
        for k in o.section_keys:
            owner[f"{o.section}.{k}"] = o
    from granwarp import model

    components = {k: c for c in model.REGISTRY for k in c.scene_keys}
    rows = []
    for key, (kind, default, allowed) in calls.items():
        meaning = schema.get(key, "")
        o = owner.get(key)
        if o is not None and not meaning:
            if key == f"observables.{o.flag}":
                meaning = f"switches on the {o.name} observable ([model](model.md), section 5)"
            else:
                meaning = f"a parameter of the {o.name} observable ([model](model.md), section 5)"
        if not meaning and key in components:
            c = components[key]
            meaning = f"a parameter of the {c.name} {c.kind} component ([model](model.md))"
        if not meaning:
            logger.warning(
                f"scene key {key!r} is read by granwarp/scene.py but its docstring's schema does not describe it",
                type="granwarp",
                subtype="schema",
            )
        rows.append((key, _type_name(kind), default, allowed, meaning))
    known = set(calls) | {k for k in schema if k.startswith("[")}
    for key in schema:
        if key not in known and not key.startswith("sweep"):
            logger.warning(
                f"granwarp/scene.py's docstring describes scene key {key!r}, which the validator does not read",
                type="granwarp",
                subtype="schema",
            )
    return rows


def _default_text(key: str, default) -> str:
    if key in ("name", "rows"):
        return "required"
    if default is None:
        return ""
    if isinstance(default, bool):
        return _code("true" if default else "false")
    if isinstance(default, str):
        return _code(f'"{default}"')
    if isinstance(default, (list, tuple)):
        return _code("[" + ", ".join(map(str, default)) + "]") if default else ""
    return _code(default)


def scene_keys_md() -> str:
    import granwarp.scene as S

    out = []
    section = None
    for key, kind, default, allowed, meaning in scene_keys():
        sec = key.rpartition(".")[0]
        if sec != section:
            section = sec
            title = f"`[{sec}]`" if sec else "top level"
            intro = _schema_from_docstring(S.__doc__).get(f"[{sec}]", "")
            out.append(f"\n### {title}\n")
            if intro:
                out.append(_text(intro[0].upper() + intro[1:]).rstrip(":") + ".\n")
            out.append("| key | type | default | allowed | meaning |\n|---|---|---|---|---|")
        name = key.rpartition(".")[2]
        out.append(
            f"| {_cell(_code(name))} | {_cell(kind)} | {_cell(_default_text(key, default))} "
            f"| {_cell(_text(allowed))} | {_cell(_text(meaning))} |"
        )
    out.append("\n### `[sweep]`\n")
    out.append(
        'Any of these keys (dotted, as `"angles.max_deg"`) mapped to a list of values; every '
        "combination is a sub-run. The keys that can be swept: "
        + ", ".join(_code(k) for k in sorted(S._sweepable()))
        + ".\n"
    )
    return "\n".join(out) + "\n"


def scenes_md() -> str:
    from granwarp import builtin_scene_names, load_scene
    from granwarp.scene import DEFAULT_SCENE

    out = ["| scene | rows | piles | what it is for |", "|---|---|---|---|"]
    for name in builtin_scene_names():
        s = load_scene(name)
        mark = " (default)" if name == DEFAULT_SCENE else ""
        out.append(f"| {_code(name)}{mark} | {s.rows} | {s.runs} | {_cell(_text(s.description))} |")
    return "\n".join(out) + "\n"


# ---- outputs ----------------------------------------------------------------------------------------

# the small runs whose tables the outputs reference lists: every observable on, a stored network
_ALL = """name = "all"
rows = 12
runs = 2
[observables]
stress = true
force_distribution = true
chains = true
fabric = true
per_pile = true
network_piles = 1
"""
_RESPONSE = """name = "response"
rows = 12
runs = 2
[observables]
depths = [6, 12]
[response]
forces = [0.1, 1.0]
depth = 3
"""
_SWEEP = _ALL.replace('name = "all"', 'name = "sweep"') + "[sweep]\nrows = [10, 12]\n"


def _text_attr(ds, key: str) -> str:
    v = ds.attrs.get(key, "")
    return v.decode("ascii", "replace") if isinstance(v, bytes) else str(v)


def _file_entries(path) -> tuple[list, list, dict]:
    """(coordinates, variables, attributes) of the root of a file granwarp wrote, as the file holds
    them: each entry (name, dims, attrs), a coordinate being a dimension scale or a name the root's
    `coordinates` attribute lists."""
    import h5py

    def text(v):
        return v.decode() if isinstance(v, bytes) else v

    coords, variables = [], []
    with h5py.File(path, "r") as f:
        attrs = {k: text(v) for k, v in f.attrs.items()}
        listed = {c for ds in f.values() if isinstance(ds, h5py.Dataset) for c in _text_attr(ds, "coordinates").split()}
        for name, ds in f.items():
            if not isinstance(ds, h5py.Dataset) or _text_attr(ds, "NAME").startswith("This is a netCDF dimension"):
                continue  # a text's _strlen: a netCDF dimension, not a variable
            dims = (name,) if ds.is_scale else tuple(d[0].name.rsplit("/", 1)[-1] for d in ds.dims if len(d))
            a = {k: text(v) for k, v in ds.attrs.items() if k in ("units", "granwarp_units", "long_name")}
            (coords if ds.is_scale or name in listed else variables).append((name, dims, a))
    return coords, variables, attrs


@cache
def output_tables() -> list[tuple[str, str, tuple]]:
    """(kind of file, the commands that write it, its entries): small runs on the CPU, each file written
    by the function its command calls, into a temporary folder, and read back."""
    from pathlib import Path

    import granwarp as gw
    from granwarp.io.summary import write_sweep
    from granwarp.workflows.compare import compare
    from granwarp.workflows.study import accuracy_study, write_study

    here = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)  # a run never writes into the source tree
        try:
            res = gw.simulate(gw.parse_scene(_ALL), workers=1)
            gw.write_summary("summary.h5", res)
            gw.write_response("response.h5", gw.simulate_response(gw.parse_scene(_RESPONSE), workers=1))
            scene = gw.load_scene("compare-quick").with_overrides(rows=12, runs=2, workers=1)
            vec, _q, extra, coords, attrs = compare(scene)
            gw.write_summary("compare.h5", vec, extra=extra, extra_coords=coords, extra_attrs=attrs)
            write_sweep("sweep.h5", [("sweep_000", res, {"sweep_rows": 10}), ("sweep_001", res, {"sweep_rows": 12})])
            # 100 rows: stress windows inside and outside the inner region, so every study observable
            study_scene = gw.load_scene("study-quick").with_overrides(rows=100, workers=1)
            study = accuracy_study(study_scene, sizes=(2, 4), tolerances=(1e-12, 1e-6))
            [study_file, *_] = write_study(study, "study")[0]
            files = {
                k: _file_entries(Path(tmp) / f)
                for k, f in (
                    ("summary", "summary.h5"),
                    ("response", "response.h5"),
                    ("compare", "compare.h5"),
                    ("sweep", "sweep.h5"),
                    ("study", study_file),
                )
            }
        finally:
            os.chdir(here)
    return [
        ("summary", "`granwarp simulate`, `gw.write_summary`", files["summary"]),
        ("response", "`granwarp response`, `gw.write_response`", files["response"]),
        ("compare", "`granwarp compare`", files["compare"]),
        (
            "sweep",
            "`granwarp simulate` of a scene with a `[sweep]` (the root; each group is a summary)",
            files["sweep"],
        ),
        ("study", "`granwarp study accuracy`", files["study"]),
    ]


def _units(attrs: dict) -> str:
    u = attrs.get("granwarp_units", attrs.get("units", ""))
    return _code(u) if u else ""


def _row(name, dims, attrs) -> str:
    shown = ", ".join(dims) if dims else "(scalar)"
    return f"| {_code(name)} | {_cell(shown)} | {_units(attrs)} | {_cell(_text(attrs.get('long_name', '')))} |"


def outputs_md() -> str:
    out = []
    for kind, writer, (coords, variables, attrs) in output_tables():
        out.append(f"\n### The {kind} file\n")
        out.append(f"Written by {writer}; its attribute `granwarp_file` is `{attrs.get('granwarp_file', kind)}`.\n")
        if coords:
            out.append("Coordinates:\n\n| coordinate | dims | unit | long_name |\n|---|---|---|---|")
            out += [_row(*c) for c in coords] + [""]
        if variables:
            out.append("Variables (a `NAME_se` beside `NAME` is its standard error):\n")
            out.append("| variable | dims | unit | long_name |\n|---|---|---|---|")
            out += [_row(*v) for v in variables] + [""]
    return "\n".join(out) + "\n"


# ---- variables -------------------------------------------------------------------------------------


def _base_name(name: str) -> str:
    """The entry of the variables page a file's variable is listed under: its own, NAME's for NAME_se,
    its family's (PART_fit_A) for a name made from a part; NAME? for one the table lacks."""
    from granwarp.stats.variables import COORDINATES, FAMILIES, VARIABLES

    if name in COORDINATES or name in VARIABLES:
        return name
    if name.endswith("_se") and not (base := _base_name(name[:-3])).endswith("?"):
        return base
    for pattern, _ in FAMILIES:
        if re.fullmatch(pattern, name):
            return _family_name(pattern)
    return name + "?"


def _family_name(pattern: str) -> str:
    return re.sub(r"\(\?P<part>[^)]*\)", "PART", pattern)


def _units_cells(m) -> str:
    from granwarp.stats.variables import cf_units

    if m.units is None:
        return "(none) | (none)"
    if m.units == "{unit}":
        return "1 | PART's"
    return f"{_code(cf_units(m.units))} | {_code(m.units)}"


def _entry(name: str, m, extra: str = "") -> str:
    long_name, description = (t.replace("{part}", "PART") for t in (m.long_name, m.description + extra))
    return f"| {_code(name)} | {_units_cells(m)} | {_cell(_text(long_name))} | {_cell(_text(description))} |"


def variables_md() -> str:
    from granwarp.stats.variables import COORDINATES, FAMILIES, VARIABLES

    head = "| name | units | granwarp_units | long_name | description |\n|---|---|---|---|---|"
    out = ["\n## Coordinates\n", head]
    for name, (m, axis) in COORDINATES.items():
        out.append(_entry(name, m, f" (CF axis {axis})" if axis else ""))
    out += ["\n## Variables\n", "A `NAME_se` beside `NAME` is its standard error: the error column says how it is estimated.\n"]
    out.append("| name | units | granwarp_units | long_name | description | standard error |\n|---|---|---|---|---|---|")
    for name, m in VARIABLES.items():
        out.append(_entry(name, m) + f" {_cell(_text(m.error))} |")
    out += ["\n## Names made from a part\n", "PART is the name of another variable, a fitted constant or a scene key.\n", head]
    for pattern, m in FAMILIES:
        out.append(_entry(_family_name(pattern), m))
    return "\n".join(out) + "\n"


# ---- API and modules --------------------------------------------------------------------------------


def api_md() -> str:
    import granwarp

    out = []
    for name in granwarp.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(granwarp, name)
        if inspect.isclass(obj):
            directive = "autoexception" if issubclass(obj, BaseException) else "autoclass"
            rst = f".. {directive}:: granwarp.{name}\n   :members:\n"
        elif callable(obj):
            rst = f".. autofunction:: granwarp.{name}\n"
        else:
            rst = f".. py:data:: granwarp.{name}\n   :value: {obj!r}\n"
        out.append(f"```{{eval-rst}}\n{rst}```\n")
    return "\n".join(out)


def _first_sentence(doc: str | None) -> str:
    if not doc:
        return ""
    para = " ".join(doc.strip().split("\n\n")[0].split())
    m = re.match(r"(.+?[.:;])(\s|$)", para)
    return (m.group(1) if m else para).rstrip(":;")


def modules_md() -> str:
    import granwarp
    import granwarp.cli

    infos = [
        *pkgutil.walk_packages(granwarp.__path__, "granwarp."),
        *pkgutil.walk_packages(granwarp.cli.__path__, "granwarp.cli."),
    ]
    out = []
    layers = ["core", "model", "kernels", "stats", "observables", "scene", "scenes", "engine", "io", "workflows", "cli"]

    def order(name: str):
        part = name.split(".")[1]
        return (layers.index(part) if part in layers else len(layers), name)

    for info in sorted({i.name: i for i in infos}.values(), key=lambda i: order(i.name)):
        if info.ispkg:
            continue
        mod = importlib.import_module(info.name)
        out.append(f"- `{info.name}`: {_text(_first_sentence(mod.__doc__))}")
    return "\n".join(out) + "\n"


GENERATORS = {
    "commands": commands_md,
    "scene-keys": scene_keys_md,
    "scenes": scenes_md,
    "outputs": outputs_md,
    "variables": variables_md,
    "api": api_md,
    "modules": modules_md,
}


def _source_read(app, docname, source):
    def replace(m):
        name = m.group(1)
        if name not in GENERATORS:
            logger.warning(f"{docname}: no generator {name!r} (known: {', '.join(GENERATORS)})", type="granwarp")
            return m.group(0)
        return GENERATORS[name]()

    source[0] = MARK.sub(replace, source[0])


def _clean_rst(text: str) -> bool:
    """Whether `text` parses as reStructuredText without a warning (docutils alone, Sphinx's roles unknown)."""
    import io

    from docutils import nodes
    from docutils.core import publish_doctree

    tree = publish_doctree(
        text, settings_overrides={"report_level": 2, "halt_level": 5, "warning_stream": io.StringIO()}
    )
    messages = [*tree.findall(nodes.system_message), *getattr(tree, "transform_messages", [])]
    return not any(m["level"] >= 2 for m in messages) and not any(True for _ in tree.findall(nodes.problematic))


_ORIGINAL: dict[str, list[str]] = {}
_TYPE = re.compile(r"^[\w.\[\], |]+$")


def _keep_original(app, what, name, obj, options, lines):
    """Before napoleon: the docstring as written."""
    _ORIGINAL[name] = list(lines)


def _process_docstring(app, what, name, obj, options, lines):
    """After napoleon. granwarp's docstrings are plain text, not Google style: where napoleon took a
    property's first words for its type ("Depths (1 .. rows) where ...: ..."), the docstring is taken as
    written; one that is not clean reStructuredText is shown as it is written (its first paragraph as
    text where that paragraph is clean, the rest as a literal block), so that the API reference renders
    every docstring without a warning."""
    for line in lines:
        m = re.match(r"^\s*:r?type(?: \w+)?: (.*)$", line)
        if m and not _TYPE.match(m.group(1).strip()):
            lines[:] = _ORIGINAL.get(name, lines)
            break
    text = "\n".join(lines)
    if not text.strip() or _clean_rst(text):
        return
    first = []
    while lines and lines[0].strip():
        first.append(lines.pop(0))
    if not _clean_rst("\n".join(first)):
        lines[:0], first = first, []
    while lines and not lines[0].strip():
        lines.pop(0)
    body = [f"   {line}" if line.strip() else "" for line in lines]
    lines[:] = [*first, *([""] if first else []), "::", "", *body, ""] if body else first


def setup(app):
    app.connect("source-read", _source_read)
    app.connect("autodoc-process-docstring", _keep_original, priority=100)
    app.connect("autodoc-process-docstring", _process_docstring, priority=900)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
