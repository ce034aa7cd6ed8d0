"""The force distribution P(f) of f = V / <V> over the inner sites of each measured row, the arching
weight P(V = W), the exponential tail slope, and the adjacent-load correlation.

Device: each inner site of a measured row adds to six per-row sums (inner sites, V, V^2, V times its
right neighbour's V, neighbour pairs, sites that carry only their weight) and, unless it carries only
its weight, counts its V in a fine histogram of log2(V / v_scale) (an atomic count: the same in any
order).
"""

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core import plotting
from ..core.plan import Geometry, v_scale_for
from ..kernels.lattice import lattice_funcs
from ..stats.moments import VectorMoments, delta_method
from ..stats.variables import Var
from .base import Observable

# histogram of the inner-site loads at the measured depths, in fine bins of log2(V / v_scale):
# HIST_PER_OCTAVE bins per octave from 2^HIST_LOG2_MIN to 2^HIST_LOG2_MAX (bins 1 .. HIST_BINS), bin 0
# below, bin HIST_BINS + 1 above. Fine bins 0.034% wide in f lie many to an output bin of f = V / <V>
# (log or linear; <V> is known only at the end), so apportioning each fine bin by overlap
# (ForceStats.density) is within 1% of the exact count in every bin of 100 sites or more (measured up
# to 0.9%, tests/test_pf_exact.py): what is left is one straddled fine bin at each edge. Sites that carry only their own weight (V - W <= tol, the arching
# point mass) are counted apart (force_sums[..., 5]) and not histogrammed: a point mass must land in one
# output bin, not be spread over a fine bin's width.
HIST_PER_OCTAVE = 2048
HIST_LOG2_MIN = -10
HIST_LOG2_MAX = 6
HIST_BINS = (HIST_LOG2_MAX - HIST_LOG2_MIN) * HIST_PER_OCTAVE
HIST_SLOTS = HIST_BINS + 2
HIST_XMIN = 2.0**HIST_LOG2_MIN
FORCE_SUMS = 6  # per pile and depth: inner sites, sum V, sum V^2, sum V_i V_i+1, neighbour pairs, V == W


@wp.func
def hist_bin(v: wp.float64, scale: wp.float64) -> int:
    """Fine bin of a load in the histogram of log2(V / v_scale) (see HIST_PER_OCTAVE)."""
    x = v / scale
    if x < wp.float64(HIST_XMIN):
        return 0
    b = int(wp.floor((wp.log2(x) - wp.float64(HIST_LOG2_MIN)) * wp.float64(HIST_PER_OCTAVE))) + 1
    return wp.min(b, HIST_BINS + 1)


def hist_bins_numpy(v: np.ndarray, scale: float) -> np.ndarray:
    """hist_bin on the host, for checks and synthetic data (same arithmetic as the kernel)."""
    x = np.asarray(v, dtype=np.float64) / scale
    with np.errstate(divide="ignore"):
        b = np.floor((np.log2(x) - HIST_LOG2_MIN) * HIST_PER_OCTAVE).astype(np.int64) + 1
    b = np.where(x < 2.0**HIST_LOG2_MIN, 0, b)
    return np.minimum(b, HIST_BINS + 1)


def hist_edges() -> np.ndarray:
    """Lower edges of the slots (0 for the underflow slot), then the top edge, in units of v_scale."""
    inner = 2.0 ** (HIST_LOG2_MIN + np.arange(HIST_BINS + 1) / HIST_PER_OCTAVE)
    return np.concatenate([[0.0], inner])


