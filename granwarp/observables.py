"""Ensemble observables of SPEC section 5, as mergeable accumulators.

Each accumulator keeps sums over piles (counts, sums, sums of squares), never the piles themselves,
so batches, shards and workers combine by `merge` and the result does not depend on how the piles
were split. `variables()` gives what goes into the HDF5 summary: name -> Var(dims, data, attrs).

Standard errors are those of a mean over independent piles, sqrt(var / (n - 1)) with var the
population variance; derived quantities (lambda, alpha) get theirs by the delta method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .exact import ExactSum, cov_of_means, exact_mean


@dataclass
class Var:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)


# granwarp's own scales are not units UDUNITS knows ("W" would read as watts, "grain diameter" and
# "sites" not at all): CF gets "1" (a number in granwarp's scale), the scale goes to `granwarp_unit`
# and into the long name
_CF_UNITS = {"1", "s", "degree", "rad"}


def _attrs(units: str, long_name: str, **more) -> dict:
    if units in _CF_UNITS:
        return {"units": units, "long_name": long_name, **more}
    return {"units": "1", "granwarp_unit": units, "long_name": f"{long_name} [in units of {units}]", **more}


@dataclass
class Moments:
    """Count, sum and sum of squares of a per-pile quantity (any shape), over piles, summed exactly
    (exact.ExactSum): the same bits whatever the batches, workers or shards, and variances without
    cancellation."""

    n: int
    S1: ExactSum
    S2: ExactSum

    @classmethod
    def zeros(cls, shape) -> "Moments":
        return cls(0, ExactSum(shape), ExactSum(shape))

    def add(self, samples: np.ndarray) -> None:
        """samples: (piles, *shape)."""
        x = np.asarray(samples)
        if not (np.issubdtype(x.dtype, np.integer) or x.dtype == np.bool_):
            x = x.astype(np.float64, copy=False)
        else:
            x = x.astype(np.int64, copy=False)
        self.n += x.shape[0]
        self.S1.add(x)
        self.S2.add_products(x[..., None], [0], [0])

    def merged(self, other: "Moments") -> "Moments":
        return Moments(self.n + other.n, self.S1.merged(other.S1), self.S2.merged(other.S2))

    def pad(self, axis: int, before: int, after: int) -> None:
        self.S1.pad(axis, before, after)
        self.S2.pad(axis, before, after)

    @property
    def shape(self) -> tuple:
        return self.S1.shape

    @property
    def s1(self) -> np.ndarray:
        return self.S1.value()

    def mean(self) -> np.ndarray:
        return exact_mean(self.S1, self.n)

    def stderr(self) -> np.ndarray:
        """sqrt(var / (n - 1)), var the population variance (NaN with fewer than 2 piles)."""
        A, sa = self.S1.exact()
        C, sc = self.S2.exact()
        v = cov_of_means(A, sa, A, sa, C, sc, self.n)
        bad = (self.S1.special != 0) | (self.S2.special != 0)
        return np.where(bad, np.nan, np.sqrt(np.maximum(v, 0.0)))


def _pad(a: np.ndarray, before: int, after: int) -> np.ndarray:
    return np.pad(a, (before, after)) if before or after else a


class WidthStats:
    """w(r), lambda(r) = (r + 1) / <w(r)> and the angle of repose tan(alpha) = lambda(M-1) tan(theta_mean)."""

    name = "widths"

    def __init__(self, rows: int, theta_mean: float):
        self.theta_mean = theta_mean
        self.w = Moments.zeros(rows)

    def add(self, out) -> None:
        self.w.add(out.widths)

    def merge(self, other: "WidthStats") -> "WidthStats":
        m = WidthStats(self.w.shape[0], self.theta_mean)
        m.w = self.w.merged(other.w)
        return m

    def lambda_row(self) -> tuple[np.ndarray, np.ndarray]:
        r1 = np.arange(1, self.w.shape[0] + 1)
        mean, se = self.w.mean(), self.w.stderr()
        lam = r1 / mean
        return lam, lam * se / mean

    @property
    def lambda_(self) -> tuple[float, float]:
        lam, se = self.lambda_row()
        return float(lam[-1]), float(se[-1])

    @property
    def alpha_deg(self) -> tuple[float, float]:
        lam, se = self.lambda_
        t = math.tan(self.theta_mean)
        alpha = math.atan(lam * t)
        return math.degrees(alpha), math.degrees(t * se / (1 + (lam * t) ** 2))

    def variables(self) -> dict[str, Var]:
        lam_r, lam_r_se = self.lambda_row()
        lam, lam_se = self.lambda_
        alpha, alpha_se = self.alpha_deg
        return {
            "width_mean": Var(("row",), self.w.mean(), _attrs("sites", "mean number of sites in row r, <w(r)>")),
            "width_se": Var(("row",), self.w.stderr(), _attrs("sites", "standard error of <w(r)>")),
            "lambda_row": Var(("row",), lam_r, _attrs("1", "lambda(r) = (r + 1) / <w(r)>")),
            "lambda_row_se": Var(("row",), lam_r_se, _attrs("1", "standard error of lambda(r), delta method")),
            "lambda": Var((), np.float64(lam), _attrs("1", "lambda = M / <w(M - 1)> at the bottom row")),
            "lambda_se": Var((), np.float64(lam_se), _attrs("1", "standard error of lambda, delta method")),
            "alpha_deg": Var((), np.float64(alpha), _attrs(
                "degree", "angle of repose, tan(alpha) = lambda tan(theta_mean)")),
            "alpha_deg_se": Var((), np.float64(alpha_se), _attrs("degree", "standard error of alpha_deg")),
        }


class FloorStats:
    """Bottom-row floor forces by position x = k / 2: f_x = F_x, f_y = -F_y (= V), and V of present grains.

    f_x and f_y are means over piles with an absent site counting as zero force; V is the mean load of
    the grains present at x (its count gives the occupancy). Bins are the bottom row's sites.
    """

    name = "floor"

    def __init__(self, rows: int, weight: float, top_load: float = 0.0):
        self.parity = (rows - 1) % 2
        self.weight = weight               # W of every grain (0 without the weight effect)
        self.top_load = top_load           # total load put on the top row (layer)
        self.k_lo = 0                      # k of bin 0; bins step by 2 in k
        self.n_piles = 0
        self.fx = Moments.zeros(0)
        self.fy = Moments.zeros(0)
        self.v_count = np.zeros(0, dtype=np.int64)   # grains present at x; fy's sums are those of their V
        self.balance_max = 0.0             # largest |floor force sum - (0, -N W)| / (N W) over piles

    @property
    def nbins(self) -> int:
        return len(self.v_count)

    def _grow(self, k_lo: int, k_hi: int) -> None:
        if self.nbins == 0:
            self.k_lo = k_lo
            before, after = 0, (k_hi - k_lo) // 2 + 1
        else:
            cur_hi = self.k_lo + 2 * (self.nbins - 1)
            before = max(0, (self.k_lo - k_lo) // 2)
            after = max(0, (k_hi - cur_hi) // 2)
            self.k_lo -= 2 * before
        self.v_count = _pad(self.v_count, before, after)
        for mom in (self.fx, self.fy):
            mom.pad(0, before, after)

    def add(self, out) -> None:
        P, cap = out.floor_v.shape
        row = len(out.widths[0]) - 1
        slots = np.arange(cap)
        present = (slots[None, :] >= out.bottom_s0[:, None]) & (slots[None, :] < (out.bottom_s0 + out.bottom_n)[:, None])
        k_all = out.slot_k(slots, row)
        used = present.any(axis=0)
        k_lo, k_hi = int(k_all[used].min()), int(k_all[used].max())
        self._grow(k_lo, k_hi)
        sel = slice(int(np.flatnonzero(used)[0]), int(np.flatnonzero(used)[-1]) + 1)
        i0 = (k_lo - self.k_lo) // 2
        idx = (slice(i0, i0 + sel.stop - sel.start),)
        fx = np.where(present, out.floor_fx, 0.0)[:, sel]
        v = np.where(present, out.floor_v, 0.0)[:, sel]
        self.n_piles += P
        for mom, x in ((self.fx, fx), (self.fy, v)):
            part = Moments.zeros(x.shape[1])
            part.add(x)
            mom.n += P
            mom.S1.iadd(part.S1, idx)
            mom.S2.iadd(part.S2, idx)
        self.v_count[idx] += present[:, sel].sum(axis=0)
        # whole-pile balance: the floor carries the weight of every grain, and no net x force
        total = out.widths.sum(axis=1) * self.weight + self.top_load
        # each pile's sums in slot order (cumsum is sequential): the zeros around a pile, which depend on
        # the batch's slot range, do not change them
        err = np.hypot(np.cumsum(fx, axis=1)[:, -1], np.cumsum(v, axis=1)[:, -1] - total) / total
        self.balance_max = max(self.balance_max, float(err.max()))

    def merge(self, other: "FloorStats") -> "FloorStats":
        m = FloorStats(1 + self.parity, self.weight, self.top_load)
        for src in (self, other):
            if src.nbins == 0:
                continue
            m._grow(src.k_lo, src.k_lo + 2 * (src.nbins - 1))
            i0 = (src.k_lo - m.k_lo) // 2
            idx = (slice(i0, i0 + src.nbins),)
            for mine, theirs in ((m.fx, src.fx), (m.fy, src.fy)):
                mine.S1.iadd(theirs.S1, idx)
                mine.S2.iadd(theirs.S2, idx)
            m.v_count[idx] += src.v_count
        m.n_piles = self.n_piles + other.n_piles
        m.fx.n = m.fy.n = m.n_piles
        m.balance_max = max(self.balance_max, other.balance_max)
        return m

    @property
    def x(self) -> np.ndarray:
        return (self.k_lo + 2 * np.arange(self.nbins)) / 2.0

    def v_mean(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean V of the grains present at x and its standard error, over the grains present."""
        # absent grains count as zero in fy, so fy's sums are the sums over the grains present
        A, sa = self.fy.S1.exact()
        C, sc = self.fy.S2.exact()
        mean = exact_mean(self.fy.S1, self.v_count)
        se = np.sqrt(np.maximum(cov_of_means(A, sa, A, sa, C, sc, self.v_count), 0.0))
        return mean, se

    def variables(self) -> dict[str, Var]:
        v, v_se = self.v_mean()
        W = "W"
        return {
            "floor_fx": Var(("x",), self.fx.mean(), _attrs(W, "floor force f_x = F_x of the bottom row")),
            "floor_fx_se": Var(("x",), self.fx.stderr(), _attrs(W, "standard error of floor_fx")),
            "floor_fy": Var(("x",), self.fy.mean(), _attrs(W, "floor force f_y = -F_y of the bottom row")),
            "floor_fy_se": Var(("x",), self.fy.stderr(), _attrs(W, "standard error of floor_fy")),
            "floor_v": Var(("x",), v, _attrs(W, "mean vertical load V of bottom-row grains present at x")),
            "floor_v_se": Var(("x",), v_se, _attrs(W, "standard error of floor_v")),
            "floor_occupancy": Var(("x",), self.v_count / max(self.n_piles, 1),
                                   _attrs("1", "fraction of piles with a bottom-row grain at x")),
            "floor_balance_max": Var((), np.float64(self.balance_max), _attrs(
                "1", "largest |sum of floor forces - (0, -N W)| / (N W) over piles")),
        }


