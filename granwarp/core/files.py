"""Files written atomically: a temporary beside the target, renamed over it on success.

What granwarp renames, replaces or removes in a folder is only what it made there itself: temporaries
`.<name>.<pid>.<random>.tmp` made with O_EXCL by this process (kept in _MADE), the same pattern left by
a dead process of this user (remove_stale_temps), and the targets that the caller checked (under the
output lock, workflows.outputs). Nothing in the folder is read to decide what to rename.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import secrets
import stat
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

# `.<name>.<pid>.<random>.tmp` as temp_beside makes it (mkstemp's 8 random characters); a pid past
# Linux's largest (2**22) is no process of ours
TEMP_NAME = re.compile(r"\.(?P<name>.+)\.(?P<pid>[1-9][0-9]{0,6})\.(?P<random>[a-z0-9_]{8})\.tmp")
PID_MAX = 1 << 22

# the temporaries this process made (absolute paths): the only names it removes as its own
_MADE: set[Path] = set()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temp_beside(path: Path) -> Path:
    """A new, empty temporary file beside `path`, `.<name>.<pid>.<random>.tmp`, made with O_EXCL (never
    a name planted beforehand, nor a link followed), with the mode a new file gets. It is named as
    `path` is (relative where `path` is relative; mkstemp makes every name absolute), so that the pair
    it forms with `path` is in one folder by any comparison."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    _MADE.add(Path(os.path.abspath(tmp)))
    os.chmod(tmp, 0o666 & ~_umask())
    return path.parent / os.path.basename(tmp)


def forget(tmp: str | os.PathLike) -> None:
    """`tmp` (a temporary of this process) is renamed away or removed: not this process's any more."""
    _MADE.discard(Path(os.path.abspath(tmp)))


def remove_temp(tmp: str | os.PathLike | None) -> None:
    """Remove a temporary this process made (temp_beside), if it is still there; any other name is
    left alone."""
    if tmp is None:
        return
    key = Path(os.path.abspath(tmp))
    if key in _MADE:
        try:
            os.unlink(key)
        except FileNotFoundError:
            pass
        _MADE.discard(key)


@contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside `path`; on success it replaces `path` in one rename, on any
    error (or Ctrl-C) it is removed, so `path` never holds a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_beside(path)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        forget(tmp)
    except BaseException:
        remove_temp(tmp)
        raise


def sha256_of(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class CommitFailed(OSError):
    """A commit_together that stopped at an error: `error` (the OSError), `failed` (the target it was
    renaming) and `states` (target -> "new", "previous" or "none": what each target holds now)."""

    def __init__(self, error: OSError, failed: Path, states: dict[Path, str], kept: dict[Path, Path]):
        super().__init__(error.errno, error.strerror or str(error), str(failed))
        self.error, self.failed, self.states, self.kept = error, failed, states, kept


def file_states(targets: list[Path]) -> dict[Path, str]:
    """What each target holds before a commit: "previous" (a file or link at its name) or "none"."""
    return {t: "previous" if os.path.lexists(t) else "none" for t in targets}


def describe_states(states: dict[Path, str], kept: dict[Path, Path] | None = None) -> str:
    """The targets' states in words: which are this run's new files, which the previous ones."""
    parts = []
    for t, s in states.items():
        if s == "new":
            parts.append(f"{t} is this run's new file")
        elif s == "previous":
            parts.append(f"{t} is the previous file, unchanged")
        else:
            parts.append(f"there is no {t}, as before")
        if kept and t in kept:
            parts[-1] += f" (the previous one is kept at {kept[t]})"
    lead = "nothing written" if "new" not in states.values() else "partly written"
    return f"{lead}: " + "; ".join(parts)


def commit_together(pairs: list[tuple[Path, Path, bool]]) -> None:
    """Rename each finished temporary over its target (tmp, target, replace): replace=False puts the
    file in place only where no file has appeared at the target (a hard link, which fails if one has,
    then the temporary removed), replace=True replaces what is there. An error at any step undoes the
    steps before it (each replaced file was first linked aside under a new temporary name, and put
    back), so the targets hold either every new file or every previous one; where that cannot be
    done (no hard links on this file system, or the undo failing too) CommitFailed.states says what
    each holds. The caller holds SIGINT and SIGTERM back meanwhile (workflows.outputs.commit_files);
    a kill (SIGKILL) between two renames leaves the new files before it beside the previous ones
    after it (the summary's recording_sha256 tells them apart)."""
    folder = pairs[0][1].parent.absolute()
    for tmp, target, _ in pairs:
        if tmp.parent.absolute() != folder or target.parent.absolute() != folder:
            raise ValueError("commit_together: every file must be in one folder")
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
    states = file_states([t for _, t, _ in pairs])
    aside: dict[Path, Path | None] = {}
    placed: list[tuple[Path, int]] = []
    target = pairs[0][1]
    try:
        for tmp, target, replace in pairs:
            if os.path.isdir(target) and not os.path.islink(target):
                raise IsADirectoryError(errno.EISDIR, "is a folder", str(target))
            if replace and os.path.lexists(target):
                aside[target] = _link_aside(target)
            ino = os.lstat(tmp).st_ino
            _put(tmp, target, replace)
            placed.append((target, ino))
            states[target] = "new"
    except OSError as e:
        kept = _undo(placed, aside, states)
        raise CommitFailed(e, target, states, kept) from None
    for b in aside.values():
        remove_temp(b)


def _put(tmp: Path, target: Path, replace: bool) -> None:
    if replace:
        os.replace(tmp, target)
        forget(tmp)
        return
    try:
        os.link(tmp, target, follow_symlinks=False)
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, "a file appeared at its name while this run went on", str(target)) from None
    except OSError as e:
        if e.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK, errno.ENOSYS):
            raise
        if os.path.lexists(target):  # no hard links here: the check and the rename are two steps
            raise FileExistsError(
                errno.EEXIST, "a file appeared at its name while this run went on", str(target)
            ) from None
        os.replace(tmp, target)
        forget(tmp)
        return
    remove_temp(tmp)


