"""What granwarp does in an output folder that others can write: it renames, replaces or removes only
the temporaries it made itself and the targets it checked under its lock. Planted commit journals,
temporaries and locks are left alone (or refused in one line); a file written at the target while the
run went on is not replaced; an error or an interrupt at any rename of the pair's commit leaves the
previous pair, and the line says which file is new and which is old."""

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from granwarp.core import files

HERE = Path(__file__).resolve().parent
SCENE = 'name = "k"\nrows = 12\nruns = 2\n[recording]\nenabled = true\n'
NOBODY = 65534  # another user's uid, for files a root run finds in a shared folder


def _cli(args):
    from typer.testing import CliRunner

    from granwarp.cli.main import app

    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture
def scene(tmp_path):
    p = tmp_path / "k.toml"
    p.write_text(SCENE)
    return p


def _simulate(scene, out, *more):
    return _cli(["simulate", scene, "--out", out, "-q", *more])


def _ok(r):
    assert r.exit_code == 0, r.output
    assert "Traceback" not in r.output, r.output
    return r


def _one_line(r, *want):
    assert r.exit_code == 2, (r.exit_code, r.output)
    lines = [line for line in r.output.strip().splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in r.output, r.output
    for w in want:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def _snapshot(folder: Path) -> dict:
    """Every entry of `folder`: a link's target, a folder's mark, a file's bytes and owner."""
    out = {}
    for p in sorted(folder.iterdir()):
        st = os.lstat(p)
        if p.is_symlink():
            out[p.name] = ("link", os.readlink(p), st.st_uid)
        elif p.is_dir():
            out[p.name] = ("folder", sorted(q.name for q in p.iterdir()), st.st_uid)
        else:
            out[p.name] = ("file", p.read_bytes(), st.st_uid)
    return out


def _pair_matches(folder: Path) -> bool:
    with h5py.File(folder / "k.h5", "r") as f:
        return f.attrs["recording_sha256"] == files.sha256_of(folder / "k.rrd")


def _plant_journal(out: Path, form: str) -> None:
    """A commit journal as an attacker or a careless user leaves it in the output folder."""
    (out / "notes.txt").write_text("the user's notes")
    (out / "data.csv").write_text("the user's data")
    (out / "userdir").mkdir()
    (out / "userdir" / "inside.txt").write_text("kept")
    if form == "names-outside-the-target":
        (out / ".evil.h5.commit").write_text(json.dumps([["notes.txt", "data.csv"]]))
    elif form == "a-user-folder":
        (out / ".k.h5.commit").write_text(json.dumps([["userdir", "moved"]]))
    elif form == "symlink-journal":
        elsewhere = out.parent / "journal-elsewhere.json"
        elsewhere.write_text(json.dumps([["notes.txt", "data.csv"]]))
        (out / ".k.h5.commit").symlink_to(elsewhere)
    elif form == "malformed":
        (out / ".a.h5.commit").write_text("[1, 2]")
        (out / ".b.h5.commit").write_text(json.dumps([["a", "b", "c"]]))
        (out / ".c.h5.commit").write_text('{"k.h5": 1}')
    elif form == "another-users":
        if os.geteuid() != 0:
            pytest.skip("needs root to plant files of another user (uid 65534)")
        (out / "theirs").symlink_to("/etc/hostname")
        (out / ".x.h5.commit").write_text(json.dumps([["theirs", "data.csv"]]))
        for name in ("theirs", ".x.h5.commit"):
            os.lchown(out / name, NOBODY, NOBODY)
    elif form == "a-live-runs":
        # another run (pid 1: alive) between its two renames: its temporaries and its journal
        for name in ("k.h5", "k.rrd"):
            (out / f".{name}.1.abcdefgh.tmp").write_text(f"another run's {name}")
        (out / ".k.h5.commit").write_text(
            json.dumps([[".k.h5.1.abcdefgh.tmp", "k.h5"], [".k.rrd.1.abcdefgh.tmp", "k.rrd"]])
        )
    else:
        raise AssertionError(form)


@pytest.mark.parametrize(
    "form",
    ["names-outside-the-target", "a-user-folder", "symlink-journal", "malformed", "another-users", "a-live-runs"],
)
def test_a_planted_commit_journal_makes_granwarp_rename_nothing(tmp_path, scene, form):
    # whatever a journal names, no run and no report reads it: the user's files, folders and links,
    # another user's link and another run's temporaries stay as they are
    out = tmp_path / "o"
    out.mkdir()
    _plant_journal(out, form)
    planted = _snapshot(out)
    _ok(_simulate(scene, out))
    _ok(_cli(["report", out / "k.h5", "--out", tmp_path / "figures"]))
    _ok(_simulate(scene, out))  # the same run again, which replaces its own pair
    after = _snapshot(out)
    for name, entry in sorted(planted.items(), key=lambda kv: kv[0].startswith(".")):  # the user's files first
        assert after.get(name) == entry, (name, after.get(name))
    assert sorted(set(after) - set(planted)) == ["k.h5", "k.rrd"]
    assert _pair_matches(out)


def _plant_temp(out: Path, name: str, how: str) -> Path:
    p = out / name
    if how == "link":
        (out / "user.txt").write_text("the user's file")
        p.symlink_to("user.txt")
    else:
        p.write_text("not granwarp's")
    if how == "another-users":
        if os.geteuid() != 0:
            pytest.skip("needs root to plant a file of another user (uid 65534)")
        os.lchown(p, NOBODY, NOBODY)
    return p


@pytest.mark.parametrize(
    "name, how",
    [
        (".k.h5.99999999999999999999.abcdefgh.tmp", "file"),  # a pid no process can have
        (".k.h5.999999.abcdefgh.tmp", "another-users"),  # a dead pid, but not this user's file
        (".k.rrd.999999.abcdefgh.tmp", "link"),  # a dead pid, but a link (to the user's file)
        (".k.h5.999999.notgranwarps.tmp", "file"),  # not temp_beside's pattern
    ],
)
def test_a_temporary_granwarp_did_not_make_is_left_alone(tmp_path, scene, name, how):
    out = tmp_path / "o"
    out.mkdir()
    p = _plant_temp(out, name, how)
    planted = _snapshot(out)
    _ok(_simulate(scene, out))
    assert os.path.lexists(p) and {k: v for k, v in _snapshot(out).items() if k in planted} == planted


def test_a_dead_runs_own_temporary_is_removed(tmp_path, scene):
    # the control of the cases above: this user's plain file, temp_beside's pattern, a dead pid
    out = tmp_path / "o"
    out.mkdir()
    dead = out / ".k.h5.999999.abcdefgh.tmp"
    dead.write_text("half a summary")
    _ok(_simulate(scene, out))
    assert not dead.exists() and sorted(p.name for p in out.iterdir()) == ["k.h5", "k.rrd"]


@pytest.mark.parametrize(
    "what, want",
    [
        ("huge", "holds '99999999999999999999', not a process id"),
        ("folder", "is a folder, not a lock"),
        ("text", "holds 'not a pid', not a process id"),
        ("link", "is a link, not a lock"),
        ("another-users", "of another user, not a lock"),
    ],
)
def test_a_lock_granwarp_did_not_make_is_refused_in_one_line_and_left_alone(tmp_path, scene, what, want):
    out = tmp_path / "o"
    out.mkdir()
    lock = out / ".k.h5.lock"
    if what == "huge":
        lock.write_text("99999999999999999999")
    elif what == "folder":
        lock.mkdir()
    elif what == "text":
        lock.write_text("not a pid")
    elif what == "link":
        lock.symlink_to(tmp_path / "k.toml")
    else:
        if os.geteuid() != 0:
            pytest.skip("needs root to plant a file of another user (uid 65534)")
        lock.write_text("999999")
        os.lchown(lock, NOBODY, NOBODY)
    planted = _snapshot(out)
    _one_line(_simulate(scene, out), want, str(lock))
    assert _snapshot(out) == planted


def test_a_dead_runs_lock_is_taken_over(tmp_path, scene):
    out = tmp_path / "o"
    out.mkdir()
    (out / ".k.h5.lock").write_text("999999")
    _ok(_simulate(scene, out))
    assert sorted(p.name for p in out.iterdir()) == ["k.h5", "k.rrd"]


# ---- the check under the lock


def _during_the_run(monkeypatch, plant):
    """plant() runs once the run holds its lock (after the output check): what another run or a user
    writes while it goes on."""
    import contextlib

    from granwarp.workflows import outputs

    real = outputs.locked

    @contextlib.contextmanager
    def locked(target):
        with real(target):
            plant()
            yield

    monkeypatch.setattr(outputs, "locked", locked)


@pytest.fixture
def other_seed(tmp_path, scene):
    """The summary of another run of the same scene (--seed 5), to copy in during a run."""
    _ok(_simulate(scene, tmp_path / "seed5", "--seed", "5"))
    return tmp_path / "seed5" / "k.h5"


@pytest.mark.parametrize(
    "planted, want",
    [
        ("another-seed", "k.h5 holds the result of a different run of scene 'k'"),
        ("user-h5", "k.h5 exists and is not a granwarp result"),
        ("user-rrd", "k.rrd exists and no k.h5 beside it says whose recording it is"),
    ],
)
def test_a_file_written_at_the_target_during_the_run_is_not_replaced(
    tmp_path, scene, monkeypatch, other_seed, planted, want
):
    # the check before the run found no file; the one at the commit, under the lock, finds it
    out = tmp_path / "o"
    name = "k.rrd" if planted == "user-rrd" else "k.h5"

    def plant():
        if planted == "another-seed":
            shutil.copyfile(other_seed, out / name)
        else:
            (out / name).write_text("the user's file")

    _during_the_run(monkeypatch, plant)
    line = _one_line(_simulate(scene, out), want, "found at the commit", "nothing written")
    assert sorted(p.name for p in out.iterdir()) == [name]  # no temporary, no lock, nothing else
    planted_bytes = other_seed.read_bytes() if planted == "another-seed" else b"the user's file"
    assert (out / name).read_bytes() == planted_bytes
    other = "k.rrd" if name == "k.h5" else "k.h5"
    assert f"{out / name} is the previous file, unchanged" in line and f"there is no {out / other}, as before" in line
    monkeypatch.undo()
    _ok(_simulate(scene, out, "--overwrite"))  # the control: --overwrite replaces it
    assert _pair_matches(out)


def test_a_file_that_appears_between_the_check_and_the_rename_is_not_replaced(tmp_path, scene, monkeypatch):
    # the last check, at the commit, finds no k.rrd; the user's appears before the first rename: the
    # link that puts the new recording in place fails, and the summary's rename is undone
    out = tmp_path / "o"

    def plant(how, src, dst, n):
        if dst == "k.h5" and not (out / "k.rrd").exists():
            (out / "k.rrd").write_text("the user's recording")
        return False

    monkeypatch.setattr(files, "os", _FailingOs(plant))
    line = _one_line(_simulate(scene, out), f"cannot write {out / 'k.rrd'}: a file appeared at its name")
    assert f"nothing written: there is no {out / 'k.h5'}, as before" in line
    assert sorted(p.name for p in out.iterdir()) == ["k.rrd"]
    assert (out / "k.rrd").read_text() == "the user's recording"


# ---- an error at each rename of the pair's commit


class _FailingOs:
    """os for core.files, with ENOSPC at the calls of replace/link that `fail` picks (src, dst)."""

    def __init__(self, fail):
        self.fail, self.calls = fail, []

    def __getattr__(self, name):
        return getattr(os, name)

    def _call(self, how, src, dst, **k):
        self.calls.append((how, Path(src).name, Path(dst).name))
        if self.fail(how, Path(src).name, Path(dst).name, len(self.calls)):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return getattr(os, how)(src, dst, **k)

    def replace(self, src, dst):
        return self._call("replace", src, dst)

    def link(self, src, dst, **k):
        return self._call("link", src, dst, **k)


def _is_put(name):  # a rename or link onto a target (not a file linked aside)
    return lambda how, src, dst, n: dst == name and src.endswith(".tmp") and ".tmp" not in dst


@pytest.mark.parametrize(
    "previous, at, undo_fails",
    [
        (False, "k.h5", False),
        (False, "k.rrd", False),
        (True, "k.h5", False),
        (True, "k.rrd", False),
        (True, "k.rrd", True),
    ],
)
def test_a_full_disk_at_each_rename_says_which_file_is_new_and_which_old(
    tmp_path, scene, monkeypatch, previous, at, undo_fails
):
    # the error undoes the renames before it: the previous pair (or none) stays, and the line says so
    # file by file (not "if any"); where the undo fails too, it says which file is new, which old
    out = tmp_path / "o"
    if previous:
        _ok(_simulate(scene, out))
    old = {n: (out / n).read_bytes() for n in ("k.h5", "k.rrd")} if previous else {}
    put, failed = _is_put(at), []

    def fail(how, src, dst, n):
        if failed:  # the undo's renames, after the failure
            return undo_fails and how == "replace"
        if put(how, src, dst, n):
            failed.append(n)
        return bool(failed)

    monkeypatch.setattr(files, "os", _FailingOs(fail))
    line = _one_line(_simulate(scene, out), f"cannot write {out / at}: no space left on")
    monkeypatch.undo()
    assert "if any" not in line
    h5, rrd = out / "k.h5", out / "k.rrd"
    if undo_fails:
        # the summary is new (the previous one kept aside, named), the recording the previous one
        assert f"partly written: {h5} is this run's new file (the previous one is kept at " in line, line
        assert f"{rrd} is the previous file, unchanged" in line
        assert h5.read_bytes() != old["k.h5"] and rrd.read_bytes() == old["k.rrd"] and not _pair_matches(out)
        kept = [p for p in out.iterdir() if p.name.startswith(".k.h5.")]
        assert len(kept) == 1 and kept[0].read_bytes() == old["k.h5"] and str(kept[0]) in line
        return
    if previous:
        assert f"nothing written: {h5} is the previous file, unchanged; {rrd} is the previous file, unchanged" in line
        assert {n: (out / n).read_bytes() for n in ("k.h5", "k.rrd")} == old
    else:
        assert f"nothing written: there is no {h5}, as before; there is no {rrd}, as before" in line
    # nothing else: no temporary, no lock (and no folder, where the run made it)
    assert sorted(p.name for p in out.iterdir()) == ["k.h5", "k.rrd"] if previous else not out.exists()


def test_a_kill_between_the_two_renames_leaves_a_pair_that_report_tells_apart(tmp_path, scene):
    # SIGKILL cannot be held back: the new summary lands beside the previous recording, its sha256
    # says so, and the next run of the same command puts the pair right
    script = (
        "import os, signal, sys\n"
        "import granwarp.core.files as F\n"
        "class Os:\n"
        "    def __getattr__(self, name):\n"
        "        return getattr(os, name)\n"
        "    def replace(self, src, dst):\n"
        "        os.replace(src, dst)\n"
        "        if str(dst).endswith('k.h5') and str(src).endswith('.tmp'):\n"
        "            os.kill(os.getpid(), signal.SIGKILL)\n"
        "F.os = Os()\n"
        "from granwarp.cli.main import main\n"
        "sys.argv = ['granwarp', 'simulate', sys.argv[1], '--out', sys.argv[2], '-q', '--seed', '7', '--overwrite']\n"
        "main()\n"
    )
    out = tmp_path / "o"
    _ok(_simulate(scene, out, "--seed", "3"))
    old_rrd = (out / "k.rrd").read_bytes()
    killed = subprocess.run(
        [sys.executable, "-c", script, str(scene), str(out)], capture_output=True, text=True, timeout=300
    )
    assert killed.returncode == -9, killed.stderr
    assert (out / "k.rrd").read_bytes() == old_rrd and not _pair_matches(out)
    r = _ok(_cli(["report", out / "k.h5", "--out", tmp_path / "figures"]))
    assert "k.rrd is not the recording written with k.h5" in r.output, r.output
    _ok(_simulate(scene, out, "--seed", "7"))  # the same run: its own summary, the recording beside it
    assert _pair_matches(out) and sorted(p.name for p in out.iterdir()) == ["k.h5", "k.rrd"]


# ---- one line, not a traceback


def test_a_value_of_megabytes_is_cut_in_the_error_line(tmp_path):
    # the key and what is allowed, with the value cut (not 300 kB echoed)
    for text in (
        'name = "k"\nrows = "' + "n" * 300_000 + '"\nruns = 2\n',
        'name = "k"\n' + "r" * 300_000 + " = 3\nrows = 2\n",
    ):
        p = tmp_path / "big.toml"
        p.write_text(text)
        line = _one_line(_simulate(p, tmp_path / "o"))
        assert len(line) < 2500 and "..." in line, len(line)
    r = _cli(["simulate", "--rows", "x" * 300_000])
    assert r.exit_code == 2 and len(r.output) < 2500, len(r.output)


def test_figures_on_a_full_disk_end_in_one_line_and_leave_none_of_the_set(tmp_path, monkeypatch):
    # compare writes its file, then its figures: a full disk at the second figure is one line that
    # says the file is written and the figures are not (none of the set is left)
    from granwarp.core import plotting

    real = plotting.save
    calls = []

    def save(fig, path, fmt="png"):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(fig, path, fmt)

    monkeypatch.setattr(plotting, "save", save)
    p = tmp_path / "k.toml"
    p.write_text('name = "k"\nrows = 12\nruns = 2\n')
    out = tmp_path / "o"
    line = _one_line(_cli(["compare", p, "--out", out, "-q"]), "no space left on", "k-compare.h5 is written")
    assert "granwarp report" in line
    assert sorted(q.name for q in out.iterdir()) == ["k-compare.h5"]
    # report the same way: one line, and none of the figures it added
    calls.clear()
    figures = tmp_path / "figures"
    _one_line(_cli(["report", out / "k-compare.h5", "--out", figures]), "No space left", "are removed")
    assert len(calls) == 2 and not figures.exists()


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("mount"), reason="mounts a read-only tmpfs (root)")
def test_a_read_only_file_system_is_one_line_for_every_command(tmp_path, scene):
    ro = tmp_path / "ro"
    ro.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(ro)]).returncode != 0:
        pytest.skip("this machine cannot mount a tmpfs")
    try:
        _one_line(_simulate(scene, ro), "not writable")
        _one_line(_cli(["compare", scene, "--out", ro, "-q"]), "not writable")
        _ok(_simulate(scene, tmp_path / "o"))
        _one_line(_cli(["report", tmp_path / "o" / "k.h5", "--out", ro]), "cannot write the figures")
    finally:
        subprocess.run(["umount", str(ro)])