class DiagnosticStats:
    """Fraction of sites that roll per row, fixpoint sweep pairs per row, largest residual."""

    name = "diagnostics"

    def __init__(self, rows: int):
        self.rolled = np.zeros(rows)
        self.sites = np.zeros(rows)
        self.iters = Moments.zeros(rows)
        self.iters_max = np.zeros(rows, dtype=np.int64)
        self.residual_max = 0.0
        self.site_balance_max = 0.0

    def add(self, out) -> None:
        self.site_balance_max = max(self.site_balance_max, float(out.site_balance.max()))
        self.rolled += out.rolled.sum(axis=0)
        self.sites += out.widths.sum(axis=0)
        self.iters.add(out.iterations)
        self.iters_max = np.maximum(self.iters_max, out.iterations.max(axis=0))
        self.residual_max = max(self.residual_max, float(out.res_max.max()))

    def merge(self, other: "DiagnosticStats") -> "DiagnosticStats":
        m = DiagnosticStats(len(self.rolled))
        m.rolled = self.rolled + other.rolled
        m.sites = self.sites + other.sites
        m.iters = self.iters.merged(other.iters)
        m.iters_max = np.maximum(self.iters_max, other.iters_max)
        m.residual_max = max(self.residual_max, other.residual_max)
        m.site_balance_max = max(self.site_balance_max, other.site_balance_max)
        return m

    def variables(self) -> dict[str, Var]:
        return {
            "rolling_fraction": Var(("row",), self.rolled / np.maximum(self.sites, 1), _attrs(
                "1", "fraction of sites in row r that roll (R > 0 or L > 0)")),
            "iterations_mean": Var(("row",), self.iters.mean(), _attrs(
                "1", "mean rollover fixpoint sweep pairs in row r")),
            "iterations_max": Var(("row",), self.iters_max, _attrs("1", "most fixpoint sweep pairs in row r")),
            "residual_max": Var((), np.float64(self.residual_max), _attrs(
                "1", "largest fixpoint residual relative to its row's largest V")),
            "site_balance_max": Var((), np.float64(self.site_balance_max), _attrs(
                "1", "largest force-balance error of a site (its bonds against its load), relative to its "
                     "row's largest V, in the run's precision")),
        }