def _link_aside(target: Path) -> Path | None:
    """A second name for the file at `target` (a new temporary, made by link(): never an existing
    name), so that a commit that fails later can put it back; None where the file system has no hard
    links."""
    for _ in range(100):
        aside = target.parent / f".{target.name}.{os.getpid()}.{secrets.token_hex(4)[:8]}.tmp"
        try:
            os.link(target, aside, follow_symlinks=False)
        except FileExistsError:
            continue
        except OSError:
            return None
        _MADE.add(Path(os.path.abspath(aside)))
        return aside
    return None


def _undo(placed: list[tuple[Path, int]], aside: dict, states: dict[Path, str]) -> dict[Path, Path]:
    """Put back what the targets held before the commit (the latest first); returns where a previous
    file that could not be put back is kept."""
    kept = {}
    for target, ino in reversed(placed):
        try:
            if aside.get(target) is not None:
                os.replace(aside[target], target)
                forget(aside.pop(target))
                states[target] = "previous"
            elif states.get(target) == "new" and target not in aside:
                if os.lstat(target).st_ino == ino:  # still this run's file: it had no previous one
                    os.unlink(target)
                states[target] = "none"
        except OSError:
            pass
    for target, b in aside.items():
        if b is not None:
            if states.get(target) == "new":
                kept[target] = b
                forget(b)  # the previous file itself now: no temporary to remove
            else:
                remove_temp(b)
    return kept


def _pid_of_temp(name: str, target_name: str | None) -> int | None:
    """The pid in a temporary's name (temp_beside's pattern, of `target_name` where given); None for
    any other name."""
    m = TEMP_NAME.fullmatch(name)
    if not m or (target_name is not None and m["name"] != target_name):
        return None
    pid = int(m["pid"])
    return pid if pid <= PID_MAX else None


