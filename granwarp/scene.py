"""The scene schema: a TOML description of a run, validated into a `Scene`.

Every problem gets one message that names its key and what is allowed; unknown keys are errors.
A Scene turns into a `Plan` (what the kernels are built with) and `Params` (runtime numbers).

Schema (defaults in brackets):

    name = "pile-400"                 # required: letters, digits, '-', '_', '.'
    description = ""                  # free text (stored in the summary: at most 65536 characters, no NUL)
    model = "vector"                  # "vector" (Narayan's model) | "q" (the scalar q-model, docs/model.md section 6)
    geometry = "pile"                 # "pile" | "layer"
    rows = 400                        # required, >= 1
    runs = 16                         # number of piles (ensemble size) [16]
    seed = 0                          # 0 .. 2**32 - 1 [0]
    weight = 1.0                      # W, grain weight > 0 [1.0]

    [angles]                          # bond angles below the horizontal, degrees
    min_deg = 30.0                    # 0 < min_deg <= max_deg < 90 [30]
    max_deg = 60.0                    # [60]
    field = "independent"             # the angle field (model/): "independent" (uniform on min_deg .. max_deg)
                                      # | "displaced" (from displaced grains; min_deg = max_deg sets their mean)
    displacement = 0.0                # displaced field: each grain's displacement amplitude a, in grain
                                      # diameters, 0 <= a < min(1/2, h)/2 with h = tan(mean)/2 [0]
                                      # (and each registered model component's keys, model/, in their sections)

    [layer]                           # geometry = "layer" only
    width = 64                        # sites per row, >= 3 (required for a layer)
    load = "none"                     # top load: "none" | "uniform" | "point"
    load_value = 0.0                  # force added on each top site (uniform) or on one (point)
    load_site = 0                     # the loaded site (point), 0 .. width - 1

    [effects]
    weight = true                     # grains have weight
    rollover = true                   # the rollover fixpoint; false: linear model, bonds may pull
    disorder = true                   # random angles; default: min_deg < max_deg

    [rollover]                        # the rollover rule's variants (model/; docs/model.md section 3)
    reangle = 0.0                     # epsilon in [0, 1): a rolled grain's unbroken bond turns towards the
                                      # vertical by this fraction of what is left to it [0: it keeps its angle]

    [contact]                         # the contact law's variants (model/; docs/model.md section 3)
    tilt_deg = 0.0                    # phi_max in degrees: each link between neighbours of a row at an angle
                                      # uniform on [-phi_max, phi_max), below the smallest bond angle [0: horizontal]

    [observables]                     # each registered observable's keys (observables/, Observable.scene_keys:
                                      # the one named like its flag turns it on), and the keys they share:
    depths = [400]                    # rows (counted 1 .. rows) where the measured observables measure [rows]
    network_piles = 0                 # store the full network of the first N piles (figures, recordings) [0]
    per_pile = false                  # keep each pile's own numbers: per-pile tables along a `pile` dimension of
                                      # the summary, for resampling over piles (docs/outputs.md) [false]

    [solver]
    tolerance = 1e-12                 # relative to a row's largest V [1e-12 float64, 1e-5 float32]
    max_iterations = 10000            # sweep pairs per row before the run stops with an error

    [run]
    backend = "cpu"                   # "cpu" | "cuda"
    precision = "float64"             # "float64" | "float32"
    batch = 0                         # piles per kernel launch; 0: automatic
    capacity = 0                      # row-buffer slots; 0: automatic (grows as needed)
    workers = 0                       # CPU threads running batches at once; 0: all cores
    strategy = "auto"                 # "thread" (a thread per pile), "block" (a block of threads per pile,
                                      # parallel within rows), "auto": thread on cpu, block on cuda
                                      # (thread with tilted links: block refused there)
    block_dim = 128                   # threads per pile for the block strategy
    max_registers = 0                 # block strategy on CUDA: registers per thread cap; 0: as few as keep 384 threads of an SM resident

    [output]
    dir = "recordings"                # where <name>.h5 (and <name>.rrd) go
    hdf5 = true                       # write the HDF5 summary

    [response]                        # `granwarp response`: the response to an extra force on one site
    forces = [0.1, 1.0]               # magnitudes dF (in W), each solved beside the unperturbed pile
    angle_deg = 0.0                   # the force's angle from the vertical, + towards +x (q-model: 0)
    depth = 1                         # the row it acts on, counted 1 .. rows like depths (1: the top); the response is measured at observables.depths, which must lie below it
    x = 0.0                           # its site, x = k / 2 (pile: |x| <= (depth - 1) / 2; layer: 0 .. width)

    [recording]                       # a rerun recording <name>.rrd of the first piles
    enabled = false                   # [false; true in the default scene]
    piles = 1                         # how many piles to record [1]
    max_sites = 1000000               # with detail: sites per pile recorded with grains: the first 30,000 keep everything, rows up to max_sites keep grains and strong bonds, deeper rows their force chains only
    detail = false                    # also record grains, bonds, pushes and rolled grains (most of a recording's bytes) [false]
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from .core.errors import GranwarpError, SceneError
from .core.plan import Launch, Params, Plan
from .core.text import STORED, cut, shown, storable_problem
from .model import SELECTORS, ComponentKind, choose
from .model import scene_keys as model_keys
from .observables import REGISTRY
from .observables.stress import layer_window_problem

DEFAULT_SCENE = "pile-400"
ANGLE_MARGIN_DEG = 1e-3  # bond angles kept this far from horizontal and vertical
WEIGHT_RANGE = {"float64": (1e-100, 1e100), "float32": (1e-12, 1e12)}
# what a scene file may hold: granwarp stores its text in every summary (scene_source_toml), so at most
# SCENE_TEXT characters (a list of 12,000 depths takes 73,000); a sweep of at most MAX_SWEEP_RUNS sub-runs (each one a run and a group of its file,
# and each combination is checked before the first pile); keys nested at most MAX_KEY_DEPTH deep (a
# scene nests two: the TOML parser's time grows as the square of a dotted key's depth)
SCENE_TEXT = 1 << 20
MAX_SWEEP_RUNS = 1000
MAX_KEY_DEPTH = 32
PATH_LIMIT = 4096  # characters of output.dir (Linux's PATH_MAX)

# a file-name stem: no hidden files (leading dot), no trailing newline (\Z, not $), short enough for the
# longest file granwarp derives from it (<name>-response-report/, .<name>.rrd.<pid>.tmp) within 255 bytes
_NAME_RE = re.compile(r"\A[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}\Z")
_SECTIONS = {
    "angles": {"min_deg", "max_deg"},
    "layer": {"width", "load", "load_value", "load_site"},
    "effects": {"weight", "rollover", "disorder"},
    "observables": {"depths", "network_piles"},  # and each registered observable's keys (_OWNER)
    "solver": {"tolerance", "max_iterations"},
    "run": {"backend", "precision", "batch", "capacity", "workers", "strategy", "block_dim", "max_registers"},
    "output": {"dir", "hdf5"},
    "recording": {"enabled", "piles", "max_sites", "detail"},
    # and each registered observable's own section (Observable.section, section_keys), as [response]
    "sweep": None,  # any scene key (dotted, e.g. "angles.max_deg") -> a list of values
}
_SWEEPABLE = {
    "rows",
    "runs",
    "seed",
    "weight",
    "angles.min_deg",
    "angles.max_deg",
    "layer.width",
    "layer.load_value",
    "solver.tolerance",
    "run.precision",
    "observables.window",
}  # and every registered model component's keys (model_keys)
_TOP = {"name", "description", "model", "geometry", "rows", "runs", "seed", "weight"}
# each registered observable's [observables] key -> the observable that owns it
_OWNER = {k: o for o in REGISTRY for k in [*o.scene_keys, *(f"{o.section}.{k}" for k in o.section_keys)]}
_SECTIONS.update({o.section: set(o.section_keys) for o in REGISTRY if o.section})


def _sections() -> dict:
    """The scene's sections and their keys, with the registered model components' keys (read at each
    call: a component may be registered after this module is imported)."""
    out = {k: (set(v) if v is not None else None) for k, v in _SECTIONS.items()}
    for key in model_keys():
        section, _, name = key.partition(".")
        out.setdefault(section, set()).add(name)
    return out


def _sweepable() -> set:
    return _SWEEPABLE | set(model_keys())


@dataclass(frozen=True)
class Scene:
    name: str
    rows: int
    description: str = ""
    model: str = "vector"
    geometry: str = "pile"
    runs: int = 16
    seed: int = 0
    weight: float = 1.0
    theta_min_deg: float = 30.0
    theta_max_deg: float = 60.0
    layer_width: int = 0
    layer_load: str = "none"
    layer_load_value: float = 0.0
    layer_load_site: int = 0
    weight_effect: bool = True
    rollover: bool = True
    disorder: bool = True
    depths: tuple[int, ...] = ()  # () : the bottom row only
    network_piles: int = 0
    tolerance: float | None = None  # None: the precision's default
    max_iterations: int = 10_000
    backend: str = "cpu"
    precision: str = "float64"
    batch: int = 0
    capacity: int = 0
    workers: int = 0
    strategy: str = "auto"
    block_dim: int = 128
    max_registers: int = 0
    output_dir: str = "recordings"
    hdf5: bool = True
    recording: bool = False
    recording_piles: int = 1
    recording_max_sites: int = 1_000_000
    recording_detail: bool = False
    sweep: tuple = ()  # ((key, (values...)), ...)
    # ((key, value), ...): the registered observables' [observables] keys (Observable.scene_keys) and
    # the keys of their own sections as "section.key" (Observable.section_keys); a key left out has its
    # default
    options: tuple = ()
    # ((key, value), ...): the registered model components' keys ("angles.field", "angles.displacement", ...;
    # model.scene_keys) that the scene sets; a key left out has its default
    components: tuple = ()
    text: str = field(default="", compare=False)  # the TOML it came from, for provenance

    @property
    def theta_min(self) -> float:
        return math.radians(self.theta_min_deg)

    @property
    def theta_max(self) -> float:
        return math.radians(self.theta_max_deg)

    @property
    def theta_mean(self) -> float:
        return 0.5 * (self.theta_min + self.theta_max)

    @property
    def resolved_strategy(self) -> str:
        if self.strategy != "auto":
            return self.strategy
        # tilted links: the ordered sweeps only (model/tilted.py: a deep row's fixpoint need not be unique)
        tilted = self.model == "vector" and self.chosen()[ComponentKind.CONTACT].tilted
        return "block" if self.backend == "cuda" and self.model == "vector" and not tilted else "thread"

    @property
    def launch(self) -> Launch:
        """How the run maps piles to threads (the strategy resolved for the backend)."""
        return Launch(self.resolved_strategy, self.block_dim, self.max_registers)

    @property
    def solver_tolerance(self) -> float:
        if self.tolerance is not None:
            return self.tolerance
        return 1e-12 if self.precision == "float64" else 1e-5

    def option(self, key: str):
        """A registered observable's key: an [observables] key ("window") or one of its own section
        ("response.forces"); its value, or its default."""
        for k, v in self.options:
            if k == key:
                return v
        if key not in _OWNER:
            raise GranwarpError(
                f"option: {key!r} is not a registered observable's key ({_did_you_mean(key, _OWNER)}allowed: "
                f"{', '.join(sorted(_OWNER))})"
            )
        return _OWNER[key].default(key, self.model, self.geometry)

    def component(self, key: str):
        """A registered model component's key ("angles.field", "angles.displacement"): its value, or its default."""
        keys = model_keys()
        if key not in keys:
            raise GranwarpError(
                f"component: {key!r} is not a registered model component's key ({_did_you_mean(key, keys)}allowed: "
                f"{', '.join(sorted(keys))})"
            )
        return dict(self.components).get(key, keys[key][0])

    def chosen(self) -> dict:
        """kind -> the model component this scene runs with (model.choose)."""
        return choose({k: self.component(k) for k in model_keys()}, self.disorder)[0]

    def plan(self) -> Plan:
        parts = self.chosen()
        return Plan(
            model=self.model,
            geometry=self.geometry,
            precision=self.precision,
            field_mode=parts[ComponentKind.FIELD].name,
            contact=parts[ComponentKind.CONTACT].name,
            rollover_rule=parts[ComponentKind.ROLLOVER].name,
            rollover=self.rollover and self.model == "vector",
            weight=self.weight_effect,
            top_load=self.layer_load if self.geometry == "layer" else "none",
            observables=frozenset(o.flag for o in REGISTRY if o.flag in o.scene_keys and self.option(o.flag)),
        )

    @property
    def measured_depths(self) -> tuple[int, ...]:
        """Depths (1 .. rows) where the measured observables measure: the row index is depth - 1."""
        return self.depths or (self.rows,)

    def params(self) -> Params:
        plan = self.plan()
        measures = any(o.uses_depths and o.enabled(plan) for o in REGISTRY)
        tmin, tmax = (self.theta_min, self.theta_max) if self.disorder else (self.theta_mean, self.theta_mean)
        return Params(
            rows=self.rows,
            seed=self.seed,
            theta_min=tmin,
            theta_max=tmax,
            weight=self.weight,
            tolerance=self.solver_tolerance,
            max_iterations=self.max_iterations,
            layer_width=self.layer_width,
            top_load=self.layer_load_value,
            top_load_site=self.layer_load_site,
            depths=tuple(d - 1 for d in self.measured_depths) if measures else (),
            options=tuple((k, self.option(k)) for k in _OWNER) + tuple((k, self.component(k)) for k in model_keys()),
        )

    def with_observables(self, **values) -> Scene:
        """A copy with these keys of registered observables set (Scene.option's keys; not validated again),
        such as with_observables(stress=True)."""
        unknown = set(values) - set(_OWNER)
        if unknown:
            raise SceneError(
                [f"observables.{k}: not a key of a registered observable" for k in sorted(unknown)], "with_observables"
            )
        return replace(self, options=tuple({**dict(self.options), **values}.items()))

    def with_overrides(self, **overrides: Any) -> Scene:
        """A copy with run-time overrides (rows, runs, seed, depths, backend, precision, ...), validated again.

        rows without depths keeps the scene's depths that lie within the new rows, and where some lie
        below the new bottom row, measures at the bottom row in their place (depths_for_rows)."""
        data = scene_to_dict(self)
        where = {
            "rows": None,
            "runs": None,
            "seed": None,
            "model": None,
            "name": None,
            "backend": "run",
            "precision": "run",
            "batch": "run",
            "workers": "run",
            "strategy": "run",
            "block_dim": "run",
            "max_registers": "run",
            "output_dir": ("output", "dir"),
            "recording": ("recording", "enabled"),
            "recording_detail": ("recording", "detail"),
            "depths": ("observables", "depths"),
        }
        if overrides.get("rows") is not None and overrides.get("depths") is None and self.depths:
            overrides = {**overrides, "depths": depths_for_rows(self.depths, overrides["rows"])}
        for key, value in overrides.items():
            if value is None:
                continue
            if key not in where:
                raise SceneError([f"unknown override {key!r}"], "override")
            loc = where[key]
            if loc is None:
                data[key] = value
            elif isinstance(loc, tuple):
                data.setdefault(loc[0], {})[loc[1]] = value
            else:
                data.setdefault(loc, {})[key] = value
        return scene_from_dict(data, source="scene with overrides", text=self.text)