class ForcesObservable(Observable):
    name = "forces"

    flag = "force_distribution"
    scene_keys = {
        "force_distribution": (False, bool, None, "true or false"),
        "tail_from": (1.5, float, lambda v: math.isfinite(v) and 0 < v < 10, "a number between 0 and 10"),
    }
    written = True
    paper = True

    def figures(self):
        return [(fig_pf, ("pf_linear", "pf_log", "depth"))]

    measured = True
    uses_depths = True
    n_sums = FORCE_SUMS

    def special_rows(self, params):
        return set(params.depths)

    def data_type(self, T):
        return _data_type()

    def hooks(self, T, plan, at):
        lat = lattice_funcs(plan.geometry == Geometry.LAYER)
        o = at.s

        @wp.func
        def site(c: at.SiteCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            a = sums
            rc = c.row
            if rc.d >= 0 and c.inner == 1:
                vd = wp.float64(c.V)
                a[wp.static(o)] = a[wp.static(o)] + wp.float64(1.0)
                a[wp.static(o + 1)] = a[wp.static(o + 1)] + vd
                a[wp.static(o + 2)] = a[wp.static(o + 2)] + vd * vd
                jr = lat.right_of(c.j, rc.n)
                if jr >= 0:
                    if lat.is_inner(lat.slot_k(rc.s0 + jr, rc.par, rc.cap), rc.r) == 1:
                        a[wp.static(o + 3)] = a[wp.static(o + 3)] + vd * wp.float64(st.V[rc.p, rc.cur + rc.s0 + jr])
                        a[wp.static(o + 4)] = a[wp.static(o + 4)] + wp.float64(1.0)
                if c.V - rc.W <= rc.tolv:
                    a[wp.static(o + 5)] = a[wp.static(o + 5)] + wp.float64(1.0)
                else:
                    wp.atomic_add(out.forces.hist, rc.d, hist_bin(vd, out.forces.v_scale[rc.d]), 1)
            return a, maxs

        @wp.func
        def row_end(rc: at.RowCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            if rc.d >= 0:
                for q in range(FORCE_SUMS):
                    out.forces.sums[rc.p, rc.d, q] = out.forces.sums[rc.p, rc.d, q] + sums[wp.static(o) + q]

        return SimpleNamespace(site=site, row_end=row_end)

    def allocate(self, b, used):
        d = _data_type()()
        d.v_scale = b.array(b.v_scale, wp.float64)
        d.sums = b.empty((b.P, b.D, FORCE_SUMS), wp.float64, used)
        d.hist = b.empty((b.D, HIST_SLOTS), wp.int32, used)
        return d

    def read(self, data, b):
        return {"sums": data.sums.numpy(), "hist": data.hist.numpy()}

    def accumulator(self, scene):
        plan, params = scene.plan(), scene.params()
        return ForceStats(
            scene.measured_depths,
            [v_scale_for(plan, params, r) for r in params.depths],
            scene.option("tail_from"),
            scene.weight if scene.weight_effect else 0.0,
        )

    def memory(self, scene, piles, batches, cap):
        depths = len(scene.measured_depths)
        # per batch: the int32 histogram and its read-back; the accumulator's int64 counts and a merge's
        return depths * (HIST_SLOTS * (8 * batches + 16) + piles * FORCE_SUMS * 16)

    def coords(self, acc, scene):
        lin, log = acc.LINEAR_EDGES, acc.LOG_EDGES
        return {
            "depth": np.array(scene.measured_depths),
            "f_linear": 0.5 * (lin[1:] + lin[:-1]),
            "f_log": np.sqrt(log[1:] * log[:-1]),
            "v_bin": hist_edges(),
            "bnd": np.arange(2),
        }


@functools.cache
def _data_type():
    @wp.struct
    class ForcesData:
        v_scale: wp.array(dtype=wp.float64)  # (depth,) the histogram's unit of V
        sums: wp.array3d(dtype=wp.float64)  # (P, depth, FORCE_SUMS)
        hist: wp.array2d(dtype=wp.int32)  # (depth, HIST_SLOTS) counts over the batch

    return ForcesData


def mean_field_tail_slope(f0: float) -> float:
    """The maximum-likelihood slope s = 1 / <f - f0 | f > f0> of the q-model's mean-field P(f) = 4 f e^{-2f}
    over f > f0: (1 + 2 f0) / (1 + f0), 1.6 at f0 = 1.5 (not 2: the density's prefactor f tilts it)."""
    return (1 + 2 * f0) / (1 + f0)


class ForceStats:
    """P(f) of f = V / <V> over the inner sites (|x| <= r/2) of each measured row, the arching weight
    P(V = W), the exponential tail slope, and the adjacent-load correlation.

    The kernels histogram log2(V / v_scale(r)) in fine bins (2048 per octave, hist_bin), so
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
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = ("hist", "arch", "sums")
    LINEAR_EDGES = np.round(np.arange(0.0, 6.0 + 1e-9, 0.1), 10)
    LOG_EDGES = np.geomspace(0.02, 10.0, 31)

    def __init__(self, depths, v_scale, tail_from: float = 1.5, weight: float = 0.0):
        self.depths = tuple(depths)
        self.v_scale = np.asarray(v_scale, dtype=np.float64)
        self.tail_from = tail_from
        self.weight = float(weight)
        self.hist = np.zeros((len(self.depths), HIST_SLOTS), dtype=np.int64)
        self.arch = np.zeros(len(self.depths), dtype=np.int64)  # sites with V == W, not in hist
        self.sums = VectorMoments.zeros((len(self.depths),), FORCE_SUMS)

    def add(self, out) -> None:
        mine = out.data["forces"]
        self.hist += mine["hist"]
        self.arch += np.rint(mine["sums"][..., 5].sum(axis=0)).astype(np.int64)
        self.sums.add(mine["sums"])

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
        var = m[..., 2] / m[..., 0] - mean**2
        return (m[..., 3] / m[..., 4] - mean**2) / var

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
            part = np.where(hi > f0, c * (hi - a) / (hi - lo), 0.0)  # the part of each slot above f0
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
        mean, mean_se = self.mean_v()
        corr, corr_se = self.correlation()
        arch, arch_se = self.arching()
        plin, plin_se = self.density(self.LINEAR_EDGES)
        plog, plog_se = self.density(self.LOG_EDGES)
        slope, slope_se, n_tail = self.tail_slope()
        D = ("depth",)
        bounds = lambda e: np.stack([e[:-1], e[1:]], axis=1)  # noqa: E731
        return {
            "v_mean": Var(D, mean),
            "v_mean_se": Var(D, mean_se),
            "adjacent_correlation": Var(D, corr),
            "adjacent_correlation_se": Var(D, corr_se),
            "arching_weight": Var(D, arch),
            "arching_weight_se": Var(D, arch_se),
            "pf_linear": Var(
                ("depth", "f_linear"),
                plin,
            ),
            "pf_linear_se": Var(("depth", "f_linear"), plin_se),
            "f_linear_bounds": Var(("f_linear", "bnd"), bounds(self.LINEAR_EDGES)),
            "pf_log": Var(
                ("depth", "f_log"),
                plog,
            ),
            "pf_log_se": Var(("depth", "f_log"), plog_se),
            "f_log_bounds": Var(("f_log", "bnd"), bounds(self.LOG_EDGES)),
            "tail_slope": Var(D, slope),
            "tail_slope_se": Var(D, slope_se),
            "tail_samples": Var(D, n_tail),
            "v_histogram": Var(
                ("depth", "v_bin"),
                self.hist,
            ),
            "v_scale": Var(D, self.v_scale),
        }


# ---- its figure for `granwarp report` (report.py draws it where a summary has the variables it needs) ----


def fig_pf(plt, v, attrs, out, fmt="png"):
    f, depths = v["f_linear"], v["depth"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for d, depth in enumerate(depths):
        P, se = v["pf_linear"][d], v["pf_linear_se"][d]
        ok = P > 0
        lab = f"depth {depth}"
        if "tail_slope" in v:
            lab += rf", tail slope {v['tail_slope'][d]:.3f} $\pm$ {v['tail_slope_se'][d]:.3f}"
            if "tail_slope_se_over_piles" in v:
                lab += f" (jackknife over {int(v['tail_slope_se_over_piles'])} piles)"
        plotting.log_errorbar(a, f[ok], P[ok], se[ok], fmt="o-", ms=3, capsize=2, label=lab)
        fl, Pl = v["f_log"], v["pf_log"][d]
        Pl_se = v["pf_log_se"][d] if "pf_log_se" in v else None
        plotting.log_errorbar(
            b,
            fl[Pl > 0],
            Pl[Pl > 0],
            None if Pl_se is None else Pl_se[Pl > 0],
            fmt="o-",
            ms=3,
            capsize=2,
            label=f"depth {depth}",
        )
    fexp = np.linspace(0, f.max(), 200)
    a.plot(fexp, 4 * fexp * np.exp(-2 * fexp), "k:", label=r"$4 f e^{-2f}$ (q-model mean field)")
    a.set_yscale("log")
    a.set_xlabel(r"$f = V / \langle V \rangle$")
    a.set_ylabel("$P(f)$")
    a.set_title("(a) semi-log $P(f)$, inner sites")
    a.legend(fontsize=8)
    b.set_xscale("log")
    b.set_yscale("log")
    b.set_xlabel(r"$f = V / \langle V \rangle$")
    b.set_ylabel("$P(f)$")
    b.set_title(r"(b) small $f$: $P(f \to 0)$ stays finite")
    fig.suptitle(plotting.title(attrs))
    return plotting.save(fig, out / "fig4_pf.png", fmt)
