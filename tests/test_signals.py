"""Ctrl-C and SIGTERM end a run the same way at any moment: exit 130, one line that says what was
written, no traceback (nor "Exception ignored"), no temporary file, lock or journal left, and either no
output or the complete pair.

Each point of a run is reached on purpose (tests/signal_points.py sends the signal from there), not
by timing: the imports (also inside a weakref callback, where Python drops what a handler raises), the
kernels' load, a row (also in a callback and in a __del__), rerun's flush and close, the summary's write,
the start of the pair's commit and each of its renames (also over a previous pair, and with a full disk
at the second), and once the files are written. Then signals at moments spread over
a whole run, from the moment the handlers are in place (read from /proc: no sleep decides it).
"""

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

HERE = Path(__file__).resolve().parent
ARGS = ["simulate", "pile-400", "--rows", "40", "--runs", "4", "--record", "-q"]
# one pile: one batch, solved in the main thread, where the points' callbacks must run to be dropped
ONE_PILE = ["simulate", "pile-400", "--rows", "40", "--runs", "1", "--record", "-q"]
OUT = Path("recordings")

pytestmark = pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob(".*")) if folder.is_dir() else []


def _check(p_rc, err, cwd: Path, want_files: bool | None, piles: int = 4, said: bool = True) -> None:
    """Exit 130, one line, nothing left but the pair (or nothing); said: the line says which (where
    the folder held no pair before)."""
    assert p_rc == 130, (p_rc, err)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and lines[0].startswith("interrupted"), err
    out = cwd / OUT
    assert _leftovers(out) == [], _leftovers(out)
    files = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if want_files is None:
        want_files = bool(files)
    if want_files:
        assert files == ["pile-400.h5", "pile-400.rrd"], files
        assert not said or ("written" in lines[0] and "nothing" not in lines[0]), lines[0]
        from granwarp.io.summary import recording_mismatch

        assert recording_mismatch(out / "pile-400.h5") is None
        with h5py.File(out / "pile-400.h5") as f:
            assert int(f.attrs["piles"]) == piles
    else:
        assert files == [], files
        assert "nothing written" in lines[0], lines[0]


POINTS = {  # point -> whether the pair is written when the signal comes there
    "import": False,
    "import-callback": False,
    "kernel-load": False,
    "row": False,
    "row-callback": False,
    "row-del": False,
    "flush": False,
    "close": False,
    "summary": False,
    "digest": False,
    "cleanup": False,
    "commit-start": False,
    "first-rename": True,  # (held back until the renames are done)
    "between-renames": True,
    "second-rename": True,
    "enospc-and-signal": False,  # (the summary's rename undone)
    "written": True,
    "lock-release": True,
    "exit-hook": True,
}


@pytest.mark.parametrize("point", list(POINTS))
def test_a_signal_at_each_point_of_a_run_ends_it_the_same_way(tmp_path, point):
    # SIGTERM and SIGINT alternate over the points (both reach the same handler); each point gets one
    sig = "SIGTERM" if list(POINTS).index(point) % 2 == 0 else "SIGINT"
    p = subprocess.run(
        [sys.executable, str(HERE / "signal_points.py"), point, sig, *ONE_PILE],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    _check(p.returncode, p.stderr, tmp_path, POINTS[point], piles=1)


RENAMES = ["commit-start", "first-rename", "between-renames", "second-rename", "enospc-and-signal"]


@pytest.mark.parametrize("point", RENAMES)
def test_a_signal_at_each_rename_over_a_previous_pair_says_which_pair_is_there(tmp_path, point):
    # the previous pair (--seed 1), then a run that replaces it (--seed 2 --overwrite) signalled at the
    # point: either the new pair or the previous one, and the line says which
    first = subprocess.run(
        [sys.executable, "-m", "granwarp.cli.main", *ONE_PILE, "--seed", "1"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert first.returncode == 0, first.stderr
    old = {n: (tmp_path / OUT / n).read_bytes() for n in ("pile-400.h5", "pile-400.rrd")}
    p = subprocess.run(
        [sys.executable, str(HERE / "signal_points.py"), point, "SIGTERM", *ONE_PILE, "--seed", "2", "--overwrite"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    _check(p.returncode, p.stderr, tmp_path, True, piles=1, said=False)
    h5, rrd = OUT / "pile-400.h5", OUT / "pile-400.rrd"
    with h5py.File(tmp_path / h5) as f:
        seed = int(f.attrs["seed"])
    if POINTS[point]:
        assert seed == 2 and f"{h5} and {rrd} are both written" in p.stderr, p.stderr
    else:
        assert {n: (tmp_path / OUT / n).read_bytes() for n in old} == old and seed == 1
        want = f"nothing written: {h5} is the previous file, unchanged; {rrd} is the previous file, unchanged"
        assert want in p.stderr, p.stderr


@pytest.mark.parametrize("point", ["lock-release", "lock-exit"])
def test_the_lock_release_is_not_cut_short_and_says_the_files_are_written(tmp_path, point):
    # the signal at the lock's release, or at the call of its `with` exit (which skips the release
    # there), once the pair is written and said: the lock is gone, the line says the run had ended
    # (not "nothing written")
    p = subprocess.run(
        [sys.executable, str(HERE / "signal_points.py"), point, "SIGINT", *ONE_PILE],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    _check(p.returncode, p.stderr, tmp_path, True, piles=1)
    assert "interrupted once the run had ended (its files are written)" in p.stderr, p.stderr
    assert "wrote recordings/pile-400.h5" in p.stdout, p.stdout


def test_no_signal_is_lost_in_pythons_shutdown(tmp_path):
    # once the last exit hook has run the process ends: no moment is left where a signal is ignored
    # and the run exits 0 without a word
    p = subprocess.run(
        [sys.executable, str(HERE / "signal_points.py"), "shutdown", "SIGINT", *ONE_PILE],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if (tmp_path / "fired").exists():
        _check(p.returncode, p.stderr, tmp_path, True, piles=1)
    else:
        assert p.returncode == 0 and "wrote recordings/pile-400.h5" in p.stdout, (p.returncode, p.stderr)
        assert _leftovers(tmp_path / OUT) == []


def _handlers_in_place(pid: int) -> bool:
    """Whether the process catches SIGTERM (its handler is installed first thing in main())."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(line for line in status.splitlines() if line.startswith("SigCgt:")).split()[1], 16)
    return bool(caught >> (signal.SIGTERM - 1) & 1)


def test_signals_at_moments_spread_over_a_whole_run(tmp_path):
    cmd = [sys.executable, "-m", "granwarp.cli.main", *ARGS]
    t0 = time.perf_counter()
    first = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    length = time.perf_counter() - t0
    assert first.returncode == 0, first.stderr
    rng = random.Random()
    n = 8
    for i in range(n):
        cwd = tmp_path / f"run{i}"
        cwd.mkdir()
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        while not _handlers_in_place(proc.pid) and proc.poll() is None:
            time.sleep(0.001)
        # stratified: the i-th run is signalled in the i-th n-th of a run's length (plus a little past it)
        time.sleep(1.1 * length * (i + rng.random()) / n)
        if proc.poll() is None:
            proc.send_signal(rng.choice([signal.SIGTERM, signal.SIGINT]))
        _, err = proc.communicate(timeout=300)
        if proc.returncode == 0:  # it ended before the signal: a complete run
            assert "Traceback" not in err and _leftovers(cwd / OUT) == []
            continue
        _check(proc.returncode, err, cwd, None)
