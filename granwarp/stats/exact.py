"""Exact sums of float64 arrays, so that an ensemble's result does not depend on how it was split.

Floating-point addition is not associative: summing the same piles in batches of 3 or of 7, on one
worker or four, or in Ray shards merged in another order, changes the last bits of a mean and (through
the cancellation in s2/n - mean^2) many more of a standard error. `ExactSum` keeps every element's sum
exactly, as an integer multiple of 2^(32 base) split into 32-bit limbs held in int64 (a Kulisch-style
long accumulator), so additions commute and associate, and a value is rounded once, correctly, when it
is read. Moments (moments.py) are built on it: means and variances are computed from the exact
sums, the variance as (n S2 - S1^2) / n^2 in exact integers, so there is no cancellation either.

Cost: one pass of a Warp CPU kernel (kernels/exact.py) cuts each float64 value into at most three
32-bit pieces and adds them to int64 limbs; only the limbs a run's values need are stored, and carries
are propagated after every addition.
"""

from __future__ import annotations

import contextlib
import threading

import numpy as np
import warp as wp

from ..core.runtime import init_warp
from ..kernels import exact as K
from ..kernels.exact import HALF_SCALES

_B = 32  # bits per limb
_CALL = 1 << 20  # piles per launch: pieces are below 2^32, so a limb stays below 2^52 + 2^32
MAX_LIMBS = 2 * K.K_SPAN + 8  # float64's span (K_SPAN limbs each side of 1) and the carries' margin


_where = threading.local()


@contextlib.contextmanager
def exact_device(device: str):
    """Run the cutting kernels of this thread's ExactSum additions on `device` ("cpu", or "cuda:0" for a
    GPU run, whose outputs are large: a GPU adds them in milliseconds; integer atomics commute, so the
    sums are the same bits on either)."""
    old = getattr(_where, "device", "cpu")
    _where.device = device
    try:
        yield
    finally:
        _where.device = old


