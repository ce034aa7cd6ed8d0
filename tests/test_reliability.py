"""What a user can rely on when things go wrong: runs that cannot fit are refused before they start
(also under an address-space limit), output paths that cannot be made get one line, and a recording
that cannot be closed does not hang the run (tests/test_output_safety.py: the pair's commit)."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import granwarp as gw

ROOT = Path(__file__).resolve().parents[1]

# each case: a scene, and what the refusal must say is the largest part of the memory it needs
_TOO_BIG = {
    "rows": ('name = "a"\nrows = 10000000\nruns = 2\n', "row buffers"),
    "runs": ('name = "b"\nrows = 1\nruns = 100000000\n', "pile lists"),
    "depths": (
        'name = "c"\nrows = 12000\nruns = 2\n[observables]\nforce_distribution = true\n'
        "depths = [" + ", ".join(map(str, range(1, 12001))) + "]\n",
        "observables",
    ),
    "networks": ('name = "d"\nrows = 2500\nruns = 8\n[observables]\nnetwork_piles = 8\n', "networks"),
    "layer": ('name = "e"\nrows = 10\nruns = 2\ngeometry = "layer"\n[layer]\nwidth = 30000000\n', "row buffers"),
    "capacity": ('name = "f"\nrows = 10\nruns = 2\n[run]\ncapacity = 1000000000\n', "row buffers"),
}


def test_runs_that_cannot_fit_under_an_address_space_limit_are_refused_up_front():
    """Under RLIMIT_AS (ulimit -v) a run is checked against what the limit leaves, not MemAvailable:
    every case gets one GranwarpError naming its largest part, before any pile is solved."""
    script = textwrap.dedent("""
        import json, resource, sys
        import granwarp as gw
        from granwarp.engine.ensemble import memory_available
        with open("/proc/self/status") as f:
            size = next(int(l.split()[1]) * 1024 for l in f if l.startswith("VmSize:"))
        resource.setrlimit(resource.RLIMIT_AS, (size + (3 << 30), resource.RLIM_INFINITY))
        out = {"available": memory_available("cpu")}
        for name, (text, _) in json.loads(sys.argv[1]).items():
            try:
                gw.simulate(gw.parse_scene(text + "[recording]\\nenabled = false\\n"), workers=2)
                out[name] = "ran"
            except gw.GranwarpError as e:
                out[name] = str(e)
            except MemoryError as e:
                out[name] = "MemoryError " + str(e)
        print(json.dumps(out))
    """)
    run = subprocess.run(
        [sys.executable, "-c", script, json.dumps(_TOO_BIG)], capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out.pop("available") < 3.1 * 2**30  # the limit, not the machine's memory
    for name, (_, part) in _TOO_BIG.items():
        msg = out[name]
        assert msg.startswith("this run needs about") and "GiB are available to this process" in msg, (name, msg)
        largest = msg.split("(GiB: ")[1].split(",")[0].split(";")[0]
        assert largest.startswith(part), (name, msg)


def test_memory_estimate_counts_what_grows_with_the_scene():
    from granwarp.engine.ensemble import memory_needed

    base = gw.parse_scene('name = "m"\nrows = 2000\nruns = 8\n')
    many = gw.parse_scene(
        'name = "m"\nrows = 2000\nruns = 8\n[observables]\nforce_distribution = true\n'
        "depths = [" + ", ".join(map(str, range(100, 2001, 100))) + "]\n"
    )
    a, b = memory_needed(base, 2), memory_needed(many, 2)
    assert b["observables"] > 20 * 262_000 * 2 > a["observables"]  # 20 histograms of 32770 bins
    n0, n4 = memory_needed(base, 2, networks=0), memory_needed(base, 2, networks=4)
    assert n0["networks"] == 0 and n4["networks"] >= 4 * 2000 * (2 * 2000 + 32) * 6 * 8
    wide = gw.parse_scene('name = "m"\nrows = 2000\nruns = 8\n[run]\ncapacity = 400000\n')
    assert memory_needed(wide, 2)["row buffers"] > 50 * memory_needed(base, 2)["row buffers"]


def test_a_sweep_whose_later_combination_cannot_fit_is_refused_before_the_first(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import granwarp
    from granwarp.cli.main import app

    scene = tmp_path / "s.toml"
    scene.write_text(
        'name = "sw"\nrows = 10\nruns = 2\n[recording]\nenabled = false\n[sweep]\nrows = [10, 200000000]\n'
    )
    solved = []
    monkeypatch.setattr(granwarp, "simulate", lambda sub, *a, **k: solved.append(sub.rows))
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path / "o"), "-q"])
    assert r.exit_code == 2 and "this run needs about" in r.output and "200000000 rows" in r.output, r.output
    assert solved == [] and not (tmp_path / "o" / "sw.h5").exists()


def _cli(args):
    from typer.testing import CliRunner

    from granwarp.cli.main import app

    return CliRunner().invoke(app, args)


_TINY = 'name = "t"\nrows = 12\nruns = 2\n'


def test_out_paths_that_cannot_be_made_get_one_line_before_any_work(tmp_path):
    scene = tmp_path / "t.toml"
    scene.write_text(_TINY)
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    for out, want in [
        (tmp_path / "a", "is a link that leads nowhere (a loop, or a missing target)"),
        (tmp_path / "a" / "deeper", "is a link that leads nowhere"),
        (tmp_path / ("x" * 300), "a folder name of 300 bytes"),
        (tmp_path / "gone", "link that leads nowhere"),
    ]:
        if out.name == "gone":
            out.symlink_to(tmp_path / "missing")
        r = _cli(["simulate", str(scene), "--out", str(out), "-q"])
        assert r.exit_code == 2 and want in r.output and "Traceback" not in r.output, (out.name, r.output)
        assert len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "missing").exists()


def test_a_recording_path_that_is_a_folder_is_refused_before_the_summary_is_written(tmp_path):
    scene = tmp_path / "t.toml"
    scene.write_text(_TINY + "[recording]\nenabled = true\n")
    (tmp_path / "o" / "t.rrd").mkdir(parents=True)
    r = _cli(["simulate", str(scene), "--out", str(tmp_path / "o"), "-q"])
    assert r.exit_code == 2 and "t.rrd is a folder, not a file path" in r.output, r.output
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["t.rrd"]


def test_a_checkpoint_that_cannot_be_saved_says_so_and_leaves_no_folders(tmp_path, monkeypatch):
    import errno

    from granwarp.engine import checkpoints

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoints, "_save", full)
    scene = tmp_path / "t.toml"
    scene.write_text(_TINY)
    r = _cli(["simulate", str(scene), "--out", str(tmp_path / "new" / "out"), "--checkpoint", "-q"])
    assert r.exit_code == 2 and "--checkpoint: cannot save" in r.output and "No space left on device" in r.output
    assert "nothing was kept" in r.output and "Traceback" not in r.output, r.output
    assert not (tmp_path / "new").exists()  # neither the shards' folder nor the --out folders


def test_a_failed_run_leaves_none_of_the_out_folders_it_made(tmp_path):
    scene = tmp_path / "t.toml"
    scene.write_text(_TINY + "[solver]\nmax_iterations = 1\n[recording]\nenabled = true\n")
    (tmp_path / "kept").mkdir()
    r = _cli(["simulate", str(scene), "--out", str(tmp_path / "kept" / "x" / "y"), "-q"])
    assert r.exit_code == 2 and "did not converge" in r.output, r.output
    assert list((tmp_path / "kept").iterdir()) == []


def test_a_recording_whose_file_will_not_close_stops_the_run_with_one_line_not_a_hang(tmp_path, monkeypatch):
    """rerun's file sink can block for good in its last flush on a full disk: closing is bounded, the
    run ends with one line and exit 2, and neither file is written."""
    import threading
    import time

    import rerun as rr

    from granwarp.io import recording

    released = threading.Event()
    monkeypatch.setattr(rr.RecordingStream, "disconnect", lambda self: released.wait(30))
    monkeypatch.setattr(recording.Recorder, "close_seconds", 0.5)
    monkeypatch.setattr(rr, "unregister_shutdown", lambda: None)  # this test's process keeps rerun's exit hook
    scene = tmp_path / "t.toml"
    scene.write_text(_TINY + "[recording]\nenabled = true\n")
    t0 = time.perf_counter()
    r = _cli(["simulate", str(scene), "--out", str(tmp_path / "o"), "-q"])
    released.set()
    assert time.perf_counter() - t0 < 20
    assert r.exit_code == 2 and "cannot write" in r.output and "t.rrd" in r.output, r.output
    assert "did not close within 0.5 s" in r.output or "no space left" in r.output
    assert not (tmp_path / "o" / "t.h5").exists() and not (tmp_path / "o" / "t.rrd").exists()


def test_a_target_error_run_keeps_the_networks_the_scene_asks_for_not_one_per_batch():
    import numpy as np

    from granwarp.workflows.study import target_run

    s = gw.parse_scene('name = "n"\nrows = 20\nruns = 6\n[observables]\nnetwork_piles = 2\n')
    tr = target_run(s, 1e-12, "lambda", max_piles=8, batch=3)
    assert tr.result.n_piles == 8 and sorted(tr.result.networks) == [0, 1]
    plain = gw.simulate(s, piles=range(8))
    assert sorted(plain.networks) == [0, 1]
    for p in (0, 1):
        for a, b in zip(tr.result.networks[p], plain.networks[p]):
            np.testing.assert_array_equal(a.V, b.V)


def test_a_ray_address_where_nothing_answers_is_refused_in_seconds(tmp_path):
    import time

    pytest.importorskip("ray")
    scene = tmp_path / "t.toml"
    scene.write_text(_TINY)
    t0 = time.perf_counter()
    for address, want in [
        ("127.0.0.1:1", "--ray-address: nothing answers at 127.0.0.1:1"),
        ("nonsense", "--ray-address: 'nonsense' is not HOST:PORT"),
    ]:
        r = _cli(["simulate", str(scene), "--out", str(tmp_path / "o"), "--ray-address", address, "-q"])
        assert r.exit_code == 2 and want in r.output and "Traceback" not in r.output, r.output
    assert time.perf_counter() - t0 < 30 and not (tmp_path / "o").exists()


def test_a_shard_that_fails_on_ray_gives_its_error_in_one_line(tmp_path):
    pytest.importorskip("ray")
    scene = tmp_path / "t.toml"
    scene.write_text('name = "t"\nrows = 40\nruns = 4\n[solver]\nmax_iterations = 1\n')
    r = _cli(["simulate", str(scene), "--out", str(tmp_path / "o"), "--ray", "-q"])
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    assert "rollover fixpoint did not converge within 1 sweep pairs" in r.output.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "extra, args, want",
    [
        ("[sweep]\nrows = [10, 12]\n", ["--checkpoint"], "--checkpoint: not for a scene with a [sweep]"),
        ("", ["--checkpoint", "--ray"], "--checkpoint: not with --ray"),
        ("", ["--target-error", "0.1", "--ray"], "--target-error: not with --ray"),
        ("[sweep]\nrows = [10, 12]\n", ["--target-error", "0.1"], "--target-error: not with a [sweep]"),
        ("", ["--target-error", "0.1", "--checkpoint"], "--target-error: not with --checkpoint"),
    ],
)
def test_options_that_would_be_silently_ignored_are_refused(tmp_path, extra, args, want):
    scene = tmp_path / "t.toml"
    scene.write_text(_TINY + extra)
    r = _cli(["simulate", str(scene), "--out", str(tmp_path / "o"), "-q", *args])
    assert r.exit_code == 2 and want in r.output and len(r.output.strip().splitlines()) == 1, r.output
    assert not (tmp_path / "o").exists()


def test_sigterm_mid_run_unwinds_like_ctrl_c_and_leaves_no_temporaries(tmp_path):
    import time

    scene = tmp_path / "t.toml"
    # long enough (seconds of solving) that the signal lands mid-run, not in the commit at its end
    scene.write_text('name = "t"\nrows = 1000\nruns = 128\n[recording]\nenabled = true\n')
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [sys.executable, "-m", "granwarp.cli.main", "simulate", str(scene), "--out", str(out), "-q"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.perf_counter()
    while not list(out.glob(".t.rrd.*.tmp")) and time.perf_counter() - t0 < 120 and proc.poll() is None:
        time.sleep(0.05)
    assert list(out.glob(".t.rrd.*.tmp")), "the run never started its recording"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert not out.exists() or list(out.iterdir()) == []


def test_shard_temporaries_of_a_killed_run_are_removed_when_the_folder_is_claimed_again(tmp_path):
    from granwarp.engine.checkpoints import PileCheckpoints

    s = gw.parse_scene(_TINY)
    folder = tmp_path / "local"
    PileCheckpoints(folder, s, 2, None)
    dead = folder / ".piles-00000000-00000002.shard.999999.abc123.tmp"  # no such process (pids are at most 2**22)
    dead.write_bytes(b"half a shard")
    alive = folder / f".piles-00000002-00000004.shard.{os.getpid()}.def456.tmp"
    alive.write_bytes(b"being written")
    theirs = folder / ".notes.999999.abc123.tmp"  # a temporary name, but not of a shard
    theirs.write_bytes(b"a user's")
    PileCheckpoints(folder, s, 2, None)
    assert not dead.exists() and alive.exists() and theirs.exists()


def test_a_shard_that_holds_something_else_than_a_result_is_refused_by_name(tmp_path):
    """A well-formed shard file (header, checksum, an npz archive) whose payload is not a result."""
    import io
    import zipfile

    from granwarp.core.errors import GranwarpError
    from granwarp.engine import checkpoints
    from granwarp.engine.ensemble import run_checkpointed

    s = gw.parse_scene(_TINY)
    folder = tmp_path / "local"
    ck = checkpoints.PileCheckpoints(folder, s, 2, None)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("values.json", '{"a": 1}')
    data = buf.getvalue()
    meta = {"format": checkpoints.ACCUMULATOR_FORMAT, "fingerprint": ck.key, "shard": [0, 2], "bytes": len(data)}
    meta["sha256"] = checkpoints._digest(ck.key, [0, 2], data)
    ck.path(0, 2).write_bytes(b"granwarp-shard " + json.dumps(meta).encode() + b"\n" + data)
    with pytest.raises(
        GranwarpError, match=r"piles-00000000-00000002\.shard: not a shard of this run: it has no value n_piles"
    ):
        run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)


def test_without_a_home_folder_warp_caches_kernels_in_a_private_temporary_folder(tmp_path, monkeypatch):
    import tempfile

    import warp as wp

    from granwarp.core import runtime

    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setenv("HOME", str(tmp_path / "file" / "home"))
    monkeypatch.delenv("WARP_CACHE_PATH", raising=False)
    monkeypatch.setattr(wp.config, "kernel_cache_dir", None)
    runtime._kernel_cache()
    assert wp.config.kernel_cache_dir == os.path.join(tempfile.gettempdir(), f"granwarp-warp-cache-{os.getuid()}")
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(wp.config, "kernel_cache_dir", None)
    runtime._kernel_cache()
    assert wp.config.kernel_cache_dir is None  # a home to write: Warp's own default


def test_report_tells_a_summary_whose_recording_is_another_runs(tmp_path):
    scene = tmp_path / "k.toml"
    scene.write_text('name = "k"\nrows = 20\nruns = 2\n[recording]\nenabled = true\n')
    out = tmp_path / "o"
    assert _cli(["simulate", str(scene), "--out", str(out), "-q"]).exit_code == 0
    r = _cli(["report", str(out / "k.h5"), "--out", str(tmp_path / "f1")])
    assert r.exit_code == 0 and "warning" not in r.output, r.output
    (out / "k.rrd").write_bytes((out / "k.rrd").read_bytes() + b"x")  # another recording at its name
    r = _cli(["report", str(out / "k.h5"), "--out", str(tmp_path / "f2")])
    assert r.exit_code == 0 and "k.rrd is not the recording written with k.h5" in r.stderr, r.output


def test_a_usage_error_is_one_line_not_clicks_box():
    for args, want in [
        (["simulate", "--bogus"], "error: No such option: --bogus"),
        (["simulate", "--runs", "x"], "error: Invalid value for '--runs'"),
        (["nosuch"], "error: No such command 'nosuch'"),
    ]:
        r = subprocess.run(
            [sys.executable, "-m", "granwarp.cli.main", *args], capture_output=True, text=True, cwd=ROOT, timeout=120
        )
        assert r.returncode == 2 and r.stdout == "", (args, r.stdout)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(want) and "--help" in lines[0], (args, r.stderr)


def test_rerun_keeps_its_own_log_lines_to_itself_unless_asked(monkeypatch):
    from granwarp.io import recording

    monkeypatch.delenv("RUST_LOG", raising=False)
    recording._rerun()
    assert os.environ["RUST_LOG"] == "off"
    monkeypatch.setenv("RUST_LOG", "info")
    recording._rerun()
    assert os.environ["RUST_LOG"] == "info"