def depths_for_rows(depths, rows) -> list:
    """A scene's measured depths for a pile of `rows` rows (the rule of --rows on a scene with explicit
    depths): those within 1 .. rows are kept, and where any lie below the bottom row, the bottom row
    takes their place. Other values are left for the scene's checks to refuse."""
    if not isinstance(rows, int) or isinstance(rows, bool) or rows < 1:
        return list(depths)
    keep = [d for d in depths if d <= rows]
    return keep + [rows] if len(keep) < len(depths) and rows not in keep else keep


def _sweep_problems(data: dict, sweep) -> list[str]:
    """Every combination of a [sweep] validated up front, so that a bad value stops the run before its
    first pile, not when the sweep reaches it."""
    import copy
    import itertools

    keys = [k for k, _ in sweep]
    problems = []
    seen = set()
    for values in itertools.product(*[v for _, v in sweep]):
        d = copy.deepcopy({k: v for k, v in data.items() if k != "sweep"})
        for key, value in zip(keys, values):
            section, _, name = key.rpartition(".")
            target = d.setdefault(section, {}) if section else d
            if not isinstance(target, dict):
                break
            target[name] = value
        try:
            scene_from_dict(d, source="sweep")
        except SceneError as e:
            for p in e.problems:
                msg = f"sweep {shown(dict(zip(keys, values)))}: {p}"
                if p not in seen:
                    seen.add(p)
                    problems.append(msg)
        if len(problems) >= 10:
            break
    return problems


