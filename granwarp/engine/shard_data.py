"""A shard's result as plain data: numeric arrays in an npz archive and plain values in JSON, nothing else.

A checkpoint's shard (checkpoints.py) holds the result of piles lo .. hi - 1: its counts and times, the
state of every accumulator (the fields its class names in `state_fields`; ExactSum, Moments and
VectorMoments as int64 limbs, int64 integers, float64 values and their counts), the full networks of the
scene's network piles among them and, for a Ray task, where it ran. `encode` writes them as an
uncompressed zip of .npy arrays (NumPy's npz) and one JSON member of the plain values. `decode` reads back only what a
fresh result of the same plan (`Expected`) has: the same member names; each array's dtype and shape,
read from its .npy header and checked against the plan before its data are read; values of the type and
range expected. There is no pickle anywhere, and no object or structured dtype gets past the header
check. A file that is not such a shard raises ShardError saying what is wrong.

npz and JSON rather than HDF5: both readers are memory-safe Python (zipfile, and NumPy's .npy header, a
literal read by ast.literal_eval), so a crafted file can make them raise but not crash the process;
libhdf5 parses a far richer format in C, where crafted files have crashed it. The shard is for resuming
runs; the summary (io/summary.py) is the HDF5 file for exchange.
"""

from __future__ import annotations

import io
import json
import math
import re
import struct
import zipfile
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..kernels.exact import K_SPAN
from ..stats.exact import MAX_LIMBS, ExactSum
from ..stats.moments import Moments, VectorMoments
from .networks import RowForces

FORCES = ("V", "Ax", "f1", "f2", "R", "L")  # a network row's float arrays (RowForces)
_VALUES = "values.json"
_MEMBER = 512  # bytes a member adds beside its data, at most: zip headers, name, .npy header
_DEVICE = re.compile(r"cpu|cuda:\d{1,3}")


class ShardError(Exception):
    """What makes a file not a shard of this run (a clause: the caller names the file)."""


@dataclass
class Expected:
    """What a shard of piles lo .. hi - 1 of a plan must hold: `accumulators()` gives a fresh result's
    accumulators (their names, fields, dtypes and shapes are the ones a shard may have), `widest` the
    most slots a row of the run can have (core.plan.widest_row), which bounds the axes that grow."""

    piles: tuple[int, int]
    rows: int
    widest: int
    accumulators: Callable[[], dict]
    network_piles: tuple[int, ...] = ()
    provenance: bool = False  # a Ray task's shard: the host and process that ran it
    copies: int = 1  # entries per pile (engine.ensemble.Hook.copies), which some counts count

    @property
    def span(self) -> int:
        return 2 * self.widest + 2  # bins of x, windows, grid columns: none is wider

    @property
    def ints(self) -> int:
        return max((self.piles[1] - self.piles[0]) * self.copies, self.span)  # counts of piles, offsets of spans

    def max_bytes(self) -> int:
        """The most bytes a shard of this plan can hold: its file is refused above that, unread."""
        total, members = 1 << 20, 1  # the JSON member of plain values
        for acc in self.accumulators().values():
            spans, piles = getattr(acc, "spans", {}), getattr(acc, "pile_axes", {})
            for f in acc.state_fields:
                n, m = _bound(getattr(acc, f), _Axes(spans.get(f), piles.get(f)), self)
                total, members = total + n, members + m
        per_row = 8 + 8 * (1 + len(FORCES)) * self.widest  # width, iterations; k and forces of each slot
        total += len(self.network_piles) * (self.rows * per_row + 4 * _MEMBER)
        return total + members * _MEMBER


@dataclass
class Shard:
    """What a shard holds (engine.ensemble.Result less its scene, which is the run's own)."""

    n_piles: int
    sites: int
    wall_time: float
    device: str
    observables: dict
    networks: dict
    build_time: float
    provenance: dict | None


# ---- writing ------------------------------------------------------------------------------------


