"""Coarse-grained stress (SPEC section 5) in windows of `window` sites at the measured depths, and the
Mohr-Coulomb ratio of the ensemble-mean stresses.

Device: a segmented pass (kernels/observers.py): window w holds the sites with x in [(w - 1/2) n, (w + 1/2) n);
one thread per window adds its sites' stresses in site order, so the sums are the same on any
strategy and block size.
"""

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core import plotting
from ..core.errors import GranwarpError
from ..core.plan import Geometry
from ..kernels.lattice import lattice_funcs
from ..kernels.site import site_stress
from ..stats.moments import VectorMoments, delta_method
from ..stats.variables import Var
from .base import Observable


class StressObservable(Observable):
    name = "stress"

    flag = "stress"
    scene_keys = {
        "stress": (False, bool, None, "true or false"),
        "window": (20, int, lambda v: v >= 1, "an integer >= 1 (sites per window)"),
    }
    written = True
    paper = True

    def refusal(self, model, geometry):
        return "the q-model is scalar and has no stress tensor (use model = 'vector')" if model == "q" else None

    def figures(self):
        return [
            (fig_stress, ("sigma_xx", "sigma_yy", "sigma_xy", "stress_ratio", "window", "depth")),
            (fig_mc, ("mc_ratio", "window", "depth")),
        ]

    measured = True
    uses_depths = True
    segmented = True
    reads_row_forces = True

    def special_rows(self, params):
        return set(params.depths)

    def data_type(self, T):
        return _data_type()

    def hooks(self, T, plan, at):
        slot_k = lattice_funcs(plan.geometry == Geometry.LAYER).slot_k

        @wp.func
        def window_of(k: int, out: at.Outputs) -> int:
            n = out.stress.window
            return (k + n + 2 * n * out.stress.w0) // (2 * n)

        @wp.func
        def seg_bounds(rc: at.RowCtx, m: at.Model, out: at.Outputs):
            if rc.d < 0:
                return 0, -1
            return (
                window_of(slot_k(rc.s0, rc.par, rc.cap), out),
                window_of(slot_k(rc.s0 + rc.n - 1, rc.par, rc.cap), out),
            )

        @wp.func
        def seg_sites(rc: at.RowCtx, w: int, first: int, m: at.Model, out: at.Outputs):
            # window w holds at most `window` consecutive sites, starting near index
            # (w - first - 1) * window + 1 (the first window may be partial)
            mw = w - first
            return wp.max(0, (mw - 1) * out.stress.window), wp.min(rc.n, (mw + 1) * out.stress.window)

        @wp.func
        def seg_of(c: at.SiteCtx, m: at.Model, out: at.Outputs) -> int:
            return window_of(c.k, out)

        @wp.func
        def seg_add(c: at.SiteCtx, w: int, m: at.Model, st: at.State, out: at.Outputs):
            if wp.static(at.tilted):
                # tilted links: each push along its own link (docs/model.md, "Non-horizontal links")
                bxx, byy, bxy = site_stress(c.f1, c.f2, c.c1, c.s1, c.c2, c.s2, type(c.f1)(0.0))
                sxx = bxx + c.pxx
                syy = byy + c.pyy
                sxy = bxy + c.pxy
            else:
                sxx, syy, sxy = site_stress(c.f1, c.f2, c.c1, c.s1, c.c2, c.s2, c.Rs + c.Ls)
            inv = wp.float64(1.0) / wp.float64(out.stress.window)
            p = c.row.p
            d = c.row.d
            out.stress.sums[p, d, w, 0] = out.stress.sums[p, d, w, 0] + wp.float64(sxx) * inv
            out.stress.sums[p, d, w, 1] = out.stress.sums[p, d, w, 1] + wp.float64(syy) * inv
            out.stress.sums[p, d, w, 2] = out.stress.sums[p, d, w, 2] + wp.float64(sxy) * inv

        return SimpleNamespace(seg_bounds=seg_bounds, seg_sites=seg_sites, seg_of=seg_of, seg_add=seg_add)

    def windows(self, b):
        n_win = max(1, self.option(b.params, "window"))
        if b.plan.geometry == "layer":
            return n_win, 0, b.params.layer_width // n_win + 2
        w0 = b.cap // (2 * n_win) + 2
        return n_win, w0, 2 * w0 + 1

    def allocate(self, b, used):
        n_win, w0, NW = self.windows(b)
        d = _data_type()()
        d.window, d.w0 = n_win, w0
        d.sums = b.empty((b.P, b.D, NW, 3), wp.float64, used)
        return d

    def read(self, data, b):
        return {"sums": data.sums.numpy(), "w0": data.w0, "window": data.window}

    def accumulator(self, scene):
        period = scene.layer_width if scene.geometry == "layer" else 0
        problem = layer_window_problem(period, scene.option("window"))
        if problem:
            raise GranwarpError(problem)
        return StressStats(scene.measured_depths, scene.option("window"), period)

    def memory(self, scene, piles, batches, cap):
        windows = cap // max(1, scene.option("window")) + 5
        # (P, depth, window, 3) sums and their read-back; the accumulator's moments of each window
        return len(scene.measured_depths) * windows * 3 * 8 * (2 * piles + 8)

    def coords(self, acc, scene):
        return {"depth": np.array(scene.measured_depths), "window": acc.x}


