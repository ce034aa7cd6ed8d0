"""Every file granwarp reads is untrusted (docs/reliability.md, "Reading files"): a crafted summary,
sweep or scene gives one line naming the file and what is wrong (exit 2, no traceback), never a write
outside --out, never a path followed out of the summary's folder, never a hang; a scene value that
a summary cannot store is refused when the scene is checked, not after the run."""

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app
from granwarp.core.errors import GranwarpError, SceneError
from granwarp.core.text import KEPT, SHOWN, STORED
from granwarp.io.summary import RECORDING_HASH_LIMIT, recording_mismatch
from granwarp.scene import MAX_KEY_DEPTH, MAX_SWEEP_RUNS, SCENE_TEXT, scene_from_dict

SMALL = 'name = "{name}"\nrows = 20\nruns = 2\n'
LONGEST_LINE = 2 * SHOWN + 600  # a message: its own words, and at most a cut value or two


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    """A small summary (two figures: floor forces and lambda) to craft from."""
    d = tmp_path_factory.mktemp("untrusted")
    return gw.write_summary(d / "u.h5", gw.simulate(gw.parse_scene(SMALL.format(name="u"))))


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    from granwarp.engine.ray import sweep_scenes
    from granwarp.io.summary import write_sweep

    d = tmp_path_factory.mktemp("untrusted-sweep")
    s = gw.parse_scene(SMALL.format(name="sw") + "[sweep]\nseed = [1, 2]\n")
    return write_sweep(d / "sw.h5", [(label, gw.simulate(sub), p) for label, sub, p in sweep_scenes(s)])


def crafted(src: Path, dst: Path, change) -> Path:
    """A copy of the granwarp file `src` at `dst`, changed in place by change(h5py.File)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        change(f)
    return dst


def one_line(r, path) -> str:
    """The CLI's failure: exit 2, one line on stderr naming `path`, no traceback, no huge value."""
    err = r.stderr.strip()
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert "Traceback" not in r.output and "\n" not in err, err
    assert str(path) in err and len(err) < LONGEST_LINE, err[:2000]
    return err


def bounded(code: str, seconds: float) -> str:
    """Run `code` in a fresh Python; it must end within `seconds` (a hang fails the test, not the suite)."""
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=seconds)
    except subprocess.TimeoutExpired:
        pytest.fail(f"still running after {seconds} s: {code[:200]}")
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout


def _replace(name, data):
    def change(f):
        del f[name]
        f[name] = data

    return change


# ---- report: nothing written outside --out -----------------------------------------------------


def _files(root: Path) -> set:
    return {p for p in root.rglob("*")}


@pytest.mark.parametrize("group", ["ABSOLUTE", "../..", "../escaped"])
def test_report_writes_nothing_outside_out_whatever_a_sweep_names_its_groups(sweep, tmp_path, group):
    if group == "ABSOLUTE":
        group = str(tmp_path / "escaped")

    def rename(f):
        parent = group.strip("/").rpartition("/")[0]
        if parent:
            f.require_group(parent)
        f.move("sweep_000", group)
        f.attrs["sweep_groups"] = f"{group}, sweep_001"

    path = crafted(sweep, tmp_path / "deep" / "in" / "sw.h5", rename)
    out = tmp_path / "deep" / "in" / "figs"
    before = _files(tmp_path)
    r = CliRunner().invoke(app, ["report", str(path), "--out", str(out)])
    assert r.exit_code == 0, r.output
    new = _files(tmp_path) - before
    assert new and all(p == out or out in p.parents for p in new), sorted(map(str, new))
    # each sub-run's figures in the folder of its place in the sweep
    assert (out / "sweep_000" / "lambda.png").is_file() and (out / "sweep_001" / "lambda.png").is_file()


# ---- report: the recording is found by its file name only, and hashed under a limit -------------


def _name_recording(summary: Path, dst: Path, name: str, digest: str) -> Path:
    def change(f):
        f.attrs["recording"] = name
        f.attrs["recording_sha256"] = digest

    return crafted(summary, dst, change)


