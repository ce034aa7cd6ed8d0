"""What every run that writes can rely on, from the CLI and from Python alike: the output folder and file
checked before any work and again at the commit under the lock, another run's result or another
program's file refused, a lock against two runs writing one file, the summary and its recording
committed as a pair, and nothing left behind by a run that fails or is interrupted.

Whoever can write the output folder can make a run refuse, but not make it rename, replace or delete
what it did not make: it reads no file of the folder to decide what to rename (no commit journal), it
renames only its own temporaries (core.files), and it replaces only a target checked under the lock.

A refusal is an OutputError: one line that names the path (and `out`, the option or argument that gave
it) and what is allowed. An interrupt (Ctrl-C, or SIGTERM where the CLI turns it into one) that
comes while files are written is re-raised as Interrupted, whose message says what was written.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from ..core.errors import GranwarpError, OutputError
from ..core.files import write_error

__all__ = [
    "Interrupted",
    "OutputError",
    "check_out_dir",
    "check_recording_target",
    "commit_files",
    "commit_pair",
    "locked",
    "no_traces_on_failure",
    "output_target",
    "save_summary",
    "summary_target",
    "write_error",
    "write_then_commit",
]

REPLACE_HINT = "pass --overwrite to replace it, or --out DIR to write elsewhere"
REPLACE_FILE_HINT = "pass --overwrite to replace it, or --out FILE to write elsewhere"  # (--out names the file)


class Interrupted(KeyboardInterrupt):
    """An interrupt that came while the outputs were written; `message` says what was written."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


NOTHING_WRITTEN = "interrupted: nothing written (the previous files, if any, are unchanged)"

# what the output check found that each target may become (absolute path -> the check's arguments): the
# commit, under the lock, checks the target again with them (_recheck), so that a file written there
# after the check (another run's, a user's) is not replaced; a target nobody checked is only created
_CHECKED: dict[Path, tuple] = {}


def _key(target: str | os.PathLike) -> Path:
    return Path(os.path.abspath(target))


@contextlib.contextmanager
def no_traces_on_failure(folder: str | os.PathLike, targets: list[Path]):
    """A run that fails or is interrupted at any moment leaves none of its temporary files beside
    `targets` and none of the output folders it made (those still empty); the error goes on up."""
    from ..core.files import remove_own_temps

    made = []
    p = Path(folder).absolute()
    while not p.exists() and not p.is_symlink() and p.parent != p:
        made.append(p)
        p = p.parent
    try:
        yield
    except BaseException as e:
        for t in targets:
            remove_own_temps(t)
        if getattr(e, "exit_code", getattr(e, "code", 1)) not in (0, None):
            remove_empty_folders(made)
        raise


def remove_empty_folders(made: list[Path]) -> None:
    """The folders a run made, the deepest first; one with anything in it stays (and so do those above)."""
    for d in made:
        try:
            d.rmdir()
        except OSError:
            break


def summary_target(scene, overwrite: bool = False, same_runs: bool = True) -> Path:
    """<out>/<scene>.h5, checked before the first pile (output_target): a sweep's file holds its
    sub-runs, a plain run's the scene itself."""
    target = Path(scene.output_dir) / f"{scene.name}.h5"
    if not scene.hdf5:
        check_out_dir(target.parent)
        return target
    from ..engine.ray import sweep_scenes

    expected = {label: sub for label, sub, _ in sweep_scenes(scene)} if scene.sweep else {"": scene}
    return output_target(target, overwrite, expected, runs=same_runs)


def output_target(
    target: str | os.PathLike, overwrite: bool, expected: dict | None, runs: bool = True, out_is_file: bool = False
) -> Path:
    """An output file, checked before any work: its folder can be made and written, it is not a folder,
    and an existing file is replaced only with overwrite or when it holds the result of this same run
    (expected: the scene of each group the file will hold, "" for the root; None: any existing file is
    refused; runs=False: a result with other runs counts as this run's; out_is_file: --out names the file
    itself, not its folder, as the advice says). Temporary files of dead runs beside it are removed."""
    from ..core.files import remove_stale_temps

    target = Path(target)
    check_out_dir(target.parent)
    if target.is_dir():
        raise OutputError(f"out: {target} is a folder, not a file path")
    remove_stale_temps(target)
    hint = REPLACE_FILE_HINT if out_is_file else REPLACE_HINT
    if not overwrite and (target.exists() or target.is_symlink()):
        refuse_other_result(target, expected, runs, hint=hint)
    _CHECKED[_key(target)] = ("file", overwrite, expected, runs, hint)
    return target