def layer_window_problem(width: int, window: int) -> str | None:
    """Why a periodic layer `width` sites wide cannot have stress windows of `window` sites (None: it can):
    its windows tile the period, so the window must divide the width."""
    if width and width % window:
        divisors = [d for d in range(2, min(width, 64) + 1) if width % d == 0][:6]
        return (
            f"observables.window: a periodic layer's stress windows tile its width, so layer.width "
            f"({width}) must be a multiple of window ({window}); divisors of {width}: "
            f"{', '.join(map(str, divisors)) or width}"
        )
    return None


@functools.cache
def _data_type():
    @wp.struct
    class StressData:
        window: int  # sites per window
        w0: int  # index of the window at x = 0 in `sums`
        sums: wp.array4d(dtype=wp.float64)  # (P, depth, window, 3): sigma_xx, sigma_yy, sigma_xy

    return StressData


def stress_ratio(m: np.ndarray) -> np.ndarray:
    return m[..., 0] / m[..., 1]


def mohr_coulomb(m: np.ndarray) -> np.ndarray:
    """((s_xx - s_yy)^2 + 4 s_xy^2) / (s_xx + s_yy)^2: 1 for stress along one direction, sin^2(alpha) at MC yield."""
    a, b, c = m[..., 0], m[..., 1], m[..., 2]
    return ((a - b) ** 2 + 4 * c * c) / (a + b) ** 2


class StressStats:
    """Coarse-grained stress over windows of n sites at each measured depth (SPEC section 5).

    Window w holds the sites with x in [(w - 1/2) n, (w + 1/2) n); absent sites count as empty space.
    In a periodic layer (`period` W > 0, a multiple of n) the window at x = W is the one at x = 0, whose
    left half wraps: each pile's two halves are added before its moments, giving W / n windows.
    sigma_xx/sigma_yy and the Mohr-Coulomb ratio come from the ensemble-mean stresses, with standard
    errors by the delta method over piles.
    """

    name = "stress"
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = ("w_lo", "m")
    spans = {"m": 1}  # axes that grow as piles come (a pile's span of x)

    def __init__(self, depths, window: int, period: int = 0):
        self.depths = tuple(depths)
        self.window = window
        self.period = period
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
        x = out.data["stress"]["sums"]
        if self.period:
            nw = self.period // self.window
            x = x[:, :, :nw].copy()
            x[:, :, 0] += out.data["stress"]["sums"][:, :, nw]
            vm = VectorMoments.zeros(x.shape[1:3], 3)
            vm.add(x)
            self._add_block(0, vm)
            return
        used = np.flatnonzero(np.any(x != 0, axis=(0, 1, 3)))
        sel = x[:, :, used[0] : used[-1] + 1] if len(used) else x[:, :, :1]
        first = (int(used[0]) if len(used) else 0) - out.data["stress"]["w0"]
        vm = VectorMoments.zeros(sel.shape[1:3], 3)
        vm.add(sel)
        self._add_block(first, vm)

    def merge(self, other: "StressStats") -> "StressStats":
        m = StressStats(self.depths, self.window, self.period)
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
        se = (
            np.sqrt(np.maximum(np.diagonal(cov, axis1=-2, axis2=-1), 0.0))
            if self.m.n >= 2
            else np.full(mean.shape, np.nan)
        )
        # ratios of near-empty edge windows are noise: report them where sigma_yy is above 2% of its peak
        occupied = mean[..., 1] > 0.02 * np.max(mean[..., 1], axis=-1, keepdims=True, initial=0.0)
        ratio, ratio_se = self.ratio()
        mc, mc_se = self.mc()
        out = {}
        for i, name in enumerate(("sigma_xx", "sigma_yy", "sigma_xy")):
            out[name] = Var(
                ("depth", "window"),
                mean[..., i],
            )
            out[name + "_se"] = Var(("depth", "window"), se[..., i])
        out["stress_ratio"] = Var(
            ("depth", "window"),
            np.where(occupied, ratio, np.nan),
        )
        out["stress_ratio_se"] = Var(
            ("depth", "window"),
            np.where(occupied, ratio_se, np.nan),
        )
        out["mc_ratio"] = Var(
            ("depth", "window"),
            np.where(occupied, mc, np.nan),
        )
        out["mc_ratio_se"] = Var(
            ("depth", "window"),
            np.where(occupied, mc_se, np.nan),
        )
        return out