class ExactSum:
    """Exact element-wise sums of float64 (and integer) arrays of one shape.

    add(x): x of shape (k, *shape), adds the k rows; add_one(x): x of `shape`. merged(other) is exact
    too. value() is the correctly rounded float64 sum; exact() gives it as Python integers and the
    power of two they are in units of. Non-finite values are summed apart (inf + -inf = nan as usual);
    any of them makes the element's value non-finite, whatever the order.
    """

    __slots__ = ("shape", "base", "limbs", "ints", "special")

    def __init__(self, shape):
        self.shape = tuple(int(s) for s in np.atleast_1d(np.asarray(shape, dtype=np.int64)))
        self.base = 0  # limb j holds multiples of 2^(32 (base + j))
        self.limbs = np.zeros((*self.shape, 0), dtype=np.int64)
        self.ints = np.zeros(self.shape, dtype=np.int64)  # integer-valued additions, kept apart (fast)
        self.special = np.zeros(self.shape)  # sum of the non-finite values

    # ---- adding ----------------------------------------------------------------------------------

    def add(self, x) -> None:
        x = np.asarray(x)
        if x.shape[1:] != self.shape:
            raise ValueError(f"ExactSum of shape {self.shape} cannot add rows of shape {x.shape[1:]}")
        if x.shape[0] == 0:
            return
        if np.issubdtype(x.dtype, np.integer) or x.dtype == np.bool_:
            self.ints += x.sum(axis=0, dtype=np.int64)
            return
        x = x.astype(np.float64, copy=False)
        for i in range(0, x.shape[0], _CALL):
            self._add_floats(x[i : i + _CALL])

    def add_products(self, x, ii, jj) -> None:
        """Add exact products of components: x of shape (k, *lead, d); element (..., q) of these sums
        gets x[..., ii[q]] * x[..., jj[q]] of each row, added exactly as hi + lo, hi the rounded
        product and lo its rounding error (TwoProduct; exact while no product overflows or falls below
        2^-969). The sums' shape is (*lead, len(ii)), or lead when len(ii) == 1."""
        x = np.asarray(x)
        ii = np.asarray(ii, dtype=np.int32)
        jj = np.asarray(jj, dtype=np.int32)
        if int(np.prod(x.shape[1:-1], dtype=np.int64)) * len(ii) != int(np.prod(self.shape, dtype=np.int64)):
            raise ValueError(f"ExactSum of shape {self.shape} cannot take products of rows {x.shape[1:]}")
        if x.shape[0] == 0:
            return
        if np.issubdtype(x.dtype, np.integer):
            x = x.astype(np.int64)
            self.ints += (x[..., ii] * x[..., jj]).sum(axis=0).reshape(self.shape)
            return
        x = x.astype(np.float64, copy=False)
        for i in range(0, x.shape[0], _CALL // 2):
            part = x[i : i + _CALL // 2]
            self._launch(np.ascontiguousarray(part.reshape(part.shape[0], -1, part.shape[-1])), ii, jj)

    def add_one(self, x) -> None:
        self.add(np.asarray(x)[None])

    def _add_floats(self, x: np.ndarray) -> None:
        self._launch(np.ascontiguousarray(x.reshape(x.shape[0], -1)))

    def _launch(self, flat: np.ndarray, ii=None, jj=None) -> None:
        """Cut flat (k, E) values, or the products of flat (k, E, d)'s components ii, jj, into limbs."""
        init_warp()
        cpu = getattr(_where, "device", "cpu")
        n_el = int(np.prod(self.shape, dtype=np.int64))
        if flat.size == 0 or n_el == 0:
            return
        xa = (
            wp.array(flat, dtype=wp.float64, device=cpu, copy=False)
            if cpu == "cpu"
            else wp.array(flat, dtype=wp.float64, device=cpu)
        )
        kr = wp.array(np.array([2**30, -(2**30)], dtype=np.int32), dtype=wp.int32, device=cpu)
        if ii is None:
            wp.launch(K.limb_range, dim=flat.shape, inputs=[xa, kr], device=cpu)
        else:
            ia = wp.array(ii, dtype=wp.int32, device=cpu)
            ja = wp.array(jj, dtype=wp.int32, device=cpu)
            dims = (flat.shape[0], flat.shape[1], len(ii))
            wp.launch(K.product_range, dim=dims, inputs=[xa, ia, ja, kr], device=cpu)
        lo, hi = (int(v) for v in kr.numpy())
        if lo <= hi:
            self._reserve(lo, hi)
        nl = self.limbs.shape[-1]
        limbs = np.ascontiguousarray(self.limbs.reshape(n_el, nl))
        special = np.ascontiguousarray(self.special.reshape(n_el))
        on_cpu = cpu == "cpu"
        if nl:
            la = (
                wp.array(limbs, dtype=wp.int64, device=cpu, copy=False)
                if on_cpu
                else wp.array(limbs, dtype=wp.int64, device=cpu)
            )
        else:
            la = wp.zeros((n_el, 1), dtype=wp.int64, device=cpu)
        sa = (
            wp.array(special, dtype=wp.float64, device=cpu, copy=False)
            if on_cpu
            else wp.array(special, dtype=wp.float64, device=cpu)
        )
        half = _half_scales(cpu)
        if ii is None:
            wp.launch(K.add_limbs, dim=flat.shape, inputs=[xa, half, self.base, la, sa], device=cpu)
        else:
            wp.launch(K.add_products, dim=dims, inputs=[xa, ia, ja, half, self.base, la, sa], device=cpu)
        if not on_cpu:
            if nl:
                limbs = la.numpy()
            special = sa.numpy()
        if nl:
            self.limbs = limbs.reshape(self.limbs.shape)
            self._normalise()
        self.special = special.reshape(self.shape)

    def _reserve(self, lo: int, hi: int) -> None:
        """Make limbs lo .. hi (absolute) exist, plus two on top for carries."""
        nl = self.limbs.shape[-1]
        if nl == 0:
            self.base = lo
            self.limbs = np.zeros((*self.shape, hi - lo + 3), dtype=np.int64)
            return
        before = max(0, self.base - lo)
        after = max(0, hi + 3 - (self.base + nl))
        if before or after:
            pad = [(0, 0)] * len(self.shape) + [(before, after)]
            self.limbs = np.pad(self.limbs, pad)
            self.base -= before

    def _normalise(self) -> None:
        L = self.limbs
        for j in range(L.shape[-1] - 1):
            c = L[..., j] >> _B
            L[..., j] -= c << _B
            L[..., j + 1] += c

    # ---- combining and reshaping -----------------------------------------------------------------

    def copy(self) -> ExactSum:
        c = ExactSum(self.shape)
        c.base, c.limbs, c.ints = self.base, self.limbs.copy(), self.ints.copy()
        c.special = self.special.copy()
        return c

    def merged(self, other: ExactSum) -> ExactSum:
        if other.shape != self.shape:
            raise ValueError(f"cannot merge ExactSum of shape {other.shape} into {self.shape}")
        m = self.copy()
        m.iadd(other)
        return m

    def iadd(self, other: ExactSum, index: tuple = ()) -> None:
        """Add another sum into these, or into self[index] (basic slices of the leading axes)."""
        self.ints[index] += other.ints
        self.special[index] += other.special
        n = other.limbs.shape[-1]
        if n:
            self._reserve(other.base, other.base + n - 3)
            j0 = other.base - self.base
            self.limbs[(*index, Ellipsis, slice(j0, j0 + n))] += other.limbs
            self._normalise()

    def pad(self, axis: int, before: int, after: int) -> None:
        """Grow the element array along `axis` with zero sums (an accumulator whose span widens)."""
        if not (before or after):
            return
        pad = [(0, 0)] * len(self.shape)
        pad[axis] = (before, after)
        self.ints = np.pad(self.ints, pad)
        self.special = np.pad(self.special, pad)
        self.limbs = np.pad(self.limbs, pad + [(0, 0)])
        self.shape = self.ints.shape

    # ---- as plain arrays (a checkpoint's shard holds them: engine/shard_data.py) -------------------

    def parts(self) -> dict:
        """Its state as plain values: base (int) and the int64 limbs, int64 ints and float64 special."""
        return {"base": int(self.base), "limbs": self.limbs, "ints": self.ints, "special": self.special}

    @classmethod
    def from_parts(cls, base: int, limbs: np.ndarray, ints: np.ndarray, special: np.ndarray) -> ExactSum:
        """The sum that parts() gave, after checking that it is one: shapes that agree, limbs within
        float64's span (K_SPAN) and carried (every limb but the top one in 0 .. 2^32 - 1). A ValueError
        says what is wrong."""
        if not (limbs.dtype == ints.dtype == np.int64 and special.dtype == np.float64):
            raise ValueError("its sums are not int64 limbs, int64 integers and float64 values")
        if limbs.shape[:-1] != ints.shape or special.shape != ints.shape or limbs.ndim != ints.ndim + 1:
            raise ValueError(f"its limbs {limbs.shape}, integers {ints.shape} and values {special.shape} disagree")
        nl = limbs.shape[-1]
        if nl > MAX_LIMBS or not -2 * K.K_SPAN <= base <= 2 * K.K_SPAN - nl:
            raise ValueError(f"{nl} limbs from limb {base}, beyond float64's span")
        if nl > 1 and (limbs[..., :-1].min(initial=0) < 0 or limbs[..., :-1].max(initial=0) >> _B):
            raise ValueError("its limbs are not carried (a limb below the top one outside 0 .. 2^32 - 1)")
        if nl and np.abs(limbs[..., -1]).max(initial=0) >> 60:
            raise ValueError("its top limb is beyond what any sum of float64 values reaches")
        s = cls(ints.shape)
        s.base, s.limbs, s.ints, s.special = int(base), limbs, ints, special
        return s

    # ---- reading ---------------------------------------------------------------------------------

    def exact(self) -> tuple[np.ndarray, int]:
        """(I, s): the sums are I * 2^s exactly, I an object array of Python ints (non-finite ignored)."""
        nl = self.limbs.shape[-1]
        s = _B * self.base if nl else 0
        if nl == 0:
            acc = self.ints.astype(object)
        else:
            acc = np.zeros(self.shape, dtype=object)
            for j in reversed(range(nl)):
                acc = (acc << _B) + self.limbs[..., j].astype(object)
            ints = self.ints.astype(object)
            acc = acc + (ints << -s) if s <= 0 else (acc << s) + ints
            if s > 0:
                s = 0
        return acc, min(s, 0)

    def value(self) -> np.ndarray:
        """The sums, each rounded once to float64 (round half to even)."""
        I, s = self.exact()
        out = _to_float(I, s)
        return np.where(self.special != 0.0, out + self.special, out) if np.any(self.special) else out


def row_sums(x: np.ndarray) -> np.ndarray:
    """The sum along each row of a 2D array, exactly rounded: the same whatever zeros surround it."""
    s = ExactSum(x.shape[0])
    s.add(x.T)
    return s.value()


def _to_float(I: np.ndarray, s: int, den=1) -> np.ndarray:
    """I * 2^s / den rounded once to float64 (I an object array of ints; den a positive int, or an
    array of them of I's shape)."""
    if s > 0:
        I, s = I * (1 << s), 0
    f = np.frompyfunc(lambda a, d: a / (int(d) << -s), 2, 1)  # int / int is correctly rounded in Python
    return np.asarray(f(I, np.asarray(den, dtype=object)), dtype=np.float64).reshape(np.shape(I))


def exact_mean(S: ExactSum, n) -> np.ndarray:
    """S / n, rounded once (n an int, or per-element counts; 0 counts give NaN)."""
    I, s = S.exact()
    n = np.asarray(n, dtype=np.int64)
    out = _to_float(I, s, np.maximum(n, 1))
    out = np.where(n > 0, out, np.nan) if np.any(n <= 0) else out
    return np.where(S.special != 0.0, S.special, out) if np.any(S.special) else out


def cov_of_means(A: np.ndarray, sa: int, B: np.ndarray, sb: int, C: np.ndarray, sc: int, n) -> np.ndarray:
    """(n S_ab - S_a S_b) / (n^2 (n - 1)) from exact sums S_a = A 2^sa, S_b = B 2^sb, S_ab = C 2^sc over n
    samples (an int or per-element counts): the covariance of the two means, computed exactly and
    rounded once; NaN where n < 2."""
    n = np.asarray(n, dtype=np.int64)
    t = min(sc, sa + sb)
    num = (C * n.astype(object)) * (1 << (sc - t)) - (A * B) * (1 << (sa + sb - t))
    nn = np.maximum(n, 2).astype(object)
    out = _to_float(num, t, nn * nn * (nn - 1))
    return np.where(n >= 2, out, np.nan) if np.any(n < 2) else out


_HALF: dict = {}


def _half_scales(device: str = "cpu"):
    if device not in _HALF:
        _HALF[device] = wp.array(np.array(HALF_SCALES), dtype=wp.float64, device=device)
    return _HALF[device]
