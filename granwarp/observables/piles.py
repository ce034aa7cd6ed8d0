"""Per-pile tables: each pile's own numbers behind the merged statistics, for resampling over piles.

With `observables.per_pile = true` a run keeps, for every pile (a `pile` dimension in the summary),
what the merged accumulators sum over piles: its row widths (so lambda and the bottom width); its
floor forces and, where the stress is measured, its stresses, both in windows of `observables.window`
sites; at each measured depth of the force distribution its six sums of the inner sites (count, sum of
V, of V^2, of neighbour products, neighbour pairs, sites that carry only their weight); at every
measured depth a coarse histogram of the inner sites' V / v_scale (16 bins per octave: with the sums,
the counts a tail fit needs); and per row its sites that roll and its chain bonds (all, and the inner
sites'), where the diagnostics and the chains run. A bootstrap or jackknife over these rows
(granwarp.stats.resample) gives the error over piles of any statistic of the ensemble.

Device: only the histogram (of the force distribution's inner sites, at the measured depths); the rest
is read from the other observables' read-backs on the host, so each part is there when its observable
is. A pile's rows depend only on (seed, pile), so they are the same whatever the batches, workers or
shards, and are kept sorted by pile.
"""

import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core.errors import GranwarpError
from ..stats.variables import Var
from .base import Observable
from .force_distribution import FORCE_SUMS, HIST_BINS, HIST_LOG2_MIN, HIST_PER_OCTAVE, hist_bin
from .stress import layer_window_problem

COARSE = 128  # fine bins of the force histogram (force_distribution.HIST_PER_OCTAVE per octave) per coarse bin
COARSE_BINS = HIST_BINS // COARSE
COARSE_SLOTS = COARSE_BINS + 2  # slot 0 below 2^HIST_LOG2_MIN, the last above 2^HIST_LOG2_MAX
SUM_NAMES = ("inner_sites", "v_sum", "v2_sum", "vv_sum", "pairs", "arching_sites")  # force_distribution's sums