def test_compare_into_a_figure_folder_that_is_a_link_is_one_line_and_draws_nothing_there(tmp_path, scene):
    out, elsewhere = tmp_path / "out", tmp_path / "o"
    out.mkdir()
    elsewhere.mkdir()
    (out / "k-compare-report").symlink_to(elsewhere)
    r = _cli(["compare", scene, "--out", out, "-q"])
    _one_line(r, f"{out / 'k-compare-report'}: a symbolic link", "k-compare.h5 is written")
    assert list(elsewhere.iterdir()) == []


@pytest.mark.parametrize("what", ["fifo", "link"])
def test_a_fifo_or_link_at_the_target_is_refused_in_one_line_without_opening_it(tmp_path, scene, what):
    out = tmp_path / "q"
    out.mkdir()
    if what == "fifo":
        os.mkfifo(out / "k.h5")  # opened to read, it would wait for a writer for good
    else:
        (out / "k.h5").symlink_to(tmp_path / "elsewhere.h5")
    try:
        p = subprocess.run(
            [sys.executable, "-m", "granwarp.cli.main", "simulate", str(scene), "--out", str(out), "-q"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except subprocess.TimeoutExpired:
        pytest.fail("simulate waited on the FIFO at its target")
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert len(p.stderr.strip().splitlines()) == 1 and f"{out / 'k.h5'} exists and is" in p.stderr, p.stderr
    assert ("not a regular file" if what == "fifo" else "a symbolic link") in p.stderr, p.stderr
