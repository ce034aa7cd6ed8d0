"""Checkpoints of an ensemble: finished shards of piles saved atomically, each folder owned by one run.

A folder holds a fingerprint of what decides the result (the scene less where its outputs go, and the
shard layout) and one file per finished shard. The same run started again loads them and solves only
the rest; another run's folder, or a damaged fingerprint, is refused with the folder named.

A shard file is a first line, `granwarp-shard {"format", "fingerprint", "shard", "bytes", "sha256"}`,
then the result as data (shard_data.py: numeric arrays and plain values, no pickle). The checksum covers
the folder's fingerprint, the shard's piles and the data, so a shard of another run copied in, one
renamed to other piles, or a flipped bit is refused by name; a truncated one (shorter than its first
line says) is solved again. The checksum is not keyed on a secret: anyone who can write the folder can
compute a valid one, so it detects damage and mistakes, not forgery (docs/reliability.md).

Everything in a folder is read as untrusted and in bounded time: a shard's name must be one granwarp
writes, of piles within the run and of no more than a shard's piles, not overlapping another; it must
be a regular file (not a link or a folder) no larger than a shard of the plan can be; a pickle of an
older granwarp is refused unread. Each problem is one GranwarpError naming the file.

Removal deletes only what granwarp made: the shard files and fingerprint this run saved or verified as
its own, and folders it made (each marked by a file it created with O_EXCL) once they hold nothing else;
a folder that holds anything else is kept, and `remove` says so.
"""

from __future__ import annotations

import abc
import hashlib
import json
import os
import re
import stat
from pathlib import Path

from ..core.errors import GranwarpError
from ..core.files import atomic_path, remove_if_stale
from ..scene import Scene, result_key, scene_to_toml
from .shard_data import Expected, ShardError, decode, encode

# the format of the shards and of the fingerprint: checkpoints of another format are refused, not half-read
ACCUMULATOR_FORMAT = (
    7  # 5: a pickle of the result; 6: its numbers as data (shard_data.py); 7: per-pile moments of the fractions
)

MARK = ".granwarp-folder"  # in a folder granwarp made: it may remove the folder once it is empty
_MAGIC = b"granwarp-shard "
_HEAD = 4096  # a shard's first line is shorter
_FINGERPRINT_BYTES = 64 << 20
_TEMP = re.compile(
    r"\.(piles-\d{8,10}-\d{8,10}\.shard|shard-\d{5,10}\.shard|fingerprint\.json)\.(\d{1,10})\.\w{1,16}\.tmp"
)
_OLD = re.compile(r"(piles-\d+-\d+|shard-\d+)\.pkl")


def fingerprint(scene: Scene, ranges) -> str:
    # what decides the result (not where it is written, nor how output.dir is spelled), and the layout
    text = result_key(scene) + json.dumps(ranges) + f"|format={ACCUMULATOR_FORMAT}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def local_fingerprint(scene: Scene, size: int) -> str:
    # not runs: a later run may add piles
    text = result_key(scene, runs=False) + f"|shard={size}|format={ACCUMULATOR_FORMAT}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _no_link(path, flags: int) -> int:
    # opened as it was checked: never through a link, and never blocking on a FIFO swapped in since
    return os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK)


def _kind(path: Path) -> str | None:
    """None for a regular file (not a link), else what it is; FileNotFoundError where nothing is."""
    mode = os.lstat(path).st_mode
    if stat.S_ISREG(mode):
        return None
    return "a symbolic link" if stat.S_ISLNK(mode) else "a folder" if stat.S_ISDIR(mode) else "not a regular file"


