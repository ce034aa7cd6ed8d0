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


@dataclass
class Var:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)


def _attrs(units: str, long_name: str, **more) -> dict:
    return {"units": units, "long_name": long_name, **more}


@dataclass
class Moments:
    """Count, sum and sum of squares of a per-pile quantity (any shape), over piles."""

    n: int
    s1: np.ndarray
    s2: np.ndarray

    @classmethod
    def zeros(cls, shape) -> "Moments":
        return cls(0, np.zeros(shape), np.zeros(shape))

    def add(self, samples: np.ndarray) -> None:
        """samples: (piles, *shape)."""
        x = np.asarray(samples, dtype=np.float64)
        self.n += x.shape[0]
        self.s1 = self.s1 + x.sum(axis=0)
        self.s2 = self.s2 + (x * x).sum(axis=0)

    def merged(self, other: "Moments") -> "Moments":
        return Moments(self.n + other.n, self.s1 + other.s1, self.s2 + other.s2)

    def mean(self) -> np.ndarray:
        return self.s1 / max(self.n, 1)

    def stderr(self) -> np.ndarray:
        if self.n < 2:
            return np.full(np.shape(self.s1), np.nan)
        m = self.mean()
        var = np.maximum(self.s2 / self.n - m * m, 0.0)
        return np.sqrt(var / (self.n - 1))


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
        m = WidthStats(len(self.w.s1), self.theta_mean)
        m.w = self.w.merged(other.w)
        return m

    def lambda_row(self) -> tuple[np.ndarray, np.ndarray]:
        r1 = np.arange(1, len(self.w.s1) + 1)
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
        self.v_count = np.zeros(0)
        self.v_sum = np.zeros(0)
        self.v_sq = np.zeros(0)
        self.balance_max = 0.0             # largest |floor force sum - (0, -N W)| / (N W) over piles

    def _grow(self, k_lo: int, k_hi: int) -> None:
        nbins = len(self.v_sum)
        if nbins == 0:
            self.k_lo = k_lo
            before, after = 0, (k_hi - k_lo) // 2 + 1
        else:
            cur_hi = self.k_lo + 2 * (nbins - 1)
            before = max(0, (self.k_lo - k_lo) // 2)
            after = max(0, (k_hi - cur_hi) // 2)
            self.k_lo -= 2 * before
        for name in ("v_count", "v_sum", "v_sq"):
            setattr(self, name, _pad(getattr(self, name), before, after))
        for mom in (self.fx, self.fy):
            mom.s1 = _pad(mom.s1, before, after)
            mom.s2 = _pad(mom.s2, before, after)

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
        idx = slice(i0, i0 + sel.stop - sel.start)
        fx = np.where(present, out.floor_fx, 0.0)[:, sel]
        v = np.where(present, out.floor_v, 0.0)[:, sel]
        self.n_piles += P
        for mom, x in ((self.fx, fx), (self.fy, v)):
            mom.n += P
            mom.s1[idx] += x.sum(axis=0)
            mom.s2[idx] += (x * x).sum(axis=0)
        self.v_count[idx] += present[:, sel].sum(axis=0)
        self.v_sum[idx] += v.sum(axis=0)
        self.v_sq[idx] += (v * v).sum(axis=0)
        # whole-pile balance: the floor carries the weight of every grain, and no net x force
        total = out.widths.sum(axis=1) * self.weight + self.top_load
        err = np.hypot(fx.sum(axis=1), v.sum(axis=1) - total) / total
        self.balance_max = max(self.balance_max, float(err.max()))

    def merge(self, other: "FloorStats") -> "FloorStats":
        m = FloorStats(1 + self.parity, self.weight, self.top_load)
        for src in (self, other):
            if len(src.v_sum) == 0:
                continue
            m._grow(src.k_lo, src.k_lo + 2 * (len(src.v_sum) - 1))
            i0 = (src.k_lo - m.k_lo) // 2
            idx = slice(i0, i0 + len(src.v_sum))
            for mine, theirs in ((m.fx, src.fx), (m.fy, src.fy)):
                mine.s1[idx] += theirs.s1
                mine.s2[idx] += theirs.s2
            m.v_count[idx] += src.v_count
            m.v_sum[idx] += src.v_sum
            m.v_sq[idx] += src.v_sq
        m.n_piles = self.n_piles + other.n_piles
        m.fx.n = m.fy.n = m.n_piles
        m.balance_max = max(self.balance_max, other.balance_max)
        return m

    @property
    def x(self) -> np.ndarray:
        return (self.k_lo + 2 * np.arange(len(self.v_sum))) / 2.0

    def v_mean(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.maximum(self.v_count, 1)
        mean = self.v_sum / c
        var = np.maximum(self.v_sq / c - mean * mean, 0.0)
        se = np.where(self.v_count >= 2, np.sqrt(var / np.maximum(self.v_count - 1, 1)), np.nan)
        return np.where(self.v_count > 0, mean, np.nan), se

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

    def add(self, out) -> None:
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
        }