def encode(result, provenance: dict | None = None) -> bytes:
    """A result (engine.ensemble.Result) as an npz archive's bytes; provenance: a Ray task's host and pid."""
    arrays: dict[str, np.ndarray] = {}
    values: dict = {
        "n_piles": int(result.n_piles),
        "sites": int(result.sites),
        "wall_time": float(result.wall_time),
        "build_time": float(result.build_time),
        "device": str(result.device),
    }
    if provenance is not None:
        values["host"], values["pid"] = str(provenance["host"]), int(provenance["pid"])
    for name, acc in result.observables.items():
        for f in acc.state_fields:
            _flatten(getattr(acc, f), f"obs.{name}.{f}", arrays, values)
    for p, rows in result.networks.items():
        key = f"net.{int(p)}"
        arrays[key + ".widths"] = np.array([len(r.k) for r in rows], dtype=np.int64)
        arrays[key + ".iterations"] = np.array([r.iterations for r in rows], dtype=np.int64)
        arrays[key + ".k"] = np.concatenate([np.asarray(r.k, dtype=np.int64) for r in rows] or [np.zeros(0, np.int64)])
        arrays[key + ".forces"] = np.stack(
            [
                np.concatenate([np.asarray(getattr(r, n), dtype=np.float64) for r in rows] or [np.zeros(0)])
                for n in FORCES
            ]
        )
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr(_VALUES, json.dumps(values))
        for key, a in arrays.items():
            npy = io.BytesIO()
            np.lib.format.write_array(npy, np.ascontiguousarray(a), version=(1, 0), allow_pickle=False)
            z.writestr(key + ".npy", npy.getvalue())
    return buf.getvalue()


def _flatten(obj, key: str, arrays: dict, values: dict) -> None:
    if isinstance(obj, ExactSum):
        parts = obj.parts()
        values[key + ".base"] = parts.pop("base")
        for name, a in parts.items():
            arrays[f"{key}.{name}"] = a
    elif isinstance(obj, (Moments, VectorMoments)):
        values[key + ".n"] = int(obj.n)
        _flatten(obj.S1, key + ".S1", arrays, values)
        _flatten(obj.S2, key + ".S2", arrays, values)
    elif isinstance(obj, np.ndarray):
        arrays[key] = obj
    elif isinstance(obj, (int, np.integer)) and not isinstance(obj, bool):
        values[key] = int(obj)
    elif isinstance(obj, (float, np.floating)):
        values[key] = float(obj)
    else:  # an accumulator's state field of a kind a shard does not hold: a fault of granwarp's, not the file's
        raise TypeError(f"{key}: a {type(obj).__name__} (a shard holds arrays, ints, floats and exact sums)")


# ---- reading ------------------------------------------------------------------------------------


def decode(payload: bytes, want: Expected) -> Shard:
    """The shard that `payload` (encode's bytes) holds, read as `want` says it must be, or ShardError."""
    try:
        z = zipfile.ZipFile(io.BytesIO(payload))
        r = _Reader(z)
        out = _read(r, want)
    except ShardError:
        raise
    except (
        zipfile.BadZipFile,
        zipfile.LargeZipFile,
        EOFError,
        OSError,
        ValueError,
        NotImplementedError,
        RuntimeError,
        struct.error,
    ) as e:
        # what zipfile raises for a damaged archive (an encrypted member, a bad local header, ...)
        raise ShardError(f"not an npz archive of a shard ({str(e)[:200]})") from None
    r.all_read()
    return out


def _read(r: _Reader, want: Expected) -> Shard:
    lo, hi = want.piles
    n_piles = r.integer("n_piles", hi - lo, hi - lo)
    sites = r.integer("sites", 0, 1 << 62)
    wall, build = r.number("wall_time", finite=True), r.number("build_time", finite=True)
    device = r.text("device", 16)
    if not _DEVICE.fullmatch(device):
        raise ShardError(f"its device {device!r} is not cpu or cuda:N")
    prov = None
    if want.provenance:
        prov = {"host": r.text("host", 255), "pid": r.integer("pid", 0, 1 << 31), "piles": [lo, hi]}
    observables = {}
    for name, acc in want.accumulators().items():
        spans, piles = getattr(acc, "spans", {}), getattr(acc, "pile_axes", {})
        for f in acc.state_fields:
            axes = _Axes(spans.get(f), piles.get(f))
            setattr(acc, f, _restore(getattr(acc, f), f"obs.{name}.{f}", r, want, axes))
        lengths = {f: getattr(acc, f).shape[axis] for f, axis in spans.items()}
        if len(set(lengths.values())) > 1:
            raise ShardError(f"the spans of obs.{name} disagree ({lengths})")
        if piles and not np.array_equal(acc.ids, np.arange(lo, hi)):
            raise ShardError(f"obs.{name}.ids are not the piles {lo} .. {hi - 1}, each once, in order")
        observables[name] = acc
    networks = {p: _network(r, f"net.{p}", want) for p in want.network_piles}
    return Shard(n_piles, sites, wall, device, observables, networks, build, prov)


