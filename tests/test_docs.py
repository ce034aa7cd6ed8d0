"""What a clone of the repository carries for its users: the license, the citation, and the model's
description, with no pointer outside the repository."""

import html
import os
import re
import shlex
import shutil
import site
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from granwarp.observables import REGISTRY

ROOT = Path(__file__).resolve().parents[1]


def test_license_is_the_mit_license_pyproject_declares():
    assert tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"] == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License\n") and "Copyright (c) 2026 the granwarp developers" in text
    assert 'THE SOFTWARE IS PROVIDED "AS IS"' in text


def test_citation_cites_granwarp_and_the_paper():
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == project["version"] and cff["license"] == project["license"]
    assert cff["authors"] == [{"name": "the granwarp developers"}]
    [paper] = cff["references"]
    assert paper["authors"][0]["family-names"] == "Narayan" and "vector lattice model" in paper["title"].lower()


def test_the_model_is_described_in_the_repository():
    readme = (ROOT / "README.md").read_text()
    assert "../shared/SPEC.md" not in readme and "(docs/model.md)" in readme
    assert "(CITATION.cff)" in readme and "(LICENSE)" in readme
    model = (ROOT / "docs" / "model.md").read_text()
    for heading in (
        "Lattice",
        "Disorder",
        "Forces, row by row",
        "Geometries",
        "Observables",
        "Comparison models",
        "Parameters",
    ):
        assert re.search(rf"^## \d\. {heading}", model, re.MULTILINE), heading
    # every registered observable's switch and parameters are described
    for o in REGISTRY:
        keys = [k for k in o.scene_keys] + [f"response.{k}" for k in o.section_keys]
        for k in keys:
            assert f"`{k}`" in model or f"`{k} = " in model, (o.name, k)
    # and every model component's keys
    from granwarp import model as components

    for k in components.scene_keys():
        assert f"`{k}`" in model or f"`{k} = " in model, k


# ---- the documentation site, and the examples of its pages and of README ------------------------------
#
# Every `bash` and `python` block of README and of docs/*.md runs here, page by page, in a fresh
# temporary working folder and in the page's order: bash blocks in a shell (set -euo pipefail), with this
# interpreter's `granwarp` first on PATH; python blocks in one namespace per page. The conventions, a
# comment as the block's first line (docs/contributing.md, "The documentation"):
#   "# not run by the tests: REASON"          the block is not run;
#   "# the tests run this with OPTIONS"       OPTIONS are added to every `granwarp` command of the block
#                                             that takes them (small sizes for a page's long runs).
# README's set-up block runs as written, in a fresh copy of the repository (its own test below).

NOT_RUN = "# not run by the tests"
SIZES = re.compile(r"^# the tests run this with (.+?)\s*$")
FENCE = re.compile(r"^(`{3,})([^\n`]*)\n(.*?)^\1[ \t]*$", re.MULTILINE | re.DOTALL)
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def code_blocks(path: Path) -> list[tuple[str, str]]:
    """(language, text) of every fenced block of a Markdown page, in order."""
    return [(m.group(2).strip(), m.group(3)) for m in FENCE.finditer(path.read_text(encoding="utf-8"))]


def is_setup_block(text: str) -> bool:
    return "python3 -m venv .venv" in text and "pip install ." in text and not text.startswith("#")


def runnable(path: Path) -> list[tuple[str, str]]:
    return [
        (lang, text)
        for lang, text in code_blocks(path)
        if lang in ("bash", "python")
        and not text.startswith(NOT_RUN)
        and not (path.name == "README.md" and is_setup_block(text))
    ]


def _cli():
    import typer.main

    from granwarp.cli.main import app

    return typer.main.get_command(app)


def with_sizes(line: str, options: list[str]) -> tuple[str, bool]:
    """A `granwarp ...` line with the options the command takes added (before a trailing comment)."""
    code, _, comment = line.partition(" #")
    words = shlex.split(code)
    cmd, i = _cli(), 1
    while hasattr(cmd, "commands") and i < len(words) and words[i] in cmd.commands:
        cmd, i = cmd.commands[words[i]], i + 1
    takes = {o for p in cmd.params for o in getattr(p, "opts", [])}
    extra = []
    for j in range(0, len(options), 2):
        if options[j] in takes:
            extra += options[j : j + 2]
    return shlex.join(words + extra), bool(extra)


def sized(text: str) -> str:
    first, _, rest = text.partition("\n")
    m = SIZES.match(first)
    if not m:
        return text
    options = shlex.split(m.group(1))
    lines, used = [], False
    for line in rest.splitlines():
        if line.startswith("granwarp "):
            line, took = with_sizes(line, options)
            used = used or took
        lines.append(line)
    assert used, f"'{first}' but no granwarp command of the block takes {options}"
    return "\n".join(lines) + "\n"