def check_recording_target(scene, no_recording: str | None, overwrite: bool, target: Path) -> None:
    """<out>/<scene>.rrd is replaced only beside this run's own summary (or with overwrite): a recording
    alone says nothing of the run that made it."""
    rrd = Path(scene.output_dir) / f"{scene.name}.rrd"
    if not scene.recording or no_recording:
        return
    _CHECKED[_key(rrd)] = ("recording", overwrite, target if scene.hdf5 else None)
    if not (rrd.exists() or rrd.is_symlink()):
        return
    if rrd.is_dir():
        raise OutputError(f"out: {rrd} is a folder, not a file path")
    if overwrite or (scene.hdf5 and target.is_file()):
        return  # the pair of a summary that summary_target found to be this run's
    why = (
        "this scene writes no summary (output.hdf5 = false) to say whose recording it is"
        if not scene.hdf5
        else f"no {target.name} beside it says whose recording it is"
    )
    raise OutputError(f"{rrd} exists and {why}; {REPLACE_HINT}")


@contextlib.contextmanager
def locked(target: str | os.PathLike):
    """The run's lock beside its output (core.files.output_lock): a second run to the same file is
    refused with one line; a folder that cannot be made for it is one line too."""
    from ..core.files import output_lock

    target = Path(target)
    lock = output_lock(target)
    try:
        lock.__enter__()
    except GranwarpError as e:  # another run holds it
        raise OutputError(str(e)) from None
    except OSError as e:
        raise OutputError(
            f"out: {_unwritable(target, e)} ({e.strerror or e}); give a folder that can be written"
        ) from None
    path = target.with_name(f".{target.name}.lock")
    _HELD[path] = lock
    try:
        yield
    finally:
        release(lock, path)


# the locks this process holds: an interrupt at the very call of a `with` block's exit skips the block's
# clean-up (its generator is left suspended), so the CLI releases what is left here (release_held)
_HELD: dict[Path, object] = {}


def release_held() -> None:
    """Release every lock this process still holds (see _HELD), signals deferred as in release."""
    for path, lock in list(_HELD.items()):
        release(lock, path)


def release(lock, path: Path) -> None:
    """The lock's release, which an interrupt does not cut short: SIGINT and SIGTERM are held back
    while it runs (signals_deferred) and delivered once it is done; one that came before they were
    held back has the release done again (it removes the lock `path` only while it holds this
    process's id)."""
    caught = None
    for _ in range(3):
        try:
            with signals_deferred():
                if _HELD.get(path) is lock:
                    lock.__exit__(None, None, None)  # once its generator is done, a call does nothing
                    _remove_own_lock(path)
                    del _HELD[path]
            break
        except KeyboardInterrupt as e:
            caught = caught or e
    if caught is not None:
        raise caught


def _remove_own_lock(path: Path) -> None:
    try:
        if path.read_text().strip() == str(os.getpid()):
            path.unlink(missing_ok=True)
    except OSError:
        pass