@pytest.mark.parametrize("name", ["../secret.rrd", "ABSOLUTE", "../../../../etc/passwd"])
def test_a_recording_attribute_that_is_a_path_is_not_followed(summary, tmp_path, name):
    secret = tmp_path / "secret.rrd"
    secret.write_bytes(b"someone else's file")
    name = str(secret) if name == "ABSOLUTE" else name
    digest = hashlib.sha256(secret.read_bytes()).hexdigest()
    path = _name_recording(summary, tmp_path / "in" / "u.h5", name, digest)
    said = recording_mismatch(path)
    assert said is not None and "is not a file name; no recording is checked" in said, said


def test_a_recording_that_is_a_link_or_a_pipe_is_not_read(summary, tmp_path):
    secret = tmp_path / "secret.rrd"
    secret.write_bytes(b"someone else's file")
    path = _name_recording(summary, tmp_path / "in" / "u.h5", "u.rrd", hashlib.sha256(secret.read_bytes()).hexdigest())
    (path.parent / "u.rrd").symlink_to(secret)
    said = recording_mismatch(path)
    assert said is not None and "is a link; it is not followed" in said, said
    (path.parent / "u.rrd").unlink()
    os.mkfifo(path.parent / "u.rrd")  # opening a pipe to read would wait for a writer for good
    said = recording_mismatch(path)
    assert said is not None and "is not a regular file" in said, said


def test_a_recording_over_the_limit_is_named_not_hashed_within_seconds(summary, tmp_path):
    path = _name_recording(summary, tmp_path / "u.h5", "u.rrd", "0" * 64)
    with open(tmp_path / "u.rrd", "wb") as f:
        f.truncate(1 << 40)  # 1 TB, sparse: hashing it would take about an hour
    t = time.perf_counter()
    said = bounded(f"from granwarp.io.summary import recording_mismatch as m; print(m({str(path)!r}))", 60)
    assert f"is {1 << 40} bytes, over the {RECORDING_HASH_LIMIT} report hashes" in said, said
    assert time.perf_counter() - t < 60
    # one just under the limit is hashed: a wrong digest is found
    with open(tmp_path / "u.rrd", "wb") as f:
        f.truncate(1000)
    assert "its sha256 differs" in recording_mismatch(path)


# ---- report: strings read from a file are cut before they are drawn or printed -------------------


def test_a_huge_scene_name_in_a_summary_is_cut_before_drawing(summary, tmp_path):
    path = crafted(summary, tmp_path / "u.h5", lambda f: f.attrs.__setitem__("scene_name", "x" * 20_000_000))
    out = tmp_path / "figs"
    code = (
        "import sys; from granwarp.cli.main import main; "
        f"sys.argv = ['granwarp', 'report', {str(path)!r}, '--out', {str(out)!r}]; main()"
    )
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail("granwarp report still drawing a 20 MB scene name after 240 s")
    assert p.returncode == 0, p.stderr[-2000:]
    assert (out / "lambda.png").is_file() and max(map(len, (p.stdout + p.stderr).splitlines())) < LONGEST_LINE


def test_long_text_read_from_a_summary_is_cut(summary, tmp_path):
    from granwarp.core.plotting import title
    from granwarp.io.summary import load_summary

    def change(f):
        f.attrs["scene_name"] = "n" * (KEPT + 10)
        f["model"] = np.array(["m" * (KEPT + 10)], dtype=object)

    loaded = load_summary(crafted(summary, tmp_path / "c.h5", change))
    assert loaded["attrs"]["scene_name"] == "n" * KEPT + "..." and loaded["vars"]["model"][0] == "m" * KEPT + "..."
    t = title({"scene_name": "x" * 100_000, "piles": "y" * 100_000, "rows": 3})
    assert len(t) < 3 * SHOWN + 50 and "x" * SHOWN + "..." in t


# ---- crafted summaries: one line naming the file and what is wrong --------------------------------