@dataclass(frozen=True)
class _Axes:
    """The axes of a field that are not the template's: one that grows as piles come (up to the run's
    span), one with a row per pile (exactly the shard's piles)."""

    span: int | None = None
    pile: int | None = None


_FIXED = _Axes()


def _dims(shape: tuple, axes: _Axes, want: Expected | None) -> tuple:
    """Each axis as (least, most) length: the template's, up to the run's span along an axis that
    grows, the shard's piles along a pile axis."""
    n = 0 if want is None else want.piles[1] - want.piles[0]
    span = 0 if want is None else want.span
    return tuple((0, span) if i == axes.span else (n, n) if i == axes.pile else (d, d) for i, d in enumerate(shape))


def _restore(tmpl, key: str, r: _Reader, want: Expected, axes: _Axes):
    """The value of field `key` read as the template's kind, dtype and shape."""
    if isinstance(tmpl, ExactSum):
        ints = r.array(key + ".ints", np.int64, _dims(tmpl.shape, axes, want))
        special = r.array(key + ".special", np.float64, _dims(ints.shape, _FIXED, None))
        limbs = r.array(key + ".limbs", np.int64, (*_dims(ints.shape, _FIXED, None), (0, MAX_LIMBS)))
        base = r.integer(key + ".base", -2 * K_SPAN, 2 * K_SPAN)
        try:
            return ExactSum.from_parts(base, limbs, ints, special)
        except ValueError as e:
            raise ShardError(f"{key}: {e}") from None
    if isinstance(tmpl, (Moments, VectorMoments)):
        n = r.integer(key + ".n", 0, want.ints)
        S1 = _restore(tmpl.S1, key + ".S1", r, want, axes)
        S2 = _restore(tmpl.S2, key + ".S2", r, want, axes)
        if S1.shape[:-1] != S2.shape[:-1] or (isinstance(tmpl, Moments) and S1.shape != S2.shape):
            raise ShardError(f"{key}: its sums {S1.shape} and sums of products {S2.shape} disagree")
        return Moments(n, S1, S2) if isinstance(tmpl, Moments) else VectorMoments(n, S1, S2, tmpl.d)
    if isinstance(tmpl, np.ndarray):
        return r.array(key, tmpl.dtype, _dims(tmpl.shape, axes, want))
    if isinstance(tmpl, (int, np.integer)) and not isinstance(tmpl, bool):
        return r.integer(key, -want.ints, want.ints)
    if isinstance(tmpl, (float, np.floating)):
        return r.number(key)
    raise TypeError(f"{key}: a {type(tmpl).__name__} (a shard holds arrays, ints, floats and exact sums)")


def _bound(tmpl, axes: _Axes, want: Expected) -> tuple[int, int]:
    """(most bytes, members) that field `tmpl` takes in a shard."""
    if isinstance(tmpl, ExactSum):
        n = math.prod(hi for _, hi in _dims(tmpl.shape, axes, want))
        return 8 * n * (MAX_LIMBS + 2), 3
    if isinstance(tmpl, (Moments, VectorMoments)):
        (a, i), (b, j) = _bound(tmpl.S1, axes, want), _bound(tmpl.S2, axes, want)
        return a + b, i + j
    if isinstance(tmpl, np.ndarray):
        return tmpl.dtype.itemsize * math.prod(hi for _, hi in _dims(tmpl.shape, axes, want)), 1
    return 0, 0


def _network(r: _Reader, key: str, want: Expected) -> list[RowForces]:
    widths = r.array(key + ".widths", np.int64, ((want.rows, want.rows),))
    if widths.min(initial=0) < 0 or widths.max(initial=0) > want.widest:
        raise ShardError(f"{key}.widths: row widths outside 0 .. {want.widest}")
    total = int(widths.sum())
    iters = r.array(key + ".iterations", np.int64, ((want.rows, want.rows),))
    k = r.array(key + ".k", np.int64, ((total, total),))
    forces = r.array(key + ".forces", np.float64, ((len(FORCES), len(FORCES)), (total, total)))
    cuts = np.cumsum(widths)[:-1]
    ks, fs = np.split(k, cuts), np.split(forces, cuts, axis=1)
    return [
        RowForces(k=ks[i], **{n: fs[i][j].copy() for j, n in enumerate(FORCES)}, iterations=int(iters[i]))
        for i in range(want.rows)
    ]