def result_key(s: Scene, runs: bool = True) -> str:
    """What decides a run's result, as text: the scene less where its outputs go, its recording, its
    description and how the work is mapped to threads and launches (workers, batch, capacity, strategy,
    block size, register cap: the same piles, sums rounded alike or to round-off), and with runs=False
    the number of piles."""
    import json

    d = scene_to_dict(s)
    for key in ("description", "output", "recording") + (() if runs else ("runs",)):
        d.pop(key, None)
    for key in ("workers", "batch", "capacity", "strategy", "block_dim", "max_registers"):
        d.get("run", {}).pop(key, None)
    if not runs:
        d["observables"] = {k: v for k, v in d.get("observables", {}).items() if k != "network_piles"}
    return json.dumps(d, sort_keys=True, default=str)


def scene_to_dict(s: Scene) -> dict:
    d = {
        "name": s.name,
        "description": s.description,
        "model": s.model,
        "geometry": s.geometry,
        "rows": s.rows,
        "runs": s.runs,
        "seed": s.seed,
        "weight": s.weight,
        "angles": {"min_deg": s.theta_min_deg, "max_deg": s.theta_max_deg},
        "effects": {"weight": s.weight_effect, "rollover": s.rollover, "disorder": s.disorder},
        "observables": {
            **{k: v for o in REGISTRY if o.written for k, v in o.scene_dict(s).items()},
            "network_piles": s.network_piles,
            **{k: v for o in REGISTRY if not o.written for k, v in o.scene_dict(s).items()},
        },
        "solver": {"max_iterations": s.max_iterations},
        "run": {
            "backend": s.backend,
            "precision": s.precision,
            "batch": s.batch,
            "capacity": s.capacity,
            "workers": s.workers,
            "strategy": s.strategy,
            "block_dim": s.block_dim,
            "max_registers": s.max_registers,
        },
        "output": {"dir": s.output_dir, "hdf5": s.hdf5},
        "recording": {"enabled": s.recording, "piles": s.recording_piles, "max_sites": s.recording_max_sites}
        # at its default left out: a scene's text stays as it was
        | ({"detail": True} if s.recording_detail else {}),
    }
    for o in REGISTRY:
        if o.section and o.section_dict(s):
            d[o.section] = o.section_dict(s)
    # a model component's key only where it differs from its default: a scene of today's model keeps its
    # text, result_key and checkpoint fingerprints
    for key, (default, *_) in model_keys().items():
        value = s.component(key)
        if value != default:
            section, _, name = key.partition(".")
            d.setdefault(section, {})[name] = value
    if s.sweep:
        d["sweep"] = {k: list(v) for k, v in s.sweep}
    if s.depths:
        d["observables"]["depths"] = list(s.depths)
    if s.tolerance is not None:
        d["solver"]["tolerance"] = s.tolerance
    if s.geometry == "layer":
        d["layer"] = {
            "width": s.layer_width,
            "load": s.layer_load,
            "load_value": s.layer_load_value,
            "load_site": s.layer_load_site,
        }
    return d