# ---- vector moments and the delta method ---------------------------------------------------------

class VectorMoments:
    """Per-pile vector samples at many positions: count, sums (..., d) and sums of the products of
    components (i <= j), summed exactly (exact.ExactSum).

    Enough for the mean of each component, their covariance, and so the standard error of any smooth
    function of the means by the delta method.
    """

    def __init__(self, n: int, S1: ExactSum, S2: ExactSum, d: int):
        self.n, self.S1, self.S2, self.d = n, S1, S2, d

    @classmethod
    def zeros(cls, shape, d) -> "VectorMoments":
        shape = tuple(np.atleast_1d(np.asarray(shape, dtype=np.int64)).tolist())
        return cls(0, ExactSum((*shape, d)), ExactSum((*shape, d * (d + 1) // 2)), d)

    @property
    def shape(self) -> tuple:
        return self.S1.shape[:-1]

    def _pairs(self):
        return np.triu_indices(self.d)

    def add(self, samples: np.ndarray) -> None:
        """samples: (piles, *shape, d)."""
        x = np.asarray(samples, dtype=np.float64)
        i, j = self._pairs()
        self.n += x.shape[0]
        self.S1.add(x)
        self.S2.add_products(x, i, j)

    def merged(self, other: "VectorMoments") -> "VectorMoments":
        return VectorMoments(self.n + other.n, self.S1.merged(other.S1), self.S2.merged(other.S2), self.d)

    def iadd(self, other: "VectorMoments", index: tuple = ()) -> None:
        """Add another's sums into these, or into self[index] (slices of the leading axes); n is the caller's."""
        self.S1.iadd(other.S1, index)
        self.S2.iadd(other.S2, index)

    def pad(self, axis: int, before: int, after: int) -> None:
        self.S1.pad(axis, before, after)
        self.S2.pad(axis, before, after)

    def mean(self) -> np.ndarray:
        return exact_mean(self.S1, self.n)

    def cov_of_mean(self) -> np.ndarray:
        """Covariance matrix of the mean vector, (..., d, d); NaN with fewer than 2 piles."""
        A, sa = self.S1.exact()
        C, sc = self.S2.exact()
        cov = np.full((*self.shape, self.d, self.d), np.nan)
        if self.n < 2:
            return cov
        bad = np.any(self.S1.special != 0, axis=-1) | np.any(self.S2.special != 0, axis=-1)
        for q, (i, j) in enumerate(zip(*self._pairs())):
            c = cov_of_means(A[..., i], sa, A[..., j], sa, C[..., q], sc, self.n)
            cov[..., i, j] = cov[..., j, i] = np.where(bad, np.nan, c)
        return cov


def delta_method(g, mean: np.ndarray, cov: np.ndarray, eps: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """g(mean) and its standard error sqrt(J C J^T), J the gradient of g by central differences.

    g maps (..., d) -> (...); mean (..., d); cov (..., d, d).
    """
    value = g(mean)
    d = mean.shape[-1]
    grads = []
    for i in range(d):
        h = eps * np.maximum(np.abs(mean[..., i]), 1e-300)
        up, dn = mean.copy(), mean.copy()
        up[..., i] += h
        dn[..., i] -= h
        grads.append((g(up) - g(dn)) / (2 * h))
    J = np.stack(grads, axis=-1)
    var = np.einsum("...i,...ij,...j->...", J, cov, J)
    return value, np.sqrt(np.maximum(var, 0.0))


def stress_ratio(m: np.ndarray) -> np.ndarray:
    return m[..., 0] / m[..., 1]


def mohr_coulomb(m: np.ndarray) -> np.ndarray:
    """((s_xx - s_yy)^2 + 4 s_xy^2) / (s_xx + s_yy)^2: 1 for stress along one direction, sin^2(alpha) at MC yield."""
    a, b, c = m[..., 0], m[..., 1], m[..., 2]
    return ((a - b) ** 2 + 4 * c * c) / (a + b) ** 2


class StressStats:
    """Coarse-grained stress over windows of n sites at each measured depth (SPEC section 5).

    Window w holds the sites with x in [(w - 1/2) n, (w + 1/2) n); absent sites count as empty space.
    sigma_xx/sigma_yy and the Mohr-Coulomb ratio come from the ensemble-mean stresses, with standard
    errors by the delta method over piles.
    """

    name = "stress"

    def __init__(self, depths, window: int):
        self.depths = tuple(depths)
        self.window = window
        self.w_lo = 0
        self.m = VectorMoments.zeros((len(self.depths), 0), 3)

    def _grow(self, lo: int, hi: int) -> None:
        nw = self.m.shape[1]
        if nw == 0:
            self.w_lo, before, after = lo, 0, hi - lo + 1
        else:
            before = max(0, self.w_lo - lo)
            after = max(0, hi - (self.w_lo + nw - 1))
            self.w_lo -= before
        self.m.pad(1, before, after)

    def _add_block(self, w_first: int, part: VectorMoments) -> None:
        nw = part.shape[1]
        self._grow(w_first, w_first + nw - 1)
        i0 = w_first - self.w_lo
        self.m.iadd(part, (slice(None), slice(i0, i0 + nw)))
        self.m.n += part.n

    def add(self, out) -> None:
        x = out.stress
        used = np.flatnonzero(np.any(x != 0, axis=(0, 1, 3)))
        sel = x[:, :, used[0]:used[-1] + 1] if len(used) else x[:, :, :1]
        first = (int(used[0]) if len(used) else 0) - out.w0
        vm = VectorMoments.zeros(sel.shape[1:3], 3)
        vm.add(sel)
        self._add_block(first, vm)

    def merge(self, other: "StressStats") -> "StressStats":
        m = StressStats(self.depths, self.window)
        for src in (self, other):
            if src.m.shape[1]:
                m._add_block(src.w_lo, src.m)
        return m

    @property
    def x(self) -> np.ndarray:
        return (self.w_lo + np.arange(self.m.shape[1])) * float(self.window)

    def ratio(self) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(divide="ignore", invalid="ignore"):
            return delta_method(stress_ratio, self.m.mean(), self.m.cov_of_mean())

    def mc(self) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(divide="ignore", invalid="ignore"):
            return delta_method(mohr_coulomb, self.m.mean(), self.m.cov_of_mean())

    def variables(self) -> dict[str, Var]:
        mean = self.m.mean()
        cov = self.m.cov_of_mean()
        se = np.sqrt(np.maximum(np.diagonal(cov, axis1=-2, axis2=-1), 0.0)) if self.m.n >= 2 else np.full(mean.shape, np.nan)
        # ratios of near-empty edge windows are noise: report them where sigma_yy is above 2% of its peak
        occupied = mean[..., 1] > 0.02 * np.max(mean[..., 1], axis=-1, keepdims=True, initial=0.0)
        ratio, ratio_se = self.ratio()
        mc, mc_se = self.mc()
        out = {}
        names = {0: ("sigma_xx", "xx"), 1: ("sigma_yy", "yy"), 2: ("sigma_xy", "xy (y up)")}
        for i, (name, comp) in names.items():
            out[name] = Var(("depth", "window"), mean[..., i], _attrs(
                "W per grain", f"coarse-grained stress sigma_{comp} over windows of {self.window} sites"))
            out[name + "_se"] = Var(("depth", "window"), se[..., i], _attrs("W per grain", f"standard error of {name}"))
        out["stress_ratio"] = Var(("depth", "window"), np.where(occupied, ratio, np.nan), _attrs(
            "1", "sigma_xx / sigma_yy of the ensemble-mean stresses"))
        out["stress_ratio_se"] = Var(("depth", "window"), np.where(occupied, ratio_se, np.nan), _attrs(
            "1", "standard error of stress_ratio, delta method over piles"))
        out["mc_ratio"] = Var(("depth", "window"), np.where(occupied, mc, np.nan), _attrs(
            "1", "Mohr-Coulomb ratio ((s_xx - s_yy)^2 + 4 s_xy^2) / (s_xx + s_yy)^2 of the mean stresses"))
        out["mc_ratio_se"] = Var(("depth", "window"), np.where(occupied, mc_se, np.nan), _attrs(
            "1", "standard error of mc_ratio, delta method over piles"))
        return out


def mean_field_tail_slope(f0: float) -> float:
    """The maximum-likelihood slope s = 1 / <f - f0 | f > f0> of the q-model's mean-field P(f) = 4 f e^{-2f}
    over f > f0: (1 + 2 f0) / (1 + f0), 1.6 at f0 = 1.5 (not 2: the density's prefactor f tilts it)."""
    return (1 + 2 * f0) / (1 + f0)


class ForceStats:
    """P(f) of f = V / <V> over the inner sites (|x| <= r/2) of each measured row, the arching weight
    P(V = W), the exponential tail slope, and the adjacent-load correlation.

    The kernels histogram log2(V / v_scale(r)) in fine bins (2048 per octave, kernels.hist_bin), so
    batches merge by adding counts and <V>, known only at the end, rescales the bins; the sites that
    carry only their weight are counted apart and put back as a point mass at f = W / <V>. An output bin
    takes each fine bin by overlap (uniform density within a fine bin, 0.034% wide in f): within 1% of
    the density counted site by site in every bin of 100 sites or more (measured up to 0.9%,
    tests/test_pf_exact.py). Standard
    errors: <V>, the correlation and the arching weight by the delta method over piles (sites of one pile
    are correlated); P(f) bins by Poisson counts; the tail slope by maximum likelihood,
    s = 1 / mean(f - f0) over f > f0, error s / sqrt(n).
    """

    name = "forces"
    LINEAR_EDGES = np.round(np.arange(0.0, 6.0 + 1e-9, 0.1), 10)
    LOG_EDGES = np.geomspace(0.02, 10.0, 31)

    def __init__(self, depths, v_scale, tail_from: float = 1.5, weight: float = 0.0):
        from .kernels import FORCE_SUMS, HIST_SLOTS

        self.depths = tuple(depths)
        self.v_scale = np.asarray(v_scale, dtype=np.float64)
        self.tail_from = tail_from
        self.weight = float(weight)
        self.hist = np.zeros((len(self.depths), HIST_SLOTS), dtype=np.int64)
        self.arch = np.zeros(len(self.depths), dtype=np.int64)   # sites with V == W, not in hist
        self.sums = VectorMoments.zeros((len(self.depths),), FORCE_SUMS)

    def add(self, out) -> None:
        self.hist += out.force_hist
        self.arch += np.rint(out.force_sums[..., 5].sum(axis=0)).astype(np.int64)
        self.sums.add(out.force_sums)

    def merge(self, other: "ForceStats") -> "ForceStats":
        m = ForceStats(self.depths, self.v_scale, self.tail_from, self.weight)
        m.hist = self.hist + other.hist
        m.arch = self.arch + other.arch
        m.sums = self.sums.merged(other.sums)
        return m

    @staticmethod
    def _mean_v(m):
        return m[..., 1] / m[..., 0]

    @staticmethod
    def _corr(m):
        mean = m[..., 1] / m[..., 0]
        var = m[..., 2] / m[..., 0] - mean ** 2
        return (m[..., 3] / m[..., 4] - mean ** 2) / var

    @staticmethod
    def _arching(m):
        return m[..., 5] / m[..., 0]

    def _est(self, g):
        with np.errstate(divide="ignore", invalid="ignore"):
            return delta_method(g, self.sums.mean(), self.sums.cov_of_mean())

    def mean_v(self):
        return self._est(self._mean_v)

    def correlation(self):
        return self._est(self._corr)

    def arching(self):
        return self._est(self._arching)

    def fine_edges_f(self) -> np.ndarray:
        """(depth, slots + 1): the fine slots' edges in f = V / <V> (the overflow slot's top at inf)."""
        from .kernels import hist_edges

        e = np.concatenate([hist_edges(), [np.inf]])
        with np.errstate(divide="ignore", invalid="ignore"):
            return e[None, :] * (self.v_scale / self.mean_v()[0])[:, None]

    def arch_f(self) -> np.ndarray:
        """Where the arching point mass sits, f = W / <V>, per depth."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.weight / self.mean_v()[0]

    def total(self) -> np.ndarray:
        return self.hist.sum(axis=1) + self.arch

    def counts_below(self, f: np.ndarray) -> np.ndarray:
        """(depth, len(f)): sites with V / <V> < f, each fine slot taken by overlap, the point mass whole."""
        f = np.asarray(f, dtype=np.float64)
        e = self.fine_edges_f()
        out = np.zeros((len(self.depths), len(f)))
        fa = self.arch_f()
        for d in range(len(self.depths)):
            cum = np.concatenate([[0.0], np.cumsum(self.hist[d])])
            finite = np.isfinite(e[d])
            out[d] = np.interp(f, e[d][finite], cum[finite]) + np.where(f > fa[d], self.arch[d], 0)
        return out

    def density(self, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P(f) and its Poisson error on the given f bin edges, for every depth."""
        P = np.diff(self.counts_below(edges), axis=1)
        norm = np.maximum(self.total(), 1)[:, None] * np.diff(edges)[None, :]
        return P / norm, np.sqrt(np.maximum(P, 0)) / norm

    def tail_slope(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(slope, standard error, samples in the tail) of P(f) ~ exp(-slope f) for f > tail_from."""
        f0 = self.tail_from
        e = self.fine_edges_f()
        n = np.zeros(len(self.depths))
        excess = np.zeros(len(self.depths))
        fa = self.arch_f()
        for d in range(len(self.depths)):
            lo, hi, c = e[d][1:-2], e[d][2:-1], self.hist[d][1:-1].astype(np.float64)
            a = np.clip(lo, f0, None)
            part = np.where(hi > f0, c * (hi - a) / (hi - lo), 0.0)   # the part of each slot above f0
            n[d] = part.sum() + self.hist[d][-1]
            excess[d] = (part * (0.5 * (a + hi) - f0)).sum()
            if fa[d] > f0:
                n[d] += self.arch[d]
                excess[d] += self.arch[d] * (fa[d] - f0)
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(n > 0, n / excess, np.nan)
            se = np.where(n > 0, slope / np.sqrt(n), np.nan)
        return slope, se, n

    def variables(self) -> dict[str, Var]:
        from .kernels import HIST_PER_OCTAVE

        mean, mean_se = self.mean_v()
        corr, corr_se = self.correlation()
        arch, arch_se = self.arching()
        plin, plin_se = self.density(self.LINEAR_EDGES)
        plog, plog_se = self.density(self.LOG_EDGES)
        slope, slope_se, n_tail = self.tail_slope()
        D = ("depth",)
        bounds = lambda e: np.stack([e[:-1], e[1:]], axis=1)  # noqa: E731
        return {
            "v_mean": Var(D, mean, _attrs("W", "mean vertical load <V> of the inner sites")),
            "v_mean_se": Var(D, mean_se, _attrs("W", "standard error of v_mean, delta method over piles")),
            "adjacent_correlation": Var(D, corr, _attrs(
                "1", "(<V_i V_i+1> - <V>^2) / var(V) over inner neighbours")),
            "adjacent_correlation_se": Var(D, corr_se, _attrs("1", "standard error, delta method over piles")),
            "arching_weight": Var(D, arch, _attrs("1", "P(V = W): fraction of inner sites that carry only their own weight")),
            "arching_weight_se": Var(D, arch_se, _attrs("1", "standard error, delta method over piles")),
            "pf_linear": Var(("depth", "f_linear"), plin, _attrs(
                "1", "P(f) of f = V / <V>: the fraction of inner sites in the bin over its width, linear bins")),
            "pf_linear_se": Var(("depth", "f_linear"), plin_se, _attrs("1", "Poisson error of pf_linear")),
            "f_linear_bounds": Var(("f_linear", "bnd"), bounds(self.LINEAR_EDGES), _attrs(
                "1", "edges of the linear bins of f")),
            "pf_log": Var(("depth", "f_log"), plog, _attrs(
                "1", "P(f) of f = V / <V>: the fraction of inner sites in the bin over its width, logarithmic bins")),
            "pf_log_se": Var(("depth", "f_log"), plog_se, _attrs("1", "Poisson error of pf_log")),
            "f_log_bounds": Var(("f_log", "bnd"), bounds(self.LOG_EDGES), _attrs(
                "1", "edges of the logarithmic bins of f")),
            "tail_slope": Var(D, slope, _attrs(
                "1", f"slope s of P(f) ~ exp(-s f) for f > {self.tail_from}, maximum likelihood")),
            "tail_slope_se": Var(D, slope_se, _attrs("1", "standard error of tail_slope, s / sqrt(n)")),
            "tail_samples": Var(D, n_tail, _attrs("1", f"inner sites with f > {self.tail_from}")),
            "v_histogram": Var(("depth", "v_bin"), self.hist, _attrs(
                "1", f"counts of inner-site V / v_scale in fine bins of log2 ({HIST_PER_OCTAVE} per octave; the sites with "
                     "V = W are not here but in arching_weight); first slot: below 2^-20, last: above 2^6")),
            "v_scale": Var(D, self.v_scale, _attrs("W", "load scale of the V histogram at each depth")),
        }


class ChainStats:
    """Force chains: bonds of row r whose force exceeds c times the mean bond force of row r."""

    name = "chains"

    def __init__(self, rows: int, factor: float, geometry: str = "pile"):
        self.factor = factor
        self.geometry = geometry
        self.m = Moments.zeros((rows, 2))
        self.sites = 0.0
        self.inner_sites = 0.0

    def add(self, out) -> None:
        self.m.add(out.chains)
        self.sites += float(out.widths.sum())
        rows = out.widths.shape[1]
        inner = np.minimum(np.arange(1, rows + 1)[None, :], out.widths) if self.geometry == "pile" else out.widths
        self.inner_sites += float(inner.sum())

    def merge(self, other: "ChainStats") -> "ChainStats":
        c = ChainStats(self.m.shape[0], self.factor, self.geometry)
        c.m = self.m.merged(other.m)
        c.sites = self.sites + other.sites
        c.inner_sites = self.inner_sites + other.inner_sites
        return c

    def inner_fraction(self) -> float:
        total = self.m.s1[:, 0].sum()
        return float(self.m.s1[:, 1].sum() / total) if total else float("nan")

    def variables(self) -> dict[str, Var]:
        mean, se = self.m.mean(), self.m.stderr()
        c = self.factor
        return {
            "chain_bonds": Var(("row",), mean[:, 0], _attrs("bonds", f"mean number of bonds above {c} x their row's mean force")),
            "chain_bonds_se": Var(("row",), se[:, 0], _attrs("bonds", "standard error of chain_bonds")),
            "chain_bonds_inner": Var(("row",), mean[:, 1], _attrs("bonds", "chain bonds emitted by inner sites (|x| <= r/2)")),
            "chain_bonds_inner_se": Var(("row",), se[:, 1], _attrs("bonds", "standard error of chain_bonds_inner")),
            "chain_inner_fraction": Var((), np.float64(self.inner_fraction()), _attrs(
                "1", "fraction of all chain bonds that the inner region emits")),
            "inner_site_fraction": Var((), np.float64(self.inner_sites / max(self.sites, 1)), _attrs(
                "1", "fraction of all sites in the inner region (what chains spread evenly would give)")),
        }