def make_folders(folder: Path) -> None:
    """Make `folder` and the parents it lacks, each marked as granwarp's (MARK, made with O_EXCL), so
    that removal can tell them from folders someone else made."""
    missing = []
    p = folder
    while not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    made: list[Path] = []
    try:
        for d in reversed(missing):
            try:
                os.mkdir(d)
            except FileExistsError:
                continue  # made meanwhile by someone else: not granwarp's
            made.append(d)
            fd = os.open(d / MARK, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
            with os.fdopen(fd, "w") as f:
                f.write("made by granwarp for its checkpoints; removed with the folder\n")
    except OSError:  # a full disk: none of the folders this call made stays
        for d in reversed(made):
            (d / MARK).unlink(missing_ok=True)
            os.rmdir(d)
        raise


def _remove_stale_temps(folder: Path) -> None:
    """Shard and fingerprint temporaries (granwarp's own names only) whose process is gone: a run killed
    while it wrote them. Only this user's plain files are, by the rule every temporary is removed by."""
    for entry in os.scandir(folder):
        m = _TEMP.fullmatch(entry.name)
        if m:
            remove_if_stale(Path(entry.path), int(m.group(2)))


def _read_fingerprint(meta: Path, folder: Path) -> str:
    damaged = f"{meta}: not a granwarp checkpoint fingerprint (empty or damaged); remove {folder} to start over"
    kind = _kind(meta)
    if kind:
        raise GranwarpError(f"{meta}: {kind}, not a granwarp checkpoint fingerprint; remove {folder} to start over")
    if os.path.getsize(meta) > _FINGERPRINT_BYTES:
        raise GranwarpError(damaged)
    with open(meta, "rb", opener=_no_link) as f:
        try:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise ValueError
            have = json.loads(f.read(_FINGERPRINT_BYTES))["fingerprint"]
        except (ValueError, KeyError, TypeError, RecursionError):
            raise GranwarpError(damaged) from None
    if not isinstance(have, str):
        raise GranwarpError(damaged)
    return have


def claim_folder(folder: Path, key: str, payload: dict, mismatch: str) -> bool:
    """A checkpoint folder belongs to one fingerprint: refuse another's, or a damaged fingerprint, with
    the folder named; claim a new folder. Returns whether this call wrote the fingerprint."""
    meta = folder / "fingerprint.json"
    for d in (folder, folder.parent):  # <scene>.shards/<label>: a link at either would lead writes elsewhere
        if os.path.islink(d):
            raise GranwarpError(f"{d}: a symbolic link; granwarp keeps checkpoints in a folder of its own")
    if folder.is_dir():
        _remove_stale_temps(folder)  # shards a killed run was writing
    if os.path.lexists(meta):
        have = _read_fingerprint(meta, folder)
        if have != key:
            raise GranwarpError(
                f"{folder}: {mismatch} (fingerprint {have[:40]}, this run {key}); remove the folder "
                f"to start over, or run the scene that made them"
            )
        return False
    make_folders(folder)
    with atomic_path(meta) as tmp:
        tmp.write_text(json.dumps({"fingerprint": key, "format": ACCUMULATOR_FORMAT, **payload}))
    return True


def _digest(key: str, shard, data: bytes) -> str:
    h = hashlib.sha256(_MAGIC + json.dumps([key, shard]).encode() + b"\n")
    h.update(data)
    return h.hexdigest()


def _header(path: Path, raw: bytes, key: str, shard, size: int, most: int):
    """(first line's length, the data's length, its checksum) of a shard file whose first bytes are
    `raw`, or None where the file is truncated (solved again); a GranwarpError where it is not a shard of
    this run."""
    refuse = lambda why: GranwarpError(f"{path}: {why}; remove it to solve that shard again")  # noqa: E731
    head, sep, _ = raw.partition(b"\n")
    if not sep and len(raw) < _HEAD and _MAGIC.startswith(raw[: len(_MAGIC)]):
        return None  # empty, or cut within its first line
    if not head.startswith(_MAGIC):
        raise refuse("not a granwarp shard (its first line is not granwarp's)")
    try:
        meta = json.loads(head[len(_MAGIC) :])
        n, digest = int(meta["bytes"]), str(meta["sha256"])
    except (ValueError, KeyError, TypeError, RecursionError, OverflowError):
        raise refuse("its first line is damaged") from None
    if meta.get("format") != ACCUMULATOR_FORMAT:
        raise refuse(
            "a pickled shard of an older granwarp, not read (shards are data now, and another format is never loaded)"
            if "format" not in meta
            else f"a shard of another granwarp format ({str(meta.get('format'))[:20]}, this one reads "
            f"{ACCUMULATOR_FORMAT}), not read"
        )
    if meta.get("fingerprint") != key or meta.get("shard") != shard:
        raise refuse(
            f"a shard of another run (fingerprint {str(meta.get('fingerprint'))[:40]}, shard "
            f"{str(meta.get('shard'))[:40]}; this folder's are {key}, {shard})"
        )
    if not 0 <= n <= most:
        raise refuse(f"its first line says {n} bytes, more than a shard of this run holds ({most})")
    have = size - len(head) - 1
    if have < n:
        return None
    if have > n:
        raise refuse(f"{have} bytes after its first line, which says {n}")
    return len(head) + 1, n, digest


def _load(path: Path, key: str, shard, want: Expected, warn):
    """The shard at `path` (shard_data.Shard), None where there is none or it is truncated (solved
    again), or a GranwarpError naming the file and what is wrong."""
    try:
        kind = _kind(path)
    except FileNotFoundError:
        return None
    if kind:
        raise GranwarpError(f"{path}: {kind}, not a shard granwarp wrote (shards are plain files); remove it")
    with open(path, "rb", opener=_no_link) as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):  # swapped in since the check above
            raise GranwarpError(f"{path}: not a regular file, not a shard granwarp wrote; remove it")
        size = st.st_size
        raw = f.read(_HEAD)
        got = _header(path, raw, key, shard, size, want.max_bytes())
        if got is None:
            warn(f"{path}: truncated ({size} bytes); solving that shard again")
            return None
        start, n, digest = got
        f.seek(start)
        data = f.read(n)
    if len(data) != n or _digest(key, shard, data) != digest:
        raise GranwarpError(
            f"{path}: its contents do not match the checksum it was saved with (a damaged or "
            f"altered file); remove it to solve that shard again"
        )
    try:
        return decode(data, want)
    except ShardError as e:
        raise GranwarpError(f"{path}: not a shard of this run: {e}; remove it to solve that shard again") from None