CRAFTED = {
    "a variable of text": (_replace("floor_fy", np.array([b"a", b"b"])), "cannot draw floor"),
    "a variable of another shape": (_replace("lambda_row", np.ones((2, 2, 2))), "cannot draw lambda"),
    "a variable of compound values": (
        _replace("lambda", np.zeros(2, dtype=[("a", "f8"), ("b", "i4")])),
        "variable 'lambda' holds",
    ),
    "an attribute missing": (lambda f: f.attrs.__delitem__("rows"), "the file has no 'rows'"),
    "an attribute of the wrong type": (
        lambda f: (f.attrs.__setitem__("geometry", "layer"), f.attrs.__setitem__("layer_width", "wide")),
        "attribute layer_width must be a number, got 'wide'",
    ),
    "a study without its data": (lambda f: f.attrs.__setitem__("granwarp_file", "study"), "cannot draw accuracy"),
    "a response without its data": (
        lambda f: f.attrs.__setitem__("granwarp_file", "response"),
        "cannot draw response: the file has no 'force'",
    ),
    "a link to another file": (
        lambda f: f.__setitem__("lambda_extra", h5py.ExternalLink("/nonexistent/other.h5", "/x")),
        "links to another file",
    ),
}


@pytest.mark.parametrize("case", list(CRAFTED))
def test_report_on_a_crafted_summary_is_one_line(summary, tmp_path, case):
    change, want = CRAFTED[case]
    path = crafted(summary, tmp_path / "c.h5", change)
    r = CliRunner().invoke(app, ["report", str(path), "--out", str(tmp_path / "figs")])
    assert want in one_line(r, path)


CRAFTED_SWEEPS = {
    "more groups than a sweep has": (
        lambda f: f.attrs.__setitem__("sweep_groups", ", ".join(["sweep_000"] * (MAX_SWEEP_RUNS + 1))),
        f"names {MAX_SWEEP_RUNS + 1} sweep groups; a granwarp sweep has at most {MAX_SWEEP_RUNS}",
    ),
    "a group it names but lacks": (lambda f: f.attrs.__setitem__("sweep_groups", "sweep_000, gone"), "no group 'gone'"),
    "sweep_groups not text": (
        lambda f: f.attrs.__setitem__("sweep_groups", np.int64(5)),
        "attribute sweep_groups must be text",
    ),
    "a link to another file": (
        lambda f: f.__setitem__("sweep_002", h5py.ExternalLink("/nonexistent/other.h5", "/x")),
        "links to another file",
    ),
}


@pytest.mark.parametrize("case", list(CRAFTED_SWEEPS))
def test_report_and_open_result_on_a_crafted_sweep_are_one_line(sweep, tmp_path, case):
    change, want = CRAFTED_SWEEPS[case]
    path = crafted(sweep, tmp_path / "c.h5", change)
    if case == "a link to another file":
        with h5py.File(path, "r+") as f:
            f.attrs["sweep_groups"] = "sweep_000, sweep_001, sweep_002"
    r = CliRunner().invoke(app, ["report", str(path), "--out", str(tmp_path / "figs")])
    assert want in one_line(r, path)
    with pytest.raises(GranwarpError, match="links to another file|" + want) as e:
        gw.open_result(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_open_result_on_a_damaged_file_is_one_line(summary, tmp_path):
    pytest.importorskip("xarray")
    # a dimension's scale taken away: xarray's own reader fails inside (an AttributeError)
    path = crafted(summary, tmp_path / "c.h5", lambda f: f.__delitem__("x"))
    with pytest.raises(GranwarpError, match="not a granwarp HDF5 file, or a damaged one") as e:
        gw.open_result(path)
    assert str(path) in str(e.value) and len(str(e.value)) < LONGEST_LINE


# ---- scenes: strings a summary cannot store are refused when the scene is checked -----------------


@pytest.mark.parametrize(
    "text, key, want",
    [
        ('description = "a\\u0000b"', "description", "NUL character"),
        ('[output]\ndir = "out\\u0000put"', "output.dir", "NUL character"),
    ],
)
def test_a_string_hdf5_cannot_store_is_refused_by_key(text, key, want):
    with pytest.raises(SceneError, match=rf"{key}: .*{want}"):
        gw.parse_scene(SMALL.format(name="s") + text)


def test_strings_from_python_are_checked_as_well():
    base = {"name": "s", "rows": 5}
    with pytest.raises(SceneError, match="description: is not valid UTF-8"):
        scene_from_dict({**base, "description": "a\udc80b"})
    with pytest.raises(SceneError, match=f"description: is {STORED + 1} characters long; at most {STORED}"):
        scene_from_dict({**base, "description": "d" * (STORED + 1)})
    assert scene_from_dict({**base, "description": "d" * STORED}).description == "d" * STORED
    with pytest.raises(SceneError, match="output.dir: holds a NUL"):
        gw.parse_scene(SMALL.format(name="s")).with_overrides(output_dir="a\x00b")


def test_simulate_refuses_a_nul_description_before_the_run(tmp_path):
    scene = tmp_path / "nul.toml"
    scene.write_text(SMALL.format(name="nul") + 'description = "a\\u0000b"\n')
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path / "o")])
    assert "description: holds a NUL character" in one_line(r, scene)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