@contextlib.contextmanager
def signals_deferred(deliver: bool = True):
    """SIGINT and SIGTERM held back while the block runs (in the main thread; elsewhere Python runs no
    handler anyway), then the first one that came is delivered to the handler put back. deliver=False
    drops them: for the clean-up on the way out of an error or interrupt that is already being said,
    where a second Ctrl-C asks for what is already happening."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            handler = signal.getsignal(sig)
            if handler is not None:
                previous[sig] = signal.signal(sig, lambda n, _f: came.append(n))
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if came and deliver:
            signal.raise_signal(came[0])


def _unwritable(target: Path, e: OSError) -> str:
    """What could not be done for the lock beside `target`: the folder named, made or written in."""
    where = Path(e.filename) if getattr(e, "filename", None) else target.parent
    if where.name.startswith(".") and where.name.endswith(".lock"):
        where = where.parent  # the lock's own file: its folder takes no new file
    return f"cannot make {where}" if not where.exists() else f"cannot write in {where}"


def save_summary(
    target: Path, result, command_line: str | None = None, on_error=None, others: list = (), **extra
) -> Path:
    """io.summary.write_summary to a temporary beside `target`, then committed with `others` (finished
    (temporary, target) pairs) by write_then_commit: checked again under the lock, an error or an
    interrupt an OutputError or Interrupted (after on_error()) that says what is at each target."""
    from ..io.summary import write_summary

    write_then_commit(
        target, lambda tmp: write_summary(tmp, result, command_line=command_line, **extra), on_error, others
    )
    return target


def write_then_commit(target: Path, write, on_error=None, others: list[tuple[Path, Path]] = ()) -> None:
    """write(tmp) finishes the file under a new temporary name beside `target`; then it and `others`
    (finished (temporary, target) pairs, beside it) are committed together (commit_files). An error or
    an interrupt leaves every target as it was (on_error() runs first) and says so, file by file."""
    from ..core.files import remove_temp, temp_beside

    targets = [target, *(t for _, t in others)]
    tmp = None
    try:
        with _interrupt_says_nothing_written(targets):
            tmp = temp_beside(target)
            try:
                write(tmp)
            except OutputError as e:  # (the writer's own line, which names the temporary)
                raise OutputError(f"{str(e).replace(str(tmp), str(target))}; {_nothing_written(targets)}") from None
            except (OSError, RuntimeError) as e:
                raise OutputError(f"{write_error(target, e)}; {_nothing_written(targets)}") from None
            commit_files([(tmp, target), *others])
    except BaseException:
        with signals_deferred(deliver=False):  # (an interrupt here would leave the temporaries)
            if on_error:
                on_error()
            remove_temp(tmp)
        raise
    remove_temp(tmp)


def _nothing_written(targets: list[Path]) -> str:
    from ..core.files import describe_states, file_states

    return describe_states(file_states(targets))


@contextlib.contextmanager
def _interrupt_says_nothing_written(targets: list[Path]):
    """An interrupt in the block before commit_files has begun its renames (where it raises
    Interrupted itself) says that nothing is written, and what each target holds."""
    try:
        yield
    except Interrupted:
        raise
    except KeyboardInterrupt:
        raise Interrupted("interrupted while writing: " + _nothing_written(targets)) from None


def commit_files(pairs: list[tuple[Path, Path]]) -> None:
    """Finished temporaries renamed over their targets (core.files.commit_together), under the lock:
    each target is checked again first (_recheck: a file written there since the output check, by a
    user or another run, is refused as it would have been then), and SIGINT and SIGTERM are held back
    while the renames run. Whatever stops it, the message says which target is new and which is the
    previous file: an interrupt (Interrupted), a refusal or an error (OutputError; an error undoes the
    renames done before it where the file system allows)."""
    from ..core.files import CommitFailed, commit_together, describe_states, file_states

    targets = [t for _, t in pairs]
    states = None
    try:
        with signals_deferred():
            before = file_states(targets)
            try:
                replace = [_recheck(t) for t in targets]
            except OutputError as e:
                states = before
                raise OutputError(
                    f"{e} (found at the commit: written since the check); {describe_states(before)}"
                ) from None
            try:
                commit_together([(tmp, t, r) for (tmp, t), r in zip(pairs, replace)])
            except CommitFailed as e:
                states = e.states
                raise OutputError(f"{write_error(e.failed, e.error)}; {describe_states(e.states, e.kept)}") from None
            states = dict.fromkeys(targets, "new")
        for t in targets:
            _CHECKED.pop(_key(t), None)
    except KeyboardInterrupt:
        raise Interrupted(interrupted_line(states or file_states(targets))) from None


def interrupted_line(states: dict[Path, str]) -> str:
    """The line of an interrupt that came while these targets were committed (core.files.file_states)."""
    from ..core.files import describe_states

    if set(states.values()) == {"new"}:
        names = " and ".join(str(t) for t in states)
        return f"interrupted while writing: {names} {'are both' if len(states) > 1 else 'is'} written"
    return "interrupted while writing: " + describe_states(states)


def _recheck(target: Path) -> bool:
    """The output check of `target` again, at the commit (output_target's, check_recording_target's):
    whether the commit may replace what is there (False: nothing is there, and it only creates)."""
    if os.path.isdir(target) and not os.path.islink(target):
        raise OutputError(f"out: {target} is a folder, not a file path")
    if not os.path.lexists(target):
        return False
    entry = _CHECKED.get(_key(target))
    if entry is None:
        raise OutputError(f"{target} exists and this run did not check it before it began; {REPLACE_HINT}")
    kind, overwrite, *rest = entry
    if overwrite:
        return True
    if kind == "file":
        expected, runs, hint = rest
        refuse_other_result(target, expected, runs, hint=hint)
        return True
    (summary,) = rest
    if summary is not None and os.path.lexists(summary):  # rechecked before it: this run's own summary
        return True
    why = (
        "no summary says whose recording it is"
        if summary is None
        else f"no {Path(summary).name} beside it says whose recording it is"
    )
    raise OutputError(f"{target} exists and {why}; {REPLACE_HINT}")


def commit_pair(scene, result, recorder, target: Path, command_line: str | None = None) -> None:
    """The run's two files land as a pair: the recording is finished under its temporary name, the
    summary written under one with the recording's name and sha256, and both committed together
    (commit_files, the summary first); an error or an interrupt leaves the previous pair, if any, and
    says what is where. Without a recorder (or a summary) the one file is committed alone. An interrupt
    anywhere in it is Interrupted, whose line says what each target holds."""
    targets = ([target] if scene.hdf5 else []) + ([recorder.path] if recorder else [])
    before = {t: _identity(t) for t in targets}
    try:
        _commit_pair(scene, result, recorder, target, command_line)
    except Interrupted:
        raise
    except KeyboardInterrupt:  # (between the steps that say their own line)
        if recorder:
            with signals_deferred(deliver=False):
                recorder.abort()
        states = {
            t: "none" if _identity(t) is None else "previous" if _identity(t) == before[t] else "new" for t in targets
        }
        raise Interrupted(interrupted_line(states)) from None


def _identity(path: Path) -> tuple | None:
    try:
        st = os.lstat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_mtime_ns


def _commit_pair(scene, result, recorder, target: Path, command_line: str | None) -> None:
    from ..core.files import sha256_of

    if not (scene.hdf5 and recorder):
        if scene.hdf5:
            save_summary(target, result, command_line)
        elif recorder:
            try:
                with _interrupt_says_nothing_written([recorder.path]):
                    commit_files([(recorder.tmp, recorder.path)])
            except BaseException:
                with signals_deferred(deliver=False):
                    recorder.abort()
                raise
        return
    try:
        digest = sha256_of(recorder.tmp)
    except KeyboardInterrupt:
        with signals_deferred(deliver=False):
            recorder.abort()
        raise Interrupted(NOTHING_WRITTEN) from None
    save_summary(
        target,
        result,
        command_line,
        on_error=recorder.abort,
        others=[(recorder.tmp, recorder.path)],
        extra_attrs={"recording": recorder.path.name, "recording_sha256": digest},
    )


def check_out_dir(folder: str | os.PathLike) -> None:
    """Before the first pile: the output folder can be made and written (nothing is created here)."""
    folder = Path(folder)
    for part in folder.parts:
        if len(os.fsencode(part)) > 255:
            raise OutputError(
                f"out: a folder name of {len(os.fsencode(part))} bytes in {str(folder)[:80]}... (at most 255)"
            )
    p = folder
    while not p.exists():
        if p.is_symlink():
            raise OutputError(f"out: {p} is a link that leads nowhere (a loop, or a missing target)")
        if p.parent == p:
            break
        p = p.parent
    if p.exists() and not p.is_dir():
        raise OutputError(f"out: {p} is a file, not a folder (output would go to {folder})")
    if p.exists() and not os.access(p, os.W_OK | os.X_OK):
        raise OutputError(f"out: {p} is not writable (output would go to {folder})")


def refuse_other_result(target: Path, expected: dict | None, runs: bool = True, hint: str = REPLACE_HINT) -> None:
    """An existing output that is not this same run's result (another run's, a sweep's, another
    program's file) is not replaced silently; the same run again may replace its own file."""
    if expected is None:
        raise OutputError(f"{target} exists; {hint}")
    stored = stored_scenes(target)
    if isinstance(stored, str):
        raise OutputError(f"{target} {stored}; {hint}")
    from ..scene import parse_scene, result_key

    if set(stored) != set(expected):
        sweep = [k for k in stored if k]
        raise OutputError(
            f"{target} holds {'a sweep (' + ', '.join(sweep) + ')' if sweep else 'the result of one run'} "
            f"of scene {next(iter(expected.values())).name!r}, not this "
            f"{'sweep' if any(expected) else 'run'}'s result; {hint}"
        )
    for label, scene in expected.items():
        try:
            same = result_key(parse_scene(stored[label]), runs=runs) == result_key(scene, runs=runs)
        except GranwarpError:
            same = False
        if not same:
            raise OutputError(
                f"{target} holds the result of a different run of scene {scene.name!r} (other "
                f"options or scene file); {hint}"
            )


def stored_scenes(target: Path) -> dict | str:
    """The scene (TOML) of each result a granwarp HDF5 file holds ("" for the root's), or why the file
    is not one. Only a regular file is opened (a FIFO would block the open for good)."""
    import stat

    import h5py

    try:
        mode = os.lstat(target).st_mode
    except OSError as e:
        return f"cannot be read ({e.strerror})"
    if not stat.S_ISREG(mode):
        return (
            f"exists and is {'a symbolic link' if stat.S_ISLNK(mode) else 'not a regular file'}, not a granwarp result"
        )
    try:
        with h5py.File(target, "r") as f:
            if "sweep_groups" in f.attrs:
                groups = [g.strip() for g in str(f.attrs["sweep_groups"]).split(",") if g.strip()]
                tomls = {g: f[g].attrs.get("scene_toml") if g in f else None for g in groups}
            else:
                tomls = {"": f.attrs.get("scene_toml")}
    except OSError:
        return "exists and is not a granwarp result (not an HDF5 file)"
    if not tomls or any(t is None for t in tomls.values()):
        return "is an HDF5 file that granwarp did not write (it holds no scene_toml)"
    return {k: t.decode() if isinstance(t, bytes) else str(t) for k, t in tomls.items()}