def scene_to_toml(s: Scene) -> str:
    """The scene as TOML (what was run, after overrides), for provenance and `granwarp scenes --show`."""
    d = scene_to_dict(s)

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            # a dotted key ([sweep]'s "angles.max_deg") is quoted, or TOML would read it as a table
            lines += ["", f"[{k}]"] + [f"{val(kk) if '.' in kk else kk} = {val(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


class _Checker:
    def __init__(self, data: dict):
        self.data = data
        self.problems: list[str] = []

    def get(self, key: str, default: Any, kind: type | tuple, rule=None, allowed: str = "") -> Any:
        section, _, name = key.rpartition(".")
        src = self.data.get(section, {}) if section else self.data
        if not isinstance(src, dict) or name not in src:
            return default
        value = src[name]
        ok_type = isinstance(value, kind) and not (kind in (int, float, (int, float)) and isinstance(value, bool))
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value, ok_type = float(value), True
        if not ok_type or (rule is not None and not rule(value)):
            hint = ""
            if not section and isinstance(value, dict):  # a table meant for a table key
                close = [f"[{c}]" for c in _close(name, _sections()) if c != name]
                hint = f" (did you mean {' or '.join(close)}?)" if close else ""
            self.problems.append(f"{key}: must be {allowed}, got {shown(value)}{hint}")
            return default
        return value

    def text(self, key: str, default: str, limit: int, rule=None, allowed: str = "a string") -> str:
        """A string the scene carries into its files (as HDF5 attributes): checked here for what they can
        store (core.text.storable_problem), so that no run is solved and then lost at its write."""
        value = self.get(key, default, str, rule, allowed)
        problem = storable_problem(value, limit)
        if problem:
            self.problems.append(f"{key}: {problem}, got {shown(value)}")
            return default
        return value


def _unknown_keys(data: dict) -> list[str]:
    problems = []
    sections = _sections()
    sections["observables"] |= {k for k in _OWNER if "." not in k}

    def hint(word, allowed) -> str:  # for the problems a message shows: 100,000 keys take no minute
        return _did_you_mean(word, allowed) if len(problems) < SceneError.SHOWN else ""

    for key, value in data.items():
        if key in sections:
            if not isinstance(value, dict):
                close = [c for c in _close(key, _TOP) if c != key]  # a value meant for a key, not a table
                hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
                problems.append(f"{key}: must be a table ([{key}]), got {shown(value)}{hint}")
                continue
            if sections[key] is None:
                continue
            for sub in value:
                if sub not in sections[key]:
                    problems.append(
                        f"{key}.{cut(sub)}: unknown key ({hint(sub, sections[key])}allowed: "
                        f"{', '.join(sorted(sections[key]))})"
                    )
        elif key not in _TOP:
            problems.append(
                f"{cut(key)}: unknown key ({hint(key, _TOP | set(sections))}allowed: "
                f"{', '.join(sorted(_TOP | set(sections)))})"
            )
    return problems


def _close(word: str, allowed) -> list[str]:
    import difflib

    return difflib.get_close_matches(word, sorted(allowed), n=2, cutoff=0.6)


def _did_you_mean(word: str, allowed) -> str:
    close = _close(word, allowed)
    return f"did you mean {' or '.join(repr(c) for c in close)}? " if close else ""


def _read_top(c: _Checker, data: dict, problems: list) -> dict:
    """The top-level keys and [angles]."""
    name = c.get(
        "name",
        None,
        str,
        lambda v: bool(_NAME_RE.match(v)),
        "a name of letters, digits, '-', '_' and '.', not starting with '.', at most 100 characters",
    )
    if "name" not in data:
        problems.append("name: missing (a name of letters, digits, '-', '_' and '.')")
    # the kernels index rows and slots in 32 bits: a row buffer of 2 rows + 32 slots must fit
    rows = c.get("rows", None, int, lambda v: 1 <= v <= 2**28, "an integer >= 1 and at most 2**28")
    if "rows" not in data:
        problems.append("rows: missing (an integer >= 1)")
    top = dict(
        name=name,
        rows=rows,
        description=c.text("description", "", STORED, None, f"a string (at most {STORED} characters, no NUL)"),
        geometry=c.get("geometry", "pile", str, lambda v: v in ("pile", "layer"), "'pile' or 'layer'"),
        model=c.get("model", "vector", str, lambda v: v in ("vector", "q"), "'vector' or 'q'"),
        runs=c.get(
            "runs", 16, int, lambda v: 1 <= v <= 2**31 - 1, "an integer >= 1 and at most 2**31 - 1 (pile indices)"
        ),
        seed=c.get("seed", 0, int, lambda v: 0 <= v < 2**32, "an integer in 0 .. 4294967295"),
        weight=c.get("weight", 1.0, float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0"),
    )
    # below ANGLE_MARGIN_DEG from horizontal a bond force ~ V / sin(theta) loses more than ~1e-11 of the
    # load to round-off, and the exact sums' fractions of tan(theta) overflow far below it
    in_range = lambda v: math.isfinite(v) and ANGLE_MARGIN_DEG <= v <= 90 - ANGLE_MARGIN_DEG  # noqa: E731
    allowed = f"a number of degrees in {ANGLE_MARGIN_DEG:g} .. {90 - ANGLE_MARGIN_DEG:g}"
    tmin = c.get("angles.min_deg", 30.0, float, in_range, allowed)
    tmax = c.get("angles.max_deg", 60.0, float, in_range, allowed)
    if tmin > tmax:
        problems.append(f"angles: min_deg ({tmin!r}) must not exceed max_deg ({tmax!r})")
    return {**top, "theta_min_deg": tmin, "theta_max_deg": tmax}


def _read_layer(c: _Checker, data: dict, is_layer: bool, problems: list) -> dict:
    if not is_layer and "layer" in data:
        problems.append("layer: only allowed with geometry = 'layer'")
    width = c.get("layer.width", 0, int, lambda v: 3 <= v <= 2**28, "an integer >= 3 and at most 2**28")
    if is_layer and "width" not in data.get("layer", {}):
        problems.append("layer.width: missing (sites per row of the layer, an integer >= 3)")
    load = c.get("layer.load", "none", str, lambda v: v in ("none", "uniform", "point"), "'none', 'uniform' or 'point'")
    load_value = c.get("layer.load_value", 0.0, float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")
    load_site = c.get("layer.load_site", 0, int, lambda v: v >= 0, "an integer >= 0")
    if is_layer and width >= 3 and load_site >= width:
        problems.append(f"layer.load_site: must be in 0 .. {width - 1} (layer.width - 1), got {load_site}")
    if load != "none" and load_value == 0.0:
        problems.append(f"layer.load_value: must be > 0 with layer.load = {load!r}")
    return dict(layer_width=width, layer_load=load, layer_load_value=load_value, layer_load_site=load_site)


def _read_effects(c: _Checker, tmin: float, tmax: float, load: str, problems: list) -> dict:
    weight_effect = c.get("effects.weight", True, bool, None, "true or false")
    rollover = c.get("effects.rollover", True, bool, None, "true or false")
    disorder = c.get("effects.disorder", tmin < tmax, bool, None, "true or false")
    if disorder and tmin == tmax:
        problems.append(
            "effects.disorder: true needs angles.min_deg < angles.max_deg (equal angles are the perfect lattice)"
        )
    if not weight_effect and load == "none":
        problems.append(
            "effects.weight: false leaves nothing to carry; keep the weight or put a top load on a layer (layer.load)"
        )
    return dict(weight_effect=weight_effect, rollover=rollover, disorder=disorder)


def _read_observables(c: _Checker, model: str, geometry: str, rows, problems: list) -> dict:
    """[observables]: each registered observable reads and checks its own keys (Observable.scene_values),
    then the keys they share."""
    ctx = SimpleNamespace(model=model, geometry=geometry, problems=problems)
    values = {}
    for o in REGISTRY:
        values.update(o.scene_values(c, ctx))
    depths = c.get(
        "observables.depths",
        [],
        list,
        lambda v: len(v) > 0 and all(isinstance(d, int) and not isinstance(d, bool) and d >= 1 for d in v),
        "a non-empty list of integers >= 1 (rows from the top, 1 .. rows)",
    )
    if rows is not None and any(d > rows for d in depths):
        problems.append(f"observables.depths: every depth must be in 1 .. {rows} (rows), got {shown(depths)}")
    network_piles = c.get("observables.network_piles", 0, int, lambda v: v >= 0, "an integer >= 0")
    return dict(depths=depths, network_piles=network_piles, options=tuple(values.items()))


def _read_run(c: _Checker, model: str, problems: list) -> dict:
    """[run], [solver], [output] and [recording]: how the run goes, not what it computes."""
    out = dict(
        backend=c.get("run.backend", "cpu", str, lambda v: v in ("cpu", "cuda"), "'cpu' or 'cuda'"),
        precision=c.get(
            "run.precision", "float64", str, lambda v: v in ("float64", "float32"), "'float64' or 'float32'"
        ),
        batch=c.get(
            "run.batch", 0, int, lambda v: 0 <= v <= 2**31 - 1, "an integer >= 0 and at most 2**31 - 1 (0: automatic)"
        ),
        capacity=c.get(
            "run.capacity",
            0,
            int,
            lambda v: 0 <= v <= 2**30,
            "an integer >= 0 and at most 2**30 (0: automatic; the kernels index slots in 32 bits)",
        ),
        workers=c.get("run.workers", 0, int, lambda v: v >= 0, "an integer >= 0 (0: all cores)"),
        strategy=c.get(
            "run.strategy", "auto", str, lambda v: v in ("auto", "thread", "block"), "'auto', 'thread' or 'block'"
        ),
        block_dim=c.get(
            "run.block_dim", 128, int, lambda v: 1 <= v <= 1024 and v & (v - 1) == 0, "a power of two in 1 .. 1024"
        ),
        max_registers=c.get(
            "run.max_registers",
            0,
            int,
            lambda v: v == 0 or 16 <= v <= 255,
            "0 (the compiler's choice) or an integer in 16 .. 255",
        ),
    )
    if out["strategy"] == "block" and model == "q":
        problems.append("run.strategy: 'block' runs the vector model only (use 'thread' for model = 'q')")
    pos_int = lambda v: v >= 1  # noqa: E731
    out.update(
        tolerance=c.get(
            "solver.tolerance",
            None,
            float,
            lambda v: math.isfinite(v) and 0 < v < 1,
            "a number between 0 and 1 (exclusive)",
        ),
        max_iterations=c.get(
            "solver.max_iterations",
            10_000,
            int,
            lambda v: 1 <= v <= 2**31 - 1,
            "an integer >= 1 and at most 2**31 - 1 (the kernels count in 32 bits)",
        ),
        output_dir=c.text("output.dir", "recordings", PATH_LIMIT, lambda v: v.strip() != "", "a non-empty path"),
        hdf5=c.get("output.hdf5", True, bool, None, "true or false"),
        recording=c.get("recording.enabled", False, bool, None, "true or false"),
        recording_piles=c.get("recording.piles", 1, int, pos_int, "an integer >= 1"),
        recording_max_sites=c.get("recording.max_sites", 1_000_000, int, pos_int, "an integer >= 1"),
        recording_detail=c.get("recording.detail", False, bool, None, "true or false"),
    )
    return out


def _read_sections(c: _Checker, data: dict, sc: dict, problems: list) -> dict:
    """The registered observables' own sections ([response]), read once every other section is known
    (sc: the scene's keys so far), into Scene.options as "section.key"."""
    # a section that is not a table is a problem already (_unknown_keys): its observable reads none
    tables = {k: v for k, v in data.items() if k not in _sections() or isinstance(v, dict)}
    ctx = SimpleNamespace(**sc, data=tables, problems=problems)
    values = {}
    for o in REGISTRY:
        if o.section:
            values.update(o.section_values(c, ctx))
    return values


def _read_components(c: _Checker, data: dict, sc: dict, problems: list) -> tuple:
    """The registered model components' keys (model.scene_keys), read and checked; the chosen components'
    own checks across keys and their refusals of the scene's model and geometry. Returns the keys the
    scene sets, as Scene.components."""
    keys = model_keys()
    values = {k: c.get(k, default, kind, rule, allowed) for k, (default, kind, rule, allowed) in keys.items()}
    chosen, why = choose(values, sc["disorder"])
    problems += why
    ctx = SimpleNamespace(**sc, data=data)
    for kind, part in chosen.items():
        refused = part.refusal(sc["model"], sc["geometry"])
        if refused:
            key = SELECTORS.get(kind) or next(iter(part.scene_keys), kind)
            problems.append(f"{key}: {refused}")
        problems += part.problems(values, ctx)
    return tuple((k, v) for k, v in values.items() if v != keys[k][0])


def _read_sweep(data: dict, problems: list) -> tuple:
    sweep = []
    for key, values in (data.get("sweep") or {}).items() if isinstance(data.get("sweep"), dict) else []:
        if key not in _sweepable():
            problems.append(
                f"sweep.{cut(key)}: not a key that can be swept (allowed: {', '.join(sorted(_sweepable()))})"
            )
        elif not isinstance(values, list) or not values:
            problems.append(f"sweep.{key}: must be a non-empty list of values, got {shown(values)}")
        else:
            sweep.append((key, tuple(values)))
    runs = math.prod(len(v) for _, v in sweep)
    if runs > MAX_SWEEP_RUNS:
        sizes = " x ".join(str(len(v)) for _, v in sweep)
        problems.append(
            f"sweep: {runs} combinations ({sizes} values of {len(sweep)} keys); a sweep runs at most "
            f"{MAX_SWEEP_RUNS} (split it into several scenes)"
        )
        return ()
    for key, values in sweep:
        if (twice := _repeated(values)) is not None:
            problems.append(
                f"sweep.{key}: the value {shown(twice)} is given more than once; each value once (a sweep's "
                f"file is the grid of its swept values, one sub-run at each point)"
            )
    return tuple(sweep)


def _repeated(values: tuple):
    """A value that `values` holds more than once (1 and 1.0 are one value), or None. Values that cannot
    be hashed (lists, tables) are left for the scene's checks to refuse."""
    seen = set()
    for v in values:
        try:
            if v in seen:
                return v
            seen.add(v)
        except TypeError:
            continue
    return None


def sweep_name(key: str) -> str:
    """The one name a swept scene key has in files (a dimension and its coordinate, a sub-run's
    attribute) and in a sub-run's params: `sweep_` and the key with its dots as underscores
    (angles.max_deg: sweep_angles_max_deg), a name netCDF and CF readers take as it is."""
    return "sweep_" + key.replace(".", "_")


def swept_key(name: str) -> str:
    """The scene key that sweep_name gives `name` (sweep_angles_max_deg: angles.max_deg); a name no
    sweepable key gives, without its sweep_ prefix."""
    return next((k for k in sorted(_sweepable()) if sweep_name(k) == name), name.removeprefix("sweep_"))


def scene_from_dict(data: dict, source: str = "scene", text: str = "") -> Scene:
    if not isinstance(data, dict):
        raise SceneError(["a scene must be a table of keys"], source)
    problems = _unknown_keys(data)
    c = _Checker(data)
    sc = _read_top(c, data, problems)
    sc.update(_read_layer(c, data, sc["geometry"] == "layer", problems))
    sc.update(_read_effects(c, sc["theta_min_deg"], sc["theta_max_deg"], sc["layer_load"], problems))
    sc.update(_read_observables(c, sc["model"], sc["geometry"], sc["rows"], problems))
    sc.update(_read_run(c, sc["model"], problems))
    lo, hi = WEIGHT_RANGE[sc["precision"]]
    if not lo <= sc["weight"] <= hi:
        problems.append(
            f"weight: must be in {lo:g} .. {hi:g} with run.precision = {sc['precision']!r} (loads grow as "
            f"rows x weight and their squares are summed: outside this range they lose digits to "
            f"underflow or overflow), got {sc['weight']!r}"
        )
    sc["options"] += tuple(_read_sections(c, data, sc, problems).items())
    sc["components"] = _read_components(c, data, sc, problems)
    opts = dict(sc["options"])
    if sc["geometry"] == "layer" and opts.get("stress") and layer_window_problem(sc["layer_width"], opts["window"]):
        problems.append(layer_window_problem(sc["layer_width"], opts["window"]))
    sweep = _read_sweep(data, problems)
    problems += c.problems
    if not problems and sweep:
        problems += _sweep_problems(data, sweep)
    if problems:
        raise SceneError(problems, source)
    return Scene(**{**sc, "depths": tuple(sorted(set(sc["depths"])))}, sweep=sweep, text=text)


def _key_depth(text: str) -> int:
    """The most parts of one dotted TOML key in `text` (a.b.c: 3), found in one pass over it: dots outside
    strings and comments, not between two digits (a float's), counted from the last '=', ',', bracket or
    line end."""
    deepest = dots = 0
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch in "\"'":
            quote = text[i : i + 3] if text[i : i + 3] in ('"""', "'''") else ch
            i += len(quote)
            while i < n and not text.startswith(quote, i):
                i += 2 if ch == '"' and text[i] == "\\" else 1
            i += len(quote)
            continue
        if ch == "#":
            i = text.find("\n", i)
            i = n if i < 0 else i
            continue
        if ch in "=,[]{}\n":
            dots = 0
        elif ch == "." and not (0 < i < n - 1 and text[i - 1].isdigit() and text[i + 1].isdigit()):
            dots += 1
            deepest = max(deepest, dots)
        i += 1
    return deepest + 1


def parse_scene(text: str, source: str = "scene") -> Scene:
    problem = storable_problem(text, SCENE_TEXT)
    if problem is None and _key_depth(text) > MAX_KEY_DEPTH:
        problem = f"nests a key more than {MAX_KEY_DEPTH} levels deep (a scene's keys nest two)"
    if problem:
        raise SceneError([f"not a scene: its text {problem}"], source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError([f"not valid TOML ({e})"], source) from None
    except RecursionError:
        raise SceneError(["not a scene: its TOML nests arrays or tables too deeply to read"], source) from None
    try:
        return scene_from_dict(data, source=source, text=text)
    except RecursionError:
        raise SceneError(["not a scene: its values nest too deeply to check"], source) from None


RESULT_SUFFIXES = (".h5", ".hdf5", ".nc", ".rrd")  # what granwarp writes: results, never scenes


def _is_result(p: Path) -> bool:
    """Whether the file starts as HDF5 (or a rerun recording) does, whatever its name."""
    try:
        with open(p, "rb") as f:
            head = f.read(8)
    except OSError:
        return False
    return head == b"\x89HDF\r\n\x1a\n" or head.startswith(b"RRF")


def builtin_scene_names() -> list[str]:
    files = resources.files("granwarp").joinpath("scenes")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def load_scene(name_or_path: str | Path | None = None) -> Scene:
    """A built-in scene by name, or a TOML file by path; None gives the default scene."""
    if name_or_path is None:
        name_or_path = DEFAULT_SCENE
    p = Path(name_or_path)
    if p.suffix.lower() in RESULT_SUFFIXES or (p.is_file() and _is_result(p)):
        if not p.exists():
            raise SceneError(
                [
                    f"no such file (and a {p.suffix} file is a result, not a scene: a scene is a "
                    f"TOML file or a built-in name, see `granwarp scenes`)"
                ],
                str(p),
            )
        use = f"`rerun {p}` shows it" if p.suffix.lower() == ".rrd" else f"use `granwarp report {p}` for its figures"
        raise SceneError(
            [
                f"this is a result, not a scene: {use} (a scene is a TOML file or a built-in name; "
                f"the scene a result was run with is its scene_toml attribute)"
            ],
            str(p),
        )
    if p.suffix == ".toml" or p.exists():
        if p.exists() and not p.is_file():
            raise SceneError(["not a regular file (a scene is a TOML file or a built-in name)"], str(p))
        if not p.is_file():
            raise SceneError([f"no such scene file (built-in scenes: {', '.join(builtin_scene_names())})"], str(p))
        try:
            if p.stat().st_size > 4 * SCENE_TEXT:  # before reading: SCENE_TEXT characters of UTF-8 at most
                raise SceneError(
                    [f"not a scene: {p.stat().st_size} bytes (a scene holds at most {SCENE_TEXT} characters)"], str(p)
                )
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise SceneError([f"cannot read the file ({cut(e)})"], str(p)) from None
        return parse_scene(text, source=str(p))
    names = builtin_scene_names()
    if str(name_or_path) not in names:
        import difflib

        close = difflib.get_close_matches(str(name_or_path), names, n=3, cutoff=0.6)
        hint = f"did you mean {' or '.join(repr(c) for c in close)}? " if close else ""
        raise SceneError(
            [f"not a scene file or built-in scene ({hint}built-in scenes: {', '.join(names)})"], str(name_or_path)
        )
    text = resources.files("granwarp").joinpath("scenes", f"{name_or_path}.toml").read_text(encoding="utf-8")
    return parse_scene(text, source=f"built-in scene {name_or_path}")