# ---- scenes: sweeps, nesting and sizes bounded before any work ----------------------------------


EIGHT_BY_TEN = (
    SMALL.format(name="big")
    + "[sweep]\n"
    + "".join(
        f'"{k}" = [{", ".join(str(v) for v in range(1, 11))}]\n'
        for k in (
            "rows",
            "runs",
            "seed",
            "weight",
            "angles.min_deg",
            "layer.width",
            "solver.tolerance",
            "observables.window",
        )
    )
)


def test_a_sweep_of_too_many_combinations_is_refused_at_once():
    assert len(EIGHT_BY_TEN) < 700
    t = time.perf_counter()
    said = bounded(
        "import granwarp\ntry:\n    granwarp.parse_scene(" + repr(EIGHT_BY_TEN) + ")\n"
        "except granwarp.GranwarpError as e:\n    print(e)",
        60,
    )
    assert (
        f"sweep: 100000000 combinations (10 x 10 x 10 x 10 x 10 x 10 x 10 x 10 values of 8 keys); a sweep runs at most {MAX_SWEEP_RUNS}"
        in said
    )
    assert time.perf_counter() - t < 60


def test_a_sweep_at_the_limit_is_checked_and_one_over_it_refused():
    values = ", ".join(str(v) for v in range(1, MAX_SWEEP_RUNS + 1))
    s = gw.parse_scene(SMALL.format(name="edge") + f"[sweep]\nseed = [{values}]\n")
    assert len(s.sweep[0][1]) == MAX_SWEEP_RUNS
    with pytest.raises(SceneError, match=f"sweep: {MAX_SWEEP_RUNS + 1} combinations"):
        gw.parse_scene(SMALL.format(name="edge") + f"[sweep]\nseed = [0, {values}]\n")


@pytest.mark.parametrize(
    "tail, want",
    [
        ("a = " + "[" * 5000 + "]" * 5000, "nests arrays or tables too deeply"),
        ("a = " + "{b = " * 5000 + "1" + "}" * 5000, "nests arrays or tables too deeply"),
        ("a" + ".a" * 5000 + " = 1", f"nests a key more than {MAX_KEY_DEPTH} levels deep"),
        ("[a" + ".a" * 5000 + "]", f"nests a key more than {MAX_KEY_DEPTH} levels deep"),
    ],
    ids=["arrays", "inline tables", "dotted key", "table header"],
)
def test_deeply_nested_toml_is_one_line(tail, want):
    with pytest.raises(SceneError, match=want) as e:
        gw.parse_scene(SMALL.format(name="deep") + tail)
    assert len(str(e.value)) < LONGEST_LINE


def test_dots_in_strings_numbers_and_comments_are_no_nesting():
    dots = ".".join(["part"] * (2 * MAX_KEY_DEPTH))
    s = gw.parse_scene(
        SMALL.format(name="dots")
        + f'description = "{dots}"  # {dots}\n[angles]\nmin_deg = 30.5\n[sweep]\n"angles.max_deg" = [50.25, 60.5]\n'
    )
    assert s.description == dots