def _save(path: Path, result, key: str, shard, provenance: dict | None = None) -> None:
    data = encode(result, provenance)
    meta = {"format": ACCUMULATOR_FORMAT, "fingerprint": key, "shard": shard, "bytes": len(data)}
    meta["sha256"] = _digest(key, shard, data)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(_MAGIC + json.dumps(meta).encode() + b"\n")
            f.write(data)


class _Folder(abc.ABC):
    folder: Path
    key: str

    def _claim(self, payload: dict, mismatch: str) -> None:
        self.own: set[Path] = set()  # what removal may delete: files this run saved or verified as its own
        claim_folder(self.folder, self.key, payload, mismatch)
        self.own.add(self.folder / "fingerprint.json")
        self._check_names()

    @abc.abstractmethod
    def _names(self, entry: str):
        """The shard an entry's name is (a tuple), None for a name that is not a shard's, or a
        GranwarpError for a name of granwarp's pattern that no shard of this folder has."""

    def _check_names(self) -> None:
        for entry in sorted(os.listdir(self.folder)):
            if _OLD.fullmatch(entry):
                raise GranwarpError(
                    f"{self.folder / entry}: a pickled shard of an older granwarp, not read (shards are data "
                    f"now, and another format is never loaded); remove it, or the folder to start over"
                )
            if self._names(entry) is not None and _kind(self.folder / entry):
                raise GranwarpError(
                    f"{self.folder / entry}: {_kind(self.folder / entry)}, not a shard granwarp wrote "
                    f"(shards are plain files); remove it"
                )

    def remove(self) -> list[str]:
        """Delete this run's shards and fingerprint, then its folder and `<scene>.shards` where granwarp
        made them and they hold nothing else; returns a line for each folder kept that way."""
        for p in self.own:
            try:
                if _kind(p) is None:
                    os.unlink(p)
            except FileNotFoundError:
                pass
        notes = []
        for d in (self.folder, self.folder.parent):
            left = sorted(os.listdir(d)) if os.path.isdir(d) else None
            if left is None:
                continue
            others = [e for e in left if e != MARK and not os.path.lexists(d / e / MARK)]
            if MARK in left and len(left) == 1:
                os.unlink(d / MARK)
                os.rmdir(d)
            elif others:
                shown = ", ".join(others[:3]) + (f" and {len(others) - 3} more" if len(others) > 3 else "")
                notes.append(f"kept {d}: it holds what granwarp did not make ({shown})")
            elif MARK not in left and d == self.folder:
                notes.append(f"kept {d}: granwarp did not make that folder")
            if d == self.folder and os.path.isdir(d):
                break  # the run's folder stays, and so does the one that holds it
        return notes


