"""Every command as careful as simulate: its output checked before any work, an existing result
replaced only when it is this same run's (or with --overwrite), one line and exit status 2 otherwise;
a second run to the same target refused; checkpoints that add piles; the options and help that say
what they do; progress that says what it is doing."""

import os
import re

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from granwarp.cli.main import app

TINY = 'name = "tiny"\nrows = 20\nruns = 2\nseed = 3\n'
RESPONSE = (
    'name = "resp"\nmodel = "vector"\ngeometry = "layer"\nrows = 20\nruns = 2\nseed = 11\n'
    "[layer]\nwidth = 64\n[observables]\ndepths = [10, 20]\n"
    "[response]\nforces = [0.1, 1.0]\nangle_deg = 0.0\ndepth = 1\nx = 32.0\n"
)


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def refused(r, *words):
    """Exit 2 with one line on stderr holding every word, and no traceback."""
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "Traceback" not in r.output
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def scene_file(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ---- another run's result is not replaced silently -------------------------------------------------


def test_compare_refuses_another_runs_result_unless_overwrite(tmp_path):
    out = tmp_path / "out"
    base = ["compare", "--runs", "2", "--rows", "20", "-q", "--out", out]
    assert run(*base).exit_code == 0
    before = snapshot(out)
    refused(run(*base, "--seed", "9"), "compare-quick-compare.h5", "--overwrite")
    refused(run(*base[:2], "3", *base[3:]), "--overwrite")  # another --runs
    assert snapshot(out) == before
    assert run(*base).exit_code == 0  # the same run replaces its own
    assert run(*base, "--seed", "9", "--overwrite").exit_code == 0
    with h5py.File(out / "compare-quick-compare.h5") as f:
        assert "seed = 9" in f.attrs["scene_toml"]


def test_compare_and_study_take_the_same_run_options(tmp_path):
    r = run("compare", "--runs", "2", "--rows", "20", "--backend", "gpu", "-q", "--out", tmp_path)
    refused(r, "backend")
    r = run("study", "accuracy", "--rows", "20", "--backend", "gpu", "-q", "--out", tmp_path)
    refused(r, "backend")
    assert list(tmp_path.iterdir()) == []


def test_response_refuses_another_seed_unless_overwrite(tmp_path):
    scene = scene_file(tmp_path, RESPONSE)
    out = tmp_path / "out"
    assert run("response", scene, "-q", "--out", out).exit_code == 0
    before = (out / "resp-response.h5").read_bytes()
    refused(run("response", scene, "-q", "--out", out, "--seed", "12"), "resp-response.h5", "--overwrite")
    assert (out / "resp-response.h5").read_bytes() == before
    assert run("response", scene, "-q", "--out", out, "--seed", "12", "--overwrite").exit_code == 0
    assert (out / "resp-response.h5").read_bytes() != before


def test_study_refuses_another_runs_result_unless_overwrite(tmp_path):
    base = ["study", "accuracy", "--sizes", "2,4", "--tolerances", "1e-9", "--rows", "20", "-q", "--out", tmp_path]
    assert run(*base).exit_code == 0
    before = (tmp_path / "study-quick-accuracy.h5").read_bytes()
    refused(run(*base, "--seed", "5"), "study-quick-accuracy.h5", "--overwrite")
    assert (tmp_path / "study-quick-accuracy.h5").read_bytes() == before
    assert run(*base, "--seed", "5", "--overwrite").exit_code == 0


def test_bench_out_file_is_not_replaced_unless_overwrite(tmp_path, monkeypatch):
    import granwarp.workflows.bench as b

    table = tmp_path / "table.txt"
    table.write_text("an earlier table\n")
    ran = []
    monkeypatch.setattr(b, "run", lambda *a, **k: ran.append(1) or [])
    monkeypatch.setattr(b, "table", lambda timings, device: "the table")
    refused(run("bench", "--no-peers", "--out", table), "table.txt", "--overwrite")
    assert ran == [] and table.read_text() == "an earlier table\n"
    assert run("bench", "--no-peers", "--out", table, "--overwrite").exit_code == 0
    assert ran == [1] and table.read_text() == "the table\n"


def test_report_does_not_replace_figures_unless_overwrite(tmp_path):
    pytest.importorskip("matplotlib")
    scene = scene_file(tmp_path, TINY)
    assert run("simulate", scene, "--no-record", "-q", "--out", tmp_path).exit_code == 0
    figs = tmp_path / "figs"
    figs.mkdir()
    (figs / "pile.png").write_bytes(b"an earlier figure")
    refused(run("report", tmp_path / "tiny.h5", "--out", figs), "pile.png", "--overwrite")
    assert snapshot(figs) == {"pile.png": b"an earlier figure"}
    r = run("report", tmp_path / "tiny.h5", "--out", figs, "--overwrite")
    assert r.exit_code == 0 and "wrote" in r.stdout


# ---- simulate outside its main path ---------------------------------------------------------------


def test_a_file_granwarp_did_not_write_is_not_replaced(tmp_path):
    scene = scene_file(tmp_path, TINY)
    out = tmp_path / "out"
    out.mkdir()
    target = out / "tiny.h5"
    target.write_text("someone's notes\n")
    refused(run("simulate", scene, "--no-record", "-q", "--out", out), "tiny.h5", "not an HDF5 file", "--overwrite")
    assert target.read_text() == "someone's notes\n"
    target.unlink()
    with h5py.File(target, "w") as f:
        f["data"] = [1, 2, 3]
    before = target.read_bytes()
    refused(run("simulate", scene, "--no-record", "-q", "--out", out), "did not write", "--overwrite")
    assert target.read_bytes() == before
    assert run("simulate", scene, "--no-record", "-q", "--out", out, "--overwrite").exit_code == 0
    with h5py.File(target) as f:
        assert "scene_toml" in f.attrs


def test_a_recording_alone_is_not_replaced(tmp_path):
    """An .rrd with no summary beside it, and an .rrd of a scene that writes no summary (hdf5 = false),
    say nothing of the run that made them: refused unless --overwrite."""
    out = tmp_path / "out"
    out.mkdir()
    rrd = out / "tiny.rrd"
    rrd.write_bytes(b"an old recording")
    scene = scene_file(tmp_path, TINY)
    refused(run("simulate", scene, "--record", "-q", "--out", out), "tiny.rrd", "--overwrite")
    no_h5 = scene_file(tmp_path, TINY + "[output]\nhdf5 = false\n", "no-h5.toml")
    refused(run("simulate", no_h5, "--record", "-q", "--out", out), "tiny.rrd", "hdf5 = false", "--overwrite")
    assert snapshot(out) == {"tiny.rrd": b"an old recording"}
    assert run("simulate", no_h5, "--record", "-q", "--out", out, "--overwrite").exit_code == 0
    assert rrd.read_bytes() != b"an old recording"


def test_a_sweep_file_is_not_replaced_by_a_plain_run(tmp_path):
    sweep = scene_file(tmp_path, TINY + "[sweep]\nseed = [3, 4]\n", "sweep.toml")
    plain = scene_file(tmp_path, TINY)
    assert run("simulate", sweep, "-q", "--out", tmp_path).exit_code == 0
    before = (tmp_path / "tiny.h5").read_bytes()
    refused(run("simulate", plain, "--no-record", "-q", "--out", tmp_path), "sweep", "--overwrite")
    assert (tmp_path / "tiny.h5").read_bytes() == before
    assert run("simulate", sweep, "-q", "--out", tmp_path).exit_code == 0  # the same sweep again
    refused(run("simulate", sweep, "-q", "--rows", "10", "--out", tmp_path), "--overwrite")


def test_two_runs_at_once_to_the_same_target_are_refused(tmp_path):
    scene = scene_file(tmp_path, TINY)
    out = tmp_path / "out"
    out.mkdir()
    lock = out / ".tiny.h5.lock"
    lock.write_text(str(os.getpid()))  # a live process holds it
    line = refused(run("simulate", scene, "--no-record", "-q", "--out", out), "tiny.h5", "another granwarp run")
    assert str(os.getpid()) in line
    assert sorted(p.name for p in out.iterdir()) == [".tiny.h5.lock"]
    lock.write_text("999999")  # its process is gone: taken over, and removed at the end
    assert run("simulate", scene, "--no-record", "-q", "--out", out).exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == ["tiny.h5"]


def test_a_refused_or_failed_run_leaves_no_output_folder(tmp_path):
    scene = scene_file(tmp_path, TINY)
    out = tmp_path / "new" / "out"
    r = run("simulate", scene, "--no-record", "-q", "--out", out, "--max-piles", "5")
    refused(r, "--max-piles", "--target-error")
    assert not (tmp_path / "new").exists()
    # a row that cannot be solved, after the lock (and its folders) were made: all of it gone again
    failing = scene_file(tmp_path, TINY + "[solver]\nmax_iterations = 1\n", "failing.toml")
    refused(run("simulate", failing, "--no-record", "-q", "--out", out), "did not converge")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["failing.toml", "scene.toml"]


# ---- checkpoints that add piles ------------------------------------------------------------------


def test_checkpoint_then_a_larger_runs_adds_piles(tmp_path):
    scene = scene_file(tmp_path, TINY)
    base = ["simulate", scene, "--no-record", "-q", "--checkpoint", "--out", tmp_path]
    assert run(*base, "--runs", "3").exit_code == 0
    r = run(*base, "--runs", "7")
    assert r.exit_code == 0, r.output
    assert "1 shards" in r.stdout and "loaded" in r.stdout
    plain = tmp_path / "plain"
    assert run("simulate", scene, "--no-record", "-q", "--runs", "7", "--out", plain).exit_code == 0
    with h5py.File(tmp_path / "tiny.h5") as a, h5py.File(plain / "tiny.h5") as b:
        assert int(a.attrs["piles"]) == int(b.attrs["piles"]) == 7
        names = [n for n in b if isinstance(b[n], h5py.Dataset)]
        assert names and sorted(n for n in a if isinstance(a[n], h5py.Dataset)) == sorted(names)
        for n in names:
            np.testing.assert_array_equal(a[n][()], b[n][()], err_msg=n)


def test_resume_shards_reuse_a_short_last_shard():
    from granwarp.engine.ensemble import resume_shards

    assert resume_shards(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert resume_shards(12, 4, [(0, 4), (4, 6)]) == [(0, 4), (4, 6), (6, 10), (10, 12)]
    assert resume_shards(4, 4, [(0, 8)]) == [(0, 4)]  # a larger run's shard is not cut


def test_default_shard_size_does_not_depend_on_runs():
    import granwarp as gw
    from granwarp.engine.ensemble import default_shard_piles

    s = gw.parse_scene(TINY)
    assert default_shard_piles(s.with_overrides(runs=3)) == default_shard_piles(s.with_overrides(runs=3000))


# ---- options and help ------------------------------------------------------------------------------


def test_version():
    from granwarp import __version__

    r = run("--version")
    assert r.exit_code == 0 and r.stdout.strip() == f"granwarp {__version__}"


def test_help_shows_flags_as_flags_and_the_response_section():
    env = {**os.environ, "COLUMNS": "200"}
    for cmd in (["simulate"], ["compare"], ["response"], ["study", "accuracy"]):
        r = CliRunner().invoke(app, [*cmd, "--help"], env=env)
        (line,) = [ln for ln in r.output.splitlines() if "--quiet" in ln]
        assert "-q" in line and "<bool>" not in line, line
    r = CliRunner().invoke(app, ["response", "--help"], env=env)
    assert "with a [response] section" in r.output


@pytest.mark.parametrize("option", [["--max-piles", "5"], ["--max-seconds", "9"], ["--observable", "mc_outer"]])
def test_target_error_options_alone_are_refused(tmp_path, option):
    refused(run("simulate", "pile-300", "-q", "--out", tmp_path, *option), option[0], "--target-error")
    assert list(tmp_path.iterdir()) == []


def test_bench_numba_peer_without_numba_says_how_to_install(monkeypatch, tmp_path):
    import importlib.util

    import granwarp.workflows.bench as b

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    monkeypatch.setattr(b, "run", lambda *a, **k: pytest.fail("the bench ran"))
    refused(run("bench", "--peer", "numba"), "Numba", "pip install")


def test_a_mistyped_scene_name_gets_did_you_mean(tmp_path):
    line = refused(run("simulate", "pile-4000", "-q", "--out", tmp_path), "pile-4000")
    assert re.search(r"did you mean 'pile-400'", line)


# ---- progress ------------------------------------------------------------------------------------


def test_progress_without_a_terminal_says_building_then_rate_and_time_left(tmp_path):
    scene = scene_file(tmp_path, TINY.replace("runs = 2", "runs = 4"))
    r = run("simulate", scene, "--no-record", "--out", tmp_path)
    assert r.exit_code == 0
    lines = r.stderr.splitlines()
    assert lines[0].startswith("building kernels")
    assert not any("simulating: 0%" in ln for ln in lines[:1])
    steps = [ln for ln in lines if ln.startswith("simulating:")]
    assert len(steps) >= 5 and steps[-1].startswith("simulating: 100%")
    assert any("pile-rows/s" in ln and "left" in ln for ln in steps)


def test_study_times_float32_against_float64_with_warm_kernels(monkeypatch):
    """Every timed precision run has had its kernels (those that keep networks too) built by an
    earlier, untimed run of the same precision."""
    import granwarp as gw
    import granwarp.workflows.study as study

    real = study.simulate
    calls = []

    def spy(scene, piles=None, networks=0, **kw):
        calls.append((scene.precision, bool(networks), len(piles) if piles is not None else kw.get("runs")))
        return real(scene, piles=piles, networks=networks, **kw)

    monkeypatch.setattr(study, "simulate", spy)
    s = gw.load_scene("study-quick").with_overrides(rows=20)
    study.accuracy_study(s, sizes=[2, 4], tolerances=[1e-9])
    for i, (prec, nets, n) in enumerate(calls):
        if nets and n > 1:
            assert (prec, True, 1) in calls[:i], (calls[i], calls[:i])


def test_progress_on_a_terminal_says_building_kernels_until_the_first_row(monkeypatch):
    import io
    import sys

    from granwarp.cli import progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    with progress.ProgressBar(100) as bar:
        before = [t.description for t in bar._rich.tasks]
        bar.update(1, 100)
        after = [t.description for t in bar._rich.tasks]
    assert before == ["building kernels"] and after == ["simulating"]


def test_bench_out_file_advice_names_a_file(tmp_path, monkeypatch):
    # bench's --out is the table's file, not a folder: the advice says --out FILE
    import granwarp.workflows.bench as b

    table = tmp_path / "bench.txt"
    table.write_text("an earlier table\n")
    monkeypatch.setattr(b, "run", lambda *a, **k: pytest.fail("the bench ran"))
    r = run("bench", "--no-peers", "--out", table)
    refused(r, "bench.txt", "--overwrite", "--out FILE")
    assert "--out DIR" not in r.output


@pytest.mark.parametrize(
    "bad, word",
    [
        (["--target-error", "0"], "--target-error: must be between 0 and 1"),
        (["--target-error", "0.1", "--observable", "nosuch"], "--observable: 'nosuch' is not one of"),
        (["--target-error", "0.1", "--max-piles", "0"], "--max-piles: must be an integer >= 1"),
        (["--target-error", "0.1", "--max-seconds", "-1"], "--max-seconds: must be a number of seconds > 0"),
    ],
)
def test_target_error_options_are_checked_first_in_one_line(tmp_path, monkeypatch, bad, word):
    # before the recording's note and before the output is looked at (here a file of another run)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "recordings").mkdir()
    (tmp_path / "recordings" / "pile-400.h5").write_text("not this run's")
    r = run("simulate", "pile-400", *bad, "--rows", "10", "--runs", "2", "--record", "-q")
    refused(r, word)
    assert "recording:" not in r.output