def test_a_scene_file_too_large_is_refused_before_it_is_read(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text(SMALL.format(name="big") + ("# a comment line\n" * (4 * SCENE_TEXT // 17 + 1)))
    with pytest.raises(SceneError, match=f"bytes \\(a scene holds at most {SCENE_TEXT} characters\\)"):
        gw.load_scene(p)


def test_a_scene_text_over_the_limit_is_refused_and_a_long_one_under_it_read():
    with pytest.raises(SceneError, match=f"its text is {SCENE_TEXT + 1} characters long; at most {SCENE_TEXT}"):
        gw.parse_scene("#" * (SCENE_TEXT + 1))
    # 12,000 depths: 73,000 characters of a real scene
    depths = ", ".join(map(str, range(1, 12_001)))
    s = gw.parse_scene(f'name = "deep"\nrows = 12000\n[observables]\ndepths = [{depths}]\n')
    assert len(s.depths) == 12_000


# ---- messages cut the values they echo ------------------------------------------------------------


@pytest.mark.parametrize(
    "tail",
    ['rows = "' + "r" * 50_000 + '"', "k" * 50_000 + " = 1", '[sweep]\nseed = ["' + "s" * 50_000 + '"]'],
    ids=["a value", "a key", "a sweep value"],
)
def test_a_message_cuts_the_huge_value_it_names(tmp_path, tail):
    scene = tmp_path / "huge.toml"
    scene.write_text('name = "huge"\nruns = 2\n' + ("" if tail.startswith("rows") else "rows = 5\n") + tail + "\n")
    with pytest.raises(SceneError) as e:
        gw.load_scene(scene)
    assert "..." in str(e.value) and len(str(e.value)) < LONGEST_LINE, len(str(e.value))
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path / "o")])
    one_line(r, scene)


ODD = [
    "x", "", "a\x00b", 2**70, -(2**63), -1, 0, 1.5, float("nan"), float("inf"), True,
    [], [1], [[1]], {}, {"a": 1}, [[[[[]]]]], "x" * 5000, [1.5, "a"], "a\udc80",
]  # fmt: skip


def test_any_value_in_any_key_of_any_builtin_scene_is_a_scene_error():
    import importlib.resources
    import tomllib

    from granwarp.scene import _sections, _sweepable, builtin_scene_names

    cases = []
    for name in builtin_scene_names():
        data = tomllib.loads(importlib.resources.files("granwarp").joinpath("scenes", f"{name}.toml").read_text())
        for k, v in data.items():
            subs = [(k, kk) for kk in v] if isinstance(v, dict) else [(k,)]
            cases += [(data, key, odd) for key in subs for odd in ODD]
    base = {"name": "f", "rows": 5, "runs": 2}
    cases += [(base, (section,), odd) for section in _sections() for odd in ODD]
    cases += [(base, ("sweep", key), [odd]) for key in sorted(_sweepable()) for odd in ODD]
    for data, key, odd in cases:
        d = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
        (d.setdefault(key[0], {}) if len(key) == 2 else d)[key[-1]] = odd
        try:
            scene_from_dict(d)
        except SceneError as e:
            assert len(str(e)) < 10 * LONGEST_LINE, (key, len(str(e)))
        except Exception as e:  # noqa: BLE001 (what the test looks for: anything but a SceneError)
            pytest.fail(f"{key} = {odd!r:.50}: {type(e).__name__}: {e}")


def test_a_key_with_a_line_break_is_named_on_one_line(tmp_path):
    scene = tmp_path / "break.toml"
    scene.write_text(SMALL.format(name="break") + '"bad\\nkey" = 1\n')
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path / "o")])
    assert "bad\\nkey: unknown key" in one_line(r, scene)


# ---- figure folders: a link there is refused, never followed ------------------------------------


def test_report_into_a_figure_folder_that_is_a_link_is_refused_and_writes_nothing_there(summary, tmp_path):
    src = crafted(summary, tmp_path / "d" / "u.h5", lambda f: None)
    (tmp_path / "o").mkdir()
    (tmp_path / "d" / "u-report").symlink_to(tmp_path / "o")
    r = CliRunner().invoke(app, ["report", str(src)])
    assert "a symbolic link" in one_line(r, tmp_path / "d" / "u-report")
    assert list((tmp_path / "o").iterdir()) == []


@pytest.mark.parametrize("what", ["link", "file"])
def test_a_figure_is_never_saved_through_a_link_or_into_what_is_not_a_folder(tmp_path, what):
    """plotting.save is where every command's figures (report, compare, response, study) are written."""
    from granwarp.core import plotting

    (tmp_path / "o").mkdir()
    folder = tmp_path / "x-compare-report"
    folder.symlink_to(tmp_path / "o") if what == "link" else folder.write_text("")
    plt = plotting.pyplot()
    with pytest.raises(GranwarpError, match="a symbolic link" if what == "link" else "not a folder"):
        plotting.save(plt.figure(), folder / "compare.png")
    plt.close("all")
    assert list((tmp_path / "o").iterdir()) == []