# ---- its figure for `granwarp report` (report.py draws it where a summary has the variables it needs) ----


def fig_stress(plt, v, attrs, out, fmt="png"):
    x, depths = v["window"], v["depth"]
    d = len(depths) - 1
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for name, lab in (("sigma_yy", r"$\sigma_{yy}$"), ("sigma_xx", r"$\sigma_{xx}$"), ("sigma_xy", r"$\sigma_{xy}$")):
        a.errorbar(x, v[name][d], yerr=v[name + "_se"][d], fmt="o-", ms=3, capsize=2, label=lab)
    b.errorbar(x, v["stress_ratio"][d], yerr=v["stress_ratio_se"][d], fmt="o-", ms=3, capsize=2, color="C3")
    n = float(np.diff(x[:2])[0]) if len(x) > 1 else 1.0
    for ax in (a, b):
        where = plotting.across(ax, attrs, (depths[d] - 1) / 2, lo=-n / 2)
        ax.set_xlabel("x (grain diameters)")
    a.set_ylabel("stress (W per grain)")
    a.legend()
    a.set_title(f"(a) stress at depth {depths[d]}, windows of {int(np.diff(x[:2])[0]) if len(x) > 1 else 1} sites")
    b.set_ylabel(r"$\sigma_{xx} / \sigma_{yy}$")
    b.set_title(f"(b) stress ratio; {where}")
    fig.suptitle(plotting.title(attrs))
    return plotting.save(fig, out / "fig5_stress.png", fmt)


def fig_mc(plt, v, attrs, out, fmt="png"):
    x, depths = v["window"], v["depth"]
    d = len(depths) - 1
    fig, ax = plt.subplots(figsize=(8, 4.5))
    over = (
        f" (errors: bootstrap over {int(v['mc_ratio_se_over_piles'])} piles)" if "mc_ratio_se_over_piles" in v else ""
    )
    ax.errorbar(x, v["mc_ratio"][d], yerr=v["mc_ratio_se"][d], fmt="o-", ms=3, capsize=2, label="lattice" + over)
    if "alpha_deg" in v:
        s2 = math.sin(math.radians(float(v["alpha_deg"]))) ** 2
        ax.axhline(s2, color="k", ls="--", label=rf"$\sin^2\alpha$, $\alpha$ = {float(v['alpha_deg']):.1f} deg")
    n = float(np.diff(x[:2])[0]) if len(x) > 1 else 1.0
    plotting.across(ax, attrs, (depths[d] - 1) / 2, lo=-n / 2)
    ax.set_xlabel("x (grain diameters)")
    ax.set_ylabel(r"$[(\sigma_{xx}-\sigma_{yy})^2 + 4\sigma_{xy}^2] / (\sigma_{xx}+\sigma_{yy})^2$")
    ax.set_title(f"Mohr-Coulomb ratio at depth {depths[d]} (above the line: MC violated)\n{plotting.title(attrs)}")
    ax.legend()
    return plotting.save(fig, out / "fig6_mohr_coulomb.png", fmt)