class Checkpoints(_Folder):
    """A fixed shard layout's checkpoints (the Ray path): shard i as shard-<i>.shard."""

    def __init__(self, folder: Path, scene: Scene, ranges, expected):
        self.folder = Path(folder)
        self.ranges = ranges
        self.key = fingerprint(scene, ranges)
        self.expected = expected  # (lo, hi) -> shard_data.Expected
        self._claim(
            {"scene_toml": scene_to_toml(scene), "shards": ranges},
            "these checkpoints were made for a different scene or shard layout, or by an older granwarp",
        )

    def _names(self, entry: str):
        if not entry.startswith("shard-") or not entry.endswith(".shard"):
            return None
        m = re.fullmatch(r"shard-(\d{5,10})\.shard", entry)
        if not m or int(m.group(1)) >= len(self.ranges):
            raise GranwarpError(
                f"{self.folder / entry[:80]}: not a shard of this run (its {len(self.ranges)} shards are "
                f"shard-00000.shard .. shard-{len(self.ranges) - 1:05d}.shard); remove it"
            )
        return (int(m.group(1)),)

    def path(self, i: int) -> Path:
        return self.folder / f"shard-{i:05d}.shard"

    def load(self, i: int, warn=lambda m: None):
        """Shard i as shard_data.Shard (with the host and pid that ran it), or None."""
        got = _load(self.path(i), self.key, i, self.expected(*self.ranges[i]), warn)
        if got is not None:
            self.own.add(self.path(i))
        return got

    def save(self, i: int, result, provenance: dict) -> None:
        self.own.add(self.path(i))
        _save(self.path(i), result, self.key, i, provenance)


class PileCheckpoints(_Folder):
    """A plain run's checkpoints: shards of `size` consecutive piles, each saved once solved and named
    by its pile range, under <output.dir>/<scene>.shards/local/. The fingerprint leaves out `runs`, so
    the same scene run again with more piles reuses every finished shard."""

    def __init__(self, folder: Path, scene: Scene, size: int, expected):
        self.folder = Path(folder)
        self.size = size
        self.key = local_fingerprint(scene, size)
        self.expected = expected  # (lo, hi) -> shard_data.Expected
        self._claim(
            {"shard_piles": size, "scene_toml": scene_to_toml(scene)},
            "these checkpoints were made for a different scene (or another --shard-piles, or by an older granwarp)",
        )

    def _names(self, entry: str):
        if not entry.startswith("piles-") or not entry.endswith(".shard"):
            return None
        m = re.fullmatch(r"piles-(\d{8,10})-(\d{8,10})\.shard", entry)
        lo, hi = (int(m.group(1)), int(m.group(2))) if m else (0, 0)
        if not m or not lo < hi <= min(lo + self.size, 2**31 - 1):
            raise GranwarpError(
                f"{self.folder / entry[:80]}: not a shard granwarp writes here (piles-LO-HI.shard, LO < HI "
                f"<= LO + {self.size} piles, at most 2**31 - 1); remove it"
            )
        return lo, hi

    def path(self, lo: int, hi: int) -> Path:
        return self.folder / f"piles-{lo:08d}-{hi:08d}.shard"

    def load(self, lo: int, hi: int, warn=lambda m: None):
        got = _load(self.path(lo, hi), self.key, [lo, hi], self.expected(lo, hi), warn)
        if got is not None:
            self.own.add(self.path(lo, hi))
        return got

    def save(self, lo: int, hi: int, result) -> None:
        self.own.add(self.path(lo, hi))
        _save(self.path(lo, hi), result, self.key, [lo, hi])

    def finished(self) -> list[tuple[int, int]]:
        """The finished shards' pile ranges, in order; two that overlap are refused by name (one of
        them is not this run's)."""
        found = sorted((r, e) for e in os.listdir(self.folder) if (r := self._names(e)) is not None)
        for (a, ea), (b, eb) in zip(found, found[1:]):
            if b[0] < a[1]:
                raise GranwarpError(
                    f"{self.folder / eb}: its piles overlap those of {ea} (a run's shards never do); "
                    f"remove the one that is not this run's"
                )
        for _, e in found:
            kind = _kind(self.folder / e)
            if kind:
                raise GranwarpError(f"{self.folder / e}: {kind}, not a shard granwarp wrote; remove it")
        return [r for r, _ in found]