def remove_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Temporary files `.<name>.<pid>.<random>.tmp` beside `path` (of every file, where `path` is a
    folder) left by a process of this user that is gone (a run killed with SIGKILL, a crash): removed.
    Only plain files (not links, not folders) owned by this user and named by temp_beside's pattern
    are; those of a live process are left alone. Returns what was removed."""
    path = Path(path)
    folder, name = (path, None) if path.is_dir() else (path.parent, path.name)
    gone = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return gone
    for entry in entries:
        pid = _pid_of_temp(entry.name, name)
        if pid is not None and remove_if_stale(folder / entry.name, pid):
            gone.append(folder / entry.name)
    return gone


def remove_if_stale(p: Path, pid: int) -> bool:
    """Remove the temporary `p` written by process `pid` where that process is gone and `p` is a plain
    file (not a link, not a folder) of this user; returns whether it was removed."""
    if not 0 < pid <= PID_MAX or _alive(pid):
        return False
    try:
        st = os.lstat(p)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid():
            return False
        p.unlink()
    except OSError:
        return False
    return True


def remove_own_temps(path: str | os.PathLike) -> None:
    """The temporaries this process made beside `path` (a run that stops before it renames them)."""
    path = Path(os.path.abspath(path))
    for p in [p for p in _MADE if p.parent == path.parent and p.name.startswith(f".{path.name}.")]:
        remove_temp(p)


LOCK_HINT = "wait for it to finish, or give another --out"


@contextmanager
def output_lock(path: str | os.PathLike):
    """Hold `.<name>.lock` beside `path` (made with O_EXCL, holding this process's id) while a run
    writes `path`: a second run to the same target is refused by name instead of racing the first to
    the rename. A lock whose process is gone (a run killed with SIGKILL) is taken over where it is a
    plain file of this user that holds a pid; anything else at its name (a folder, a link, another
    user's file, other text) is refused with one line and left alone. Folders made for the lock are
    removed again if nothing else was written into them."""
    from .errors import GranwarpError

    path = Path(path)
    made = []
    p = path.parent
    while not p.exists():
        made.append(p)
        p = p.parent
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = path.with_name(f".{path.name}.lock")
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
            break
        except FileExistsError:
            why = _foreign_lock(lock)
            if why is not None:
                _remove_made(made)
                raise GranwarpError(f"{path}: {why}") from None
            lock.unlink(missing_ok=True)  # its run is gone: take it over
    else:
        raise GranwarpError(f"{path}: cannot take the lock {lock}")
    try:
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        yield lock
    finally:
        lock.unlink(missing_ok=True)
        _remove_made(made)


def _foreign_lock(lock: Path) -> str | None:
    """Why the existing `lock` is not to be taken over (a live run holds it, or it is not a lock of
    this user's runs); None: a dead run's lock, to take over."""
    try:
        st = os.lstat(lock)
    except FileNotFoundError:
        return None
    remove = f"remove {lock} if no such run is going on"
    if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid() or st.st_size > 32:
        what = "a folder" if stat.S_ISDIR(st.st_mode) else "a link" if stat.S_ISLNK(st.st_mode) else "a file"
        whose = "" if st.st_uid == os.geteuid() else " of another user"
        return f"{lock} is {what}{whose}, not a lock this user's runs made; {remove}"
    try:
        text = lock.read_text(errors="replace").strip()
    except OSError as e:
        return f"{lock} cannot be read ({e.strerror or e}); {remove}"
    if text and not (text.isdigit() and 0 < int(text) <= PID_MAX):
        return f"{lock} holds {text[:40]!r}, not a process id; {remove}"
    pid = int(text or "0")
    young = time.time() - st.st_mtime < 5
    # an empty lock that young is one another run has just made and not yet signed
    if (pid > 0 and _alive(pid)) or (pid == 0 and young):
        who = f"process {pid}" if pid else "one just starting"
        return f"another granwarp run ({who}) is writing it; {LOCK_HINT} ({remove})"
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _remove_made(folders: list[Path]) -> None:
    for p in folders:  # innermost first; a folder that holds anything stays
        try:
            p.rmdir()
        except OSError:
            return


def write_error(target: Path, e: BaseException) -> OutputError:
    """The one line for a file that could not be written (what is at its name then, the caller says)."""
    if getattr(e, "errno", None) == errno.ENOSPC or "No space left" in str(e):
        return OutputError(f"cannot write {target}: no space left on {Path(target).parent.resolve()}")
    why = getattr(e, "strerror", None) or e
    folder = Path(target).parent
    if isinstance(e, OSError) and folder.is_dir() and e.errno in (errno.ENOENT, errno.EACCES, errno.EPERM, errno.EROFS):
        return OutputError(f"cannot write {target}: {folder} takes no new files ({why})")
    return OutputError(f"cannot write {target}: {why}")