def local_env() -> dict:
    env = dict(os.environ)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    return env


@pytest.mark.parametrize("page", [p for p in PAGES if runnable(p)], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_the_examples_of_the_page_run(page, tmp_path, monkeypatch):
    """Each bash and python block of the page, in order, in a fresh working folder (the product writes
    to relative `recordings/` by default), with the sizes the page gives the tests where it gives them."""
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__docs__"}
    for n, (lang, text) in enumerate(runnable(page)):
        where = f"{page.name}, block {n + 1} ({lang})"
        if lang == "bash":
            p = subprocess.run(
                ["bash", "-euo", "pipefail", "-c", sized(text)],
                cwd=tmp_path,
                env=local_env(),
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert p.returncode == 0, f"{where} failed:\n{text}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
            assert "Traceback" not in p.stderr, f"{where}:\n{p.stderr[-3000:]}"
        else:
            exec(compile(text, where, "exec"), namespace)


def test_the_scenes_the_pages_show_are_valid():
    """Every `toml` block of README and the pages that is a whole scene (it has a name) validates; the
    others are sections of one (a [sweep]) and validate inside a minimal scene."""
    import granwarp as gw

    shown = [(page, text) for page in PAGES for lang, text in code_blocks(page) if lang == "toml"]
    assert len(shown) >= 3
    for page, text in shown:
        whole = text if re.search(r"^name\s*=", text, re.MULTILINE) else 'name = "x"\nrows = 400\n' + text
        gw.parse_scene(whole, source=page.name)


def test_every_block_is_run_or_says_why_not():
    """A bash or python block either runs here or begins with the visible `# not run by the tests: why`;
    README has exactly one set-up block (run by the next test)."""
    for page in PAGES:
        for _lang, text in code_blocks(page):
            if text.startswith(NOT_RUN):
                assert text.startswith(NOT_RUN + ":") or text.startswith(NOT_RUN + " here:"), (page, text)
    setup = [t for lang, t in code_blocks(ROOT / "README.md") if lang == "bash" and is_setup_block(t)]
    assert len(setup) == 1, setup


def test_readme_setup_block_runs_as_written(tmp_path):
    """README's set-up block, exactly as written (`python3 -m venv .venv && . .venv/bin/activate`, then
    `python3 -m pip install . && granwarp simulate`), in a fresh copy of the repository: the install
    builds and installs granwarp into the new virtual environment, and the default run writes its
    summary and recording to the relative recordings/. To keep it affordable the new environment also
    sees this interpreter's site-packages (a .pth file written right after `python3 -m venv .venv`,
    where --system-site-packages would see only the base interpreter's, not this environment's), so
    that `pip install .` finds the dependencies present instead of downloading them."""
    [block] = [t for lang, t in code_blocks(ROOT / "README.md") if lang == "bash" and is_setup_block(t)]
    assert "granwarp simulate" in block
    repo = tmp_path / "granwarp"
    shutil.copytree(
        ROOT,
        repo,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv",
            "build",
            "dist",
            "*.egg-info",
            "__pycache__",
            "recordings",
            "_build",
            ".devstage",
            ".hypothesis",
            ".pytest_cache",
        ),
    )
    deps = os.pathsep.join(p for p in site.getsitepackages() if os.path.isdir(p))
    pth = (
        '.venv/bin/python -c \'import site, sys; open(site.getsitepackages()[0] + "/_test_deps.pth", '
        '"w").write("\\n".join(sys.argv[1].split(":")))\' ' + shlex.quote(deps)
    )
    script = block.replace("python3 -m venv .venv", f"python3 -m venv .venv && {pth}", 1)
    assert script != block
    p = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", script],
        cwd=repo,
        env=local_env(),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert p.returncode == 0, f"{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    assert "Traceback" not in p.stderr and "lambda" in p.stdout
    assert (repo / "recordings" / "pile-400.h5").is_file() and (repo / "recordings" / "pile-400.rrd").is_file()
    where = subprocess.run(
        [str(repo / ".venv" / "bin" / "python"), "-c", "import granwarp; print(granwarp.__file__)"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(repo / ".venv"), where


def _page_text(path: Path) -> str:
    t = re.sub(r"<script.*?</script>|<style.*?</style>", "", path.read_text(encoding="utf-8"), flags=re.S)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", t)).split())


def test_site_builds_with_warnings_as_errors(tmp_path):
    """`sphinx-build -W -n docs OUT`: every warning an error, every broken reference a warning. Its
    generated pages hold every command and option of the app, every scene key the validator reads,
    every name granwarp exports, and the reports show their figures."""
    import granwarp
    import granwarp.scene as S

    out = tmp_path / "html"
    p = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "-n", "-q", str(ROOT / "docs"), str(out)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-5000:]
    commands = _page_text(out / "commands.html")

    def walk(cmd, path):  # duck-typed: Typer's commands are built on the Click it vendors
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
            return
        assert " ".join(path) in commands, path
        for param in cmd.params:
            for opt in getattr(param, "opts", []):
                if not getattr(param, "hidden", False):
                    assert opt in commands, (path, opt)

    walk(_cli(), ["granwarp"])
    scenes = _page_text(out / "scenes.html")
    keys = {*S._TOP, *(k for ks in S._sections().values() if ks for k in ks), *(k.rpartition(".")[2] for k in S._OWNER)}
    missing = [k for k in sorted(keys) if not re.search(rf"\b{re.escape(k)}\b", scenes)]
    assert not missing, missing
    for name in S.builtin_scene_names():
        assert name in scenes, name
    api = (out / "api.html").read_text(encoding="utf-8")
    for name in granwarp.__all__:
        if not name.startswith("__"):
            assert f'id="granwarp.{name}"' in api, name
    outputs = _page_text(out / "outputs.html")
    for name in (
        "lambda",
        "floor_fy",
        "sigma_yy",
        "pf_log",
        "chain_bonds",
        "fabric_xx",
        "net_f1",
        "response_width",
        "fpa_sigma_yy",
        "sweep_rows",
        "lambda_fit_A",
        "tolerance_sweeps",
    ):
        assert re.search(rf"\b{name}\b", outputs), name
    # the reference generated from the table of stats/variables.py: every variable, with its units
    variables = _page_text(out / "variables.html")
    for name in ("site_balance_max", "tail_samples", "f_linear_bounds", "f_log_bounds", "model_name", "PART_fit_A"):
        assert name in variables, name
    assert "grain_weight grain_diameter-1" in variables
    for page, figures in (
        ("reproduction", ROOT / "docs" / "figures" / "paper-8000"),
        ("response", ROOT / "docs" / "figures" / "response"),
    ):
        text = (out / f"{page}.html").read_text(encoding="utf-8")
        for fig in figures.glob("*.png"):
            assert f"_images/{fig.name}" in text, (page, fig.name)
        for src in re.findall(r'<img [^>]*src="([^"]+)"', text):
            assert (out / src).is_file(), src


def _resolve(dotted: str):
    """The object a dotted name `granwarp.a.b` names (its longest importable module, then attributes)."""
    import importlib

    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
            break
        except ImportError:
            continue
    for attr in parts[i:]:
        obj = getattr(obj, attr)
    return obj


def test_the_names_and_paths_the_pages_give_exist():
    """Every `granwarp.x.y` that README or a page names resolves (a module, a class, a function), and
    every path of the repository it names (`benchmarks/...`, `tests/...`, `granwarp/...`, `cli/...`,
    `docs/...`) exists: a rename elsewhere fails here, not in a reader's hands."""
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for dotted in sorted(set(re.findall(r"`(granwarp(?:\.\w+)+)", text))):
            try:
                _resolve(dotted)
            except AttributeError:
                pytest.fail(f"{page.name} names {dotted}, which does not exist")
        for path in sorted(set(re.findall(r"`((?:benchmarks|tests|granwarp|cli|docs|\.ci)/[\w./-]*)`", text))):
            assert (ROOT / path).exists(), f"{page.name} names {path}, which does not exist"


def test_readme_is_a_front_page():
    """About 10 KB, two pictures that exist, the set-up and test commands, a table of every command,
    links that resolve inside the repository, and no name of granwarp's that does not exist."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert 5_000 <= len(text.encode()) <= 12_000
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(images) == 2 and all((ROOT / i).is_file() for i in images), images
    for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if not re.match(r"[a-z]+://", link):
            assert not link.startswith(("/", "..")) and (ROOT / link).exists(), link
    assert (
        "```bash\n# not run by the tests: it is the test suite\n"
        'python3 -m pip install -e ".[test,ray]" && python3 -m pytest -q\n```' in text
    )
    assert (
        (ROOT / ".ci" / "run")
        .read_text()
        .rstrip()
        .endswith('python3 -m pip install -e ".[test,ray]" && python3 -m pytest -q')
    )
    assert "sphinx-build -W -n docs docs/_build" in text
    assert not re.search(r"\bissue \d|\.\./", text)

    def walk(cmd, path):
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
        else:
            assert f"| `{' '.join(path)}" in text, path

    walk(_cli(), ["granwarp"])
    for dotted in set(re.findall(r"`(granwarp(?:\.\w+)+)", text)):
        _resolve(dotted)