@wp.func
def coarse_bin(fine: int) -> int:
    """The coarse slot of a fine slot of force_distribution.hist_bin."""
    if fine == 0:
        return 0
    return wp.min((fine - 1) // COARSE + 1, COARSE_BINS + 1)


def coarse_edges() -> np.ndarray:
    """Lower edges of the coarse slots in units of v_scale: 0 for the underflow slot, 2^HIST_LOG2_MAX
    for the overflow slot."""
    inner = 2.0 ** (HIST_LOG2_MIN + np.arange(COARSE_BINS + 1) * COARSE / HIST_PER_OCTAVE)
    return np.concatenate([[0.0], inner])


class PilesObservable(Observable):
    name = "piles"

    flag = "per_pile"
    scene_keys = {"per_pile": (False, bool, None, "true or false")}
    measured = True
    uses_depths = True

    def special_rows(self, params):
        return set(params.depths)  # the histogram's rows

    def data_type(self, T):
        return _data_type()

    def hooks(self, T, plan, at):
        @wp.func
        def site(c: at.SiteCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            rc = c.row
            # the inner sites the force distribution counts, the point mass V = W apart as it keeps it
            if rc.d >= 0 and c.inner == 1 and c.V - rc.W > rc.tolv:
                b = coarse_bin(hist_bin(wp.float64(c.V), out.piles.v_scale[rc.d]))
                wp.atomic_add(out.piles.hist, rc.p, rc.d, b, 1)
            return sums, maxs

        return SimpleNamespace(site=site)

    def allocate(self, b, used):
        d = _data_type()()
        d.v_scale = b.array(b.v_scale, wp.float64)
        d.hist = b.empty((b.P, b.D, COARSE_SLOTS), wp.int32, used)
        return d

    def read(self, data, b):
        return {"hist": data.hist.numpy()}

    def accumulator(self, scene):
        plan = scene.plan()
        period = scene.layer_width if scene.geometry == "layer" else 0
        window = scene.option("window")
        if plan.has("floor") or plan.has("stress"):
            problem = layer_window_problem(period, window)
            if problem:
                raise GranwarpError(problem)
        return PileTable(plan, scene.rows, scene.measured_depths, window, period)

    def memory(self, scene, piles, batches, cap):
        depths = len(scene.measured_depths)
        windows = cap // max(1, scene.option("window")) + 5
        # the device histogram and its read-back per pile in flight; the table's rows of every pile
        per_pile = pile_bytes(scene.plan(), scene.rows, depths, windows)
        return piles * depths * COARSE_SLOTS * 8 + scene.runs * per_pile

    def coords(self, acc, scene):
        return {"pile": acc.ids, "pile_window": acc.window_x, "v_coarse": coarse_edges()}


def pile_bytes(plan, rows: int, depths: int, windows: int) -> int:
    """Bytes each pile adds to a summary's per-pile table (before compression) and to the run's memory."""
    n = 8 + (4 * rows if plan.has("widths") else 0)
    n += 16 * windows if plan.has("floor") else 0
    n += 24 * depths * windows if plan.has("stress") else 0
    n += depths * (4 * COARSE_SLOTS + (8 * FORCE_SUMS if plan.has("force_distribution") else 0))
    n += 4 * rows * (plan.has("diagnostics") + 2 * plan.has("chains"))
    return n


@functools.cache
def _data_type():
    @wp.struct
    class PilesData:
        v_scale: wp.array(dtype=wp.float64)  # (depth,) the histogram's unit of V (as the force distribution's)
        hist: wp.array3d(dtype=wp.int32)  # (P, depth, COARSE_SLOTS): each pile's coarse histogram of V

    return PilesData


def _floor_windows(out, window: int, period: int) -> tuple[int, np.ndarray]:
    """(first window, (P, windows, 2) the bottom row's f_x and f_y summed over each window / window)."""
    fx, v = out.data["floor"]["fx"], out.data["floor"]["v"]
    P, cap = v.shape
    row = out.widths.shape[1] - 1
    slots = np.arange(cap)
    present = (slots[None, :] >= out.bottom_s0[:, None]) & (slots[None, :] < (out.bottom_s0 + out.bottom_n)[:, None])
    w = (out.slot_k(slots, row) + window) // (2 * window)
    used = present.any(axis=0)
    lo, hi = (0, period // window - 1) if period else (int(w[used].min()), int(w[used].max()))
    if period:
        w = np.where(w == period // window, 0, w)
    sums = np.zeros((P, hi - lo + 1, 2))
    for c, f in enumerate((fx, v)):
        # each window's sites added in slot order (np.add.at is sequential), absent ones as exact zeros:
        # a pile's sums are the same whatever the batch around it
        np.add.at(sums[..., c], (slice(None), w[used] - lo), np.where(present, f, 0.0)[:, used])
    return lo, sums / window


def _stress_windows(out, window: int, period: int) -> tuple[int, np.ndarray]:
    """(first window, (P, depth, windows, 3)) each pile's stress windows, as StressStats adds them."""
    x = out.data["stress"]["sums"]
    if period:
        nw = period // window
        y = x[:, :, :nw].copy()
        y[:, :, 0] += x[:, :, nw]
        return 0, y
    used = np.flatnonzero(np.any(x != 0, axis=(0, 1, 3)))
    if not len(used):
        return 0, x[:, :, :1]
    return int(used[0]) - out.data["stress"]["w0"], x[:, :, used[0] : used[-1] + 1]


class PileTable:
    """The per-pile rows of a run: appended batch by batch, merged by concatenation, kept by pile.

    Window profiles (floor, stress) share one window axis starting at `w_lo`, widened as piles come."""

    name = "piles"

    def __init__(self, plan, rows: int, depths, window: int, period: int = 0):
        self.plan, self.rows, self.depths = plan, rows, tuple(depths)
        self.window, self.period = window, period
        D = len(self.depths)
        self.ids = np.zeros(0, dtype=np.int64)
        self.w_lo = 0
        fields = {
            "widths": np.zeros((0, rows), np.int32),
            "floor": np.zeros((0, 0, 2)),
            "stress": np.zeros((0, D, 0, 3)),
            "sums": np.zeros((0, D, FORCE_SUMS)),
            "hist": np.zeros((0, D, COARSE_SLOTS), np.int32),
            "rolled": np.zeros((0, rows), np.int32),
            "chains": np.zeros((0, rows, 2), np.int32),
        }
        flag = {
            "widths": "widths",
            "floor": "floor",
            "stress": "stress",
            "sums": "force_distribution",
            "rolled": "diagnostics",
            "chains": "chains",
        }
        keep = [f for f in fields if f not in flag or plan.has(flag[f])]
        for f in keep:
            setattr(self, f, fields[f])
        # what a checkpoint's shard saves (engine/shard_data.py): axes that grow as piles come, and the
        # pile axis, as long as the shard's piles
        self.state_fields = ("ids", "w_lo", *keep)
        self.spans = {f: {"floor": 1, "stress": 2}[f] for f in keep if f in ("floor", "stress")}
        self.pile_axes = {f: 0 for f in ("ids", *keep)}

    def _window_fields(self):
        return [f for f in ("floor", "stress") if f in self.spans]

    @property
    def n_windows(self) -> int:
        f = self._window_fields()
        return getattr(self, f[0]).shape[self.spans[f[0]]] if f else 0

    def _widen(self, lo: int, hi: int) -> None:
        """Windows lo .. hi (inclusive) made part of the axis, padding with zero force."""
        n = self.n_windows
        if n == 0 and len(self.ids) == 0:
            self.w_lo, before, after = lo, 0, hi - lo + 1
        else:
            before, after = max(0, self.w_lo - lo), max(0, hi - (self.w_lo + n - 1))
            self.w_lo -= before
        for f in self._window_fields():
            a = getattr(self, f)
            pad = [(0, 0)] * a.ndim
            pad[self.spans[f]] = (before, after)
            setattr(self, f, np.pad(a, pad))

    def _placed(self, f: str, first: int, block: np.ndarray) -> np.ndarray:
        """A block of window profiles starting at window `first`, padded to this table's axis."""
        pad = [(0, 0)] * block.ndim
        i0 = first - self.w_lo
        pad[self.spans[f]] = (i0, self.n_windows - i0 - block.shape[self.spans[f]])
        return np.pad(block, pad)

    def _append(self, ids: np.ndarray, rows: dict, firsts: dict) -> None:
        for f, first in firsts.items():
            self._widen(first, first + rows[f].shape[self.spans[f]] - 1)
        for f, block in rows.items():
            if f in firsts:
                block = self._placed(f, firsts[f], block)
            setattr(self, f, np.concatenate([getattr(self, f), block.astype(getattr(self, f).dtype)]))
        self.ids = np.concatenate([self.ids, ids.astype(np.int64)])

    def add(self, out) -> None:
        ids = np.asarray(out.pile_ids, dtype=np.int64)
        if len(np.unique(ids)) != len(ids):
            raise GranwarpError("observables.per_pile: a run of one solution per pile only (not the response)")
        rows, firsts = {}, {}
        if "widths" in self.state_fields:
            rows["widths"] = out.widths
        if "floor" in self.spans:
            firsts["floor"], rows["floor"] = _floor_windows(out, self.window, self.period)
        if "stress" in self.spans:
            firsts["stress"], rows["stress"] = _stress_windows(out, self.window, self.period)
        if "sums" in self.state_fields:
            rows["sums"] = out.data["forces"]["sums"]
        rows["hist"] = out.data["piles"]["hist"]
        if "rolled" in self.state_fields:
            rows["rolled"] = out.data["diagnostics"]["rolled"]
        if "chains" in self.state_fields:
            rows["chains"] = out.data["chains"]["counts"]
        self._append(ids, rows, firsts)
        self._sort()

    def _sort(self) -> None:
        order = np.argsort(self.ids, kind="stable")
        for f in self.pile_axes:
            setattr(self, f, getattr(self, f)[order])

    def merge(self, other: "PileTable") -> "PileTable":
        m = PileTable(self.plan, self.rows, self.depths, self.window, self.period)
        for src in (self, other):
            if len(src.ids):
                rows = {f: getattr(src, f) for f in src.pile_axes if f != "ids"}
                m._append(src.ids, rows, {f: src.w_lo for f in src.spans})
        m._sort()
        return m

    @property
    def window_x(self) -> np.ndarray:
        return (self.w_lo + np.arange(self.n_windows)) * float(self.window)

    def variables(self) -> dict[str, Var]:
        P, D = ("pile",), ("pile", "depth")
        out = {}
        if "widths" in self.state_fields:
            bottom = self.widths[:, -1]
            out["pile_width"] = Var(("pile", "row"), self.widths)
            out["pile_width_bottom"] = Var(P, bottom)
            with np.errstate(divide="ignore"):
                lam = np.where(bottom > 0, self.rows / np.maximum(bottom, 1), np.nan)
            out["pile_lambda"] = Var(P, lam)
        if "floor" in self.spans:
            PW = ("pile", "pile_window")
            out["pile_floor_fx"] = Var(PW, self.floor[..., 0])
            out["pile_floor_fy"] = Var(PW, self.floor[..., 1])
        if "stress" in self.spans:
            PDW = ("pile", "depth", "pile_window")
            for i, c in enumerate(("xx", "yy", "xy")):
                out[f"pile_sigma_{c}"] = Var(PDW, self.stress[..., i])
        if "sums" in self.state_fields:
            for i, name in enumerate(SUM_NAMES):
                out[f"pile_{name}"] = Var(D, self.sums[..., i])
        if "rolled" in self.state_fields:
            out["pile_rolled"] = Var(("pile", "row"), self.rolled)
        if "chains" in self.state_fields:
            out["pile_chain_bonds"] = Var(("pile", "row"), self.chains[..., 0])
            out["pile_chain_bonds_inner"] = Var(("pile", "row"), self.chains[..., 1])
        out["pile_v_histogram"] = Var(("pile", "depth", "v_coarse"), self.hist)
        return out


# ---- statistics of per-pile rows: what the merged accumulators give, from any subset of piles ----------


def ratio_mean(sums: np.ndarray, num: int, den: int) -> np.ndarray:
    """sum over piles of sums[..., num] / sum of sums[..., den] (sums: (piles, ..., FORCE_SUMS))."""
    s = sums.sum(axis=0)
    return s[..., num] / s[..., den]


def mean_v(sums: np.ndarray) -> np.ndarray:
    """<V> of the inner sites, per depth."""
    return ratio_mean(sums, 1, 0)


def adjacent_correlation(sums: np.ndarray) -> np.ndarray:
    """(<V_i V_i+1> - <V>^2) / var(V), per depth, as ForceStats computes it from the merged sums."""
    s = sums.sum(axis=0)
    m = s[..., 1] / s[..., 0]
    return (s[..., 3] / s[..., 4] - m**2) / (s[..., 2] / s[..., 0] - m**2)


def tail_slope(hist: np.ndarray, sums: np.ndarray, v_scale, weight: float, f0: float) -> np.ndarray:
    """The maximum-likelihood tail slope of P(f) for f > f0, per depth, from the coarse histograms of
    some piles (hist: (piles, depth, slots)) and their sums: ForceStats.tail_slope's estimate, on coarse
    bins. A coarse bin is 4.4% wide in f, where an exponential of slope s is not flat: each bin's sites
    are placed at their mean under exp(-s f), s iterated from the bins' midpoints (the fine bins'
    midpoints the file uses are within 0.03%)."""
    h, s = hist.sum(axis=0), sums.sum(axis=0)
    mv = s[..., 1] / s[..., 0]
    e = coarse_edges()
    out = np.full(h.shape[0], np.nan)
    for d in range(h.shape[0]):
        edges = e * v_scale[d] / mv[d]
        lo, hi, c = edges[1:-1], edges[2:], h[d, 1:-1].astype(np.float64)
        a = np.clip(lo, f0, None)
        part = np.where(hi > f0, c * (hi - a) / (hi - lo), 0.0)
        n, excess = part.sum() + h[d, -1], (part * (0.5 * (a + hi) - f0)).sum()
        fa = weight / mv[d]
        arch = s[d, 5] if fa > f0 else 0.0
        n, excess = n + arch, excess + arch * (fa - f0)
        if n <= 0 or excess <= 0:
            continue
        slope, on = n / excess, part > 0
        for _ in range(50):
            width = (hi - a)[on]
            x = slope * width
            # the mean of f - a over [a, hi] under exp(-slope f): 1 / slope - width / (e^x - 1)
            inside = np.where(x > 1e-8, 1 / slope - width / np.expm1(np.maximum(x, 1e-300)), width / 2)
            slope_new = n / ((part[on] * (a[on] - f0 + inside)).sum() + arch * (fa - f0))
            converged = abs(slope_new - slope) <= 1e-13 * slope
            slope = slope_new
            if converged:
                break
        out[d] = slope
    return out
