"""Files written atomically: a temporary beside the target, renamed over it on success."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temp_beside(path: Path) -> Path:
    """A new, empty temporary file beside `path`, `.<name>.<pid>.<random>.tmp`, made with O_EXCL (never
    a name planted beforehand, nor a link followed), with the mode a new file gets."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())
    return Path(tmp)


@contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside `path`; on success it replaces `path` in one rename, on any
    error (or Ctrl-C) it is removed, so `path` never holds a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())   # mkstemp makes the file private; give it the usual mode
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def remove_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Temporary files `.<name>.<pid>.*tmp` beside `path` whose process is gone (a run killed with
    SIGKILL, a crash): removed; those of a live process are left alone. Returns what was removed."""
    path = Path(path)
    gone = []
    for p in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            pid = int(p.name[len(path.name) + 2:].split(".")[0])
        except ValueError:
            continue
        try:
            os.kill(pid, 0)
            continue                       # alive (or not ours to signal): leave it
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        try:
            p.unlink()
            gone.append(p)
        except OSError:
            pass
    return gone