class _Reader:
    """The members of a shard's archive, each read once, only as expected."""

    def __init__(self, z: zipfile.ZipFile):
        self.z = z
        self.members: dict[str, zipfile.ZipInfo] = {}
        for info in z.infolist():
            if info.filename in self.members:
                raise ShardError(f"it holds {info.filename[:80]!r} twice")
            if info.compress_type != zipfile.ZIP_STORED:
                raise ShardError(f"its {info.filename[:80]!r} is compressed (a shard's members are stored)")
            self.members[info.filename] = info
        self.read: set[str] = set()
        text = self._bytes(_VALUES, 1 << 20)
        try:
            self.values = json.loads(text)
        except (ValueError, RecursionError):
            raise ShardError(f"its {_VALUES} is not JSON") from None
        if not isinstance(self.values, dict):
            raise ShardError(f"its {_VALUES} is not a JSON object")
        self.used: set[str] = set()

    def _bytes(self, name: str, most: int) -> bytes:
        info = self.members.get(name)
        if info is None:
            raise ShardError(f"it has no {name[:80]!r}")
        if info.file_size > most:
            raise ShardError(f"its {name[:80]!r} is {info.file_size} bytes, more than its {most} at most")
        self.read.add(name)
        with self.z.open(info) as f:
            return f.read(most)

    def _value(self, key: str):
        if key not in self.values:
            raise ShardError(f"it has no value {key}")
        self.used.add(key)
        return self.values[key]

    def integer(self, key: str, lo: int, hi: int) -> int:
        v = self._value(key)
        if type(v) is not int or not lo <= v <= hi:
            raise ShardError(f"its {key} = {str(v)[:40]} is not an integer in {lo} .. {hi}")
        return v

    def number(self, key: str, finite: bool = False) -> float:
        v = self._value(key)
        if type(v) not in (int, float) or (finite and not (math.isfinite(v) and v >= 0)):
            raise ShardError(f"its {key} = {str(v)[:40]} is not a " + ("time in seconds" if finite else "number"))
        return float(v)

    def text(self, key: str, most: int) -> str:
        v = self._value(key)
        if type(v) is not str or len(v) > most or not v.isprintable():
            raise ShardError(f"its {key} is not a printable string of at most {most} characters")
        return v

    def array(self, key: str, dtype, dims: tuple) -> np.ndarray:
        """Array `key`: its .npy header read first, its dtype exactly `dtype` and each axis within `dims`
        ((least, most) lengths), its data read only then."""
        name = key + ".npy"
        info = self.members.get(name)
        if info is None:
            raise ShardError(f"it has no array {key}")
        self.read.add(name)
        dtype = np.dtype(dtype)
        with self.z.open(info) as f:
            try:
                if np.lib.format.read_magic(f) != (1, 0):
                    raise ValueError("not a version 1.0 .npy header")
                shape, fortran, got = np.lib.format.read_array_header_1_0(f)
            except Exception as e:  # whatever the header holds, it is only parsed as a literal
                raise ShardError(f"{key}: not a .npy array ({str(e)[:120]})") from None
            if got != dtype or got.hasobject or got.fields is not None or fortran:
                raise ShardError(f"{key}: dtype {str(got)[:80]}, not {dtype} (or not in C order)")
            if len(shape) != len(dims) or any(not lo <= d <= hi for d, (lo, hi) in zip(shape, dims)):
                want = " x ".join(f"{lo}" if lo == hi else f"{lo}..{hi}" for lo, hi in dims)
                raise ShardError(f"{key}: shape {shape}, not {want or 'a scalar'}")
            n = math.prod(shape) * dtype.itemsize
            if info.file_size - f.tell() != n:
                raise ShardError(f"{key}: {info.file_size - f.tell()} bytes of data for {n}")
            data = f.read(n)
        if len(data) != n:
            raise ShardError(f"{key}: truncated")
        return np.frombuffer(data, dtype=dtype).reshape(shape).copy()

    def all_read(self) -> None:
        extra = sorted(set(self.members) - self.read) + sorted(set(self.values) - self.used)
        if extra:
            raise ShardError(f"it holds {', '.join(x[:60] for x in extra[:3])}, which no shard of this run has")