# ---- datasets whose values live in other files, and links that go round ---------------------------


def _elsewhere(kind: str, other: Path):
    """A change that replaces the summary's first variable by a dataset read from `other`."""

    def change(f):
        name = next(n for n in f if isinstance(f[n], h5py.Dataset))
        del f[name]
        if kind == "external":
            f.create_dataset(name, shape=(8,), dtype="u1", external=[(str(other), 0, 8)])
        elif kind == "virtual":
            with h5py.File(other, "w") as o:
                o["x"] = np.arange(8.0)
            layout = h5py.VirtualLayout(shape=(8,), dtype="f8")
            layout[:] = h5py.VirtualSource(str(other), "x", shape=(8,))
            f.create_virtual_dataset(name, layout)
        else:
            f[name] = h5py.SoftLink("/" + name)

    return change


@pytest.mark.parametrize(
    "kind, want",
    [
        ("external", "keeps its values in another file"),
        ("virtual", "is a virtual dataset"),
        ("a soft link to itself", "not a granwarp HDF5"),
    ],
)
def test_a_dataset_read_from_another_file_or_a_link_loop_is_one_line(summary, tmp_path, kind, want):
    other = tmp_path / ("secret" if kind == "external" else "other.h5")
    if kind == "external":
        other.write_bytes(b"secret!!")
    path = crafted(summary, tmp_path / "c.h5", _elsewhere(kind, other))
    if kind != "a soft link to itself":
        r = CliRunner().invoke(app, ["report", str(path), "--out", str(tmp_path / "figs")])
        assert want in one_line(r, path)
    with pytest.raises(GranwarpError, match=want) as e:
        gw.open_result(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_a_dataset_kept_in_a_fifo_is_refused_without_a_hang(summary, tmp_path):
    os.mkfifo(tmp_path / "fifo")
    path = crafted(summary, tmp_path / "c.h5", _elsewhere("external", tmp_path / "fifo"))
    code = (
        "import granwarp as gw\nfrom granwarp.core.errors import GranwarpError\nfrom granwarp.io.summary import load_summary\n"
        f"for read in (gw.open_result, load_summary):\n    try:\n        read({str(path)!r})\n"
        "    except GranwarpError as e:\n        print(e)\n"
    )
    assert bounded(code, 60).count("keeps its values in another file") == 2


def test_a_recording_that_is_a_folder_is_named_as_not_a_regular_file(summary, tmp_path):
    path = _name_recording(summary, tmp_path / "in" / "u.h5", "u.rrd", "0" * 64)
    (path.parent / "u.rrd").mkdir()
    said = recording_mismatch(path)
    assert said is not None and "is not a regular file" in said, said


@pytest.mark.parametrize("command, name", [("simulate", "s.toml"), ("report", "q.h5"), ("analyse", "a.h5")])
def test_a_fifo_given_as_the_input_is_not_a_regular_file_not_missing(tmp_path, command, name):
    os.mkfifo(tmp_path / name)
    r = CliRunner().invoke(app, [command, str(tmp_path / name)])
    err = one_line(r, tmp_path / name)
    assert "not a regular file" in err and "no such" not in err, err


def test_analyse_reads_a_crafted_summary_as_untrusted(summary, tmp_path):
    """A summary whose stored-network variables link to another file, or whose scene text is huge, is one
    line (analyse reads through load_summary's checks; its own are in tests/test_analyse.py)."""
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    linked = crafted(summary, tmp_path / "l.h5", lambda f: f.__setitem__("net_k", h5py.ExternalLink(str(other), "x")))
    err = one_line(CliRunner().invoke(app, ["analyse", str(linked)]), linked)
    assert "links to another file" in err, err
    huge = crafted(summary, tmp_path / "h.h5", lambda f: f.attrs.__setitem__("scene_toml", "x" * (SCENE_TEXT + 10)))
    err = one_line(CliRunner().invoke(app, ["analyse", str(huge)]), huge)
    assert "scene_toml" in err, err
