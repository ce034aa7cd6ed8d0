"""Diagnostics: per row, the sites that roll and the fixpoint's sweep pairs; the largest residual and
the largest site force-balance error.

Device: each site adds 1 to the row's roll count where it pushes above tolerance and offers its
balance error (its bonds against its load, in the kernel's precision, relative to the row's largest
V) to the row's maximum; the row's end writes both and the sweep pairs, and where the plan re-angles
rolled grains, the row's re-angled sites and re-angling passes (what the fixpoint counted in the State's
ra_count, kernels/buffers.py).
"""

import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..model import ComponentKind, parts_of
from ..stats.moments import Moments, VectorMoments, delta_method
from ..stats.variables import Var
from .base import Observable


class DiagnosticsObservable(Observable):
    name = "diagnostics"
    flag = "diagnostics"
    n_sums = 1  # sites that roll
    n_maxs = 1  # the largest site balance error

    scene_keys = {"diagnostics": (True, bool, None, "true or false")}
    written = True
    paper = True

    def data_type(self, T):
        return _data_type()

    def hooks(self, T, plan, at):
        rollover = plan.rollover
        reangle = parts_of(plan).rollover.reangles

        @wp.func
        def site(c: at.SiteCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            a = sums
            b = maxs
            if wp.static(rollover):
                if c.Rs > c.row.tolv or c.Ls > c.row.tolv:
                    a[wp.static(at.s)] = a[wp.static(at.s)] + wp.float64(1.0)
            # in the kernel's precision: what float32 costs shows here
            bx = wp.abs(c.f2 * c.c2 - c.f1 * c.c1 - c.gx)
            if wp.static(at.tilted):
                # tilted links: the bonds carry V' (V with the links' vertical parts)
                by = wp.abs(c.f1 * c.s1 + c.f2 * c.s2 - c.vb)
            else:
                by = wp.abs(c.f1 * c.s1 + c.f2 * c.s2 - c.V)
            b[wp.static(at.m)] = wp.max(b[wp.static(at.m)], wp.float64(wp.max(bx, by) / c.row.vmax))
            return a, b

        @wp.func
        def row_end(rc: at.RowCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            out.diagnostics.rolled[rc.p, rc.r] = int(sums[wp.static(at.s)])
            out.diagnostics.iters[rc.p, rc.r] = rc.iters
            out.diagnostics.site_bal[rc.p] = wp.max(out.diagnostics.site_bal[rc.p], maxs[wp.static(at.m)])
            if wp.static(reangle):
                out.diagnostics.reangled[rc.p, rc.r] = st.ra_count[rc.p, 0]
                out.diagnostics.passes[rc.p, rc.r] = st.ra_count[rc.p, 1]

        return SimpleNamespace(site=site, row_end=row_end)

    def allocate(self, b, used):
        d = _data_type()()
        d.site_bal = b.empty(b.P, wp.float64, used)
        d.rolled = b.empty((b.P, b.M), wp.int32, used)
        d.iters = b.empty((b.P, b.M), wp.int32, used)
        on = used and parts_of(b.plan).rollover.reangles
        d.reangled = b.empty((b.P, b.M), wp.int32, on)
        d.passes = b.empty((b.P, b.M), wp.int32, on)
        return d

    def read(self, data, b):
        out = {"site_balance": data.site_bal.numpy(), "rolled": data.rolled.numpy(), "iterations": data.iters.numpy()}
        if parts_of(b.plan).rollover.reangles:
            out.update(reangled=data.reangled.numpy(), reangle_passes=data.passes.numpy())
        return out

    def accumulator(self, scene):
        return DiagnosticStats(scene.rows, reangle=scene.chosen()[ComponentKind.ROLLOVER].reangles)


@functools.cache
def _data_type():
    @wp.struct
    class DiagnosticsData:
        site_bal: wp.array(dtype=wp.float64)  # (P,) largest site balance error over the pile
        rolled: wp.array2d(dtype=wp.int32)  # (P, rows)
        iters: wp.array2d(dtype=wp.int32)
        reangled: wp.array2d(dtype=wp.int32)  # (P, rows) where the plan re-angles: sites re-angled
        passes: wp.array2d(dtype=wp.int32)  # re-angling passes that re-angled any

    return DiagnosticsData


def fraction_se(m: VectorMoments) -> np.ndarray:
    """The standard error over piles of sum(a) / sum(b), m the per-pile moments of (a, b): delta method."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return delta_method(lambda x: x[..., 0] / x[..., 1], m.mean(), m.cov_of_mean())[1]


class DiagnosticStats:
    """Fraction of sites that roll per row, fixpoint sweep pairs per row, largest residual."""

    name = "diagnostics"
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = ("rolled", "sites", "iters", "iters_max", "residual_max", "site_balance_max", "rolled_m")

    def __init__(self, rows: int, reangle: bool = False):
        self.reangle = reangle
        if reangle:
            # the re-angling rule's counts are saved in a shard too
            self.state_fields = DiagnosticStats.state_fields + ("reangled", "passes", "reangled_m")
            self.reangled = np.zeros(rows)
            self.passes = Moments.zeros(rows)
            self.reangled_m = VectorMoments.zeros(rows, 2)
        self.rolled = np.zeros(rows)
        self.sites = np.zeros(rows)
        self.iters = Moments.zeros(rows)
        self.iters_max = np.zeros(rows, dtype=np.int64)
        # per pile and row: (sites that roll, sites), whose covariance gives the fraction's error over piles
        self.rolled_m = VectorMoments.zeros(rows, 2)
        self.residual_max = 0.0
        self.site_balance_max = 0.0

    def add(self, out) -> None:
        mine = out.data["diagnostics"]
        self.site_balance_max = max(self.site_balance_max, float(mine["site_balance"].max()))
        self.rolled += mine["rolled"].sum(axis=0)
        self.sites += out.widths.sum(axis=0)
        self.rolled_m.add(np.stack([mine["rolled"], out.widths], axis=-1))
        self.iters.add(mine["iterations"])
        self.iters_max = np.maximum(self.iters_max, mine["iterations"].max(axis=0))
        self.residual_max = max(self.residual_max, float(out.res_max.max()))
        if self.reangle:
            self.reangled += mine["reangled"].sum(axis=0)
            self.passes.add(mine["reangle_passes"])
            self.reangled_m.add(np.stack([mine["reangled"], out.widths], axis=-1))

    def merge(self, other: "DiagnosticStats") -> "DiagnosticStats":
        m = DiagnosticStats(len(self.rolled), self.reangle)
        if self.reangle:
            m.reangled = self.reangled + other.reangled
            m.passes = self.passes.merged(other.passes)
            m.reangled_m = self.reangled_m.merged(other.reangled_m)
        m.rolled = self.rolled + other.rolled
        m.sites = self.sites + other.sites
        m.iters = self.iters.merged(other.iters)
        m.rolled_m = self.rolled_m.merged(other.rolled_m)
        m.iters_max = np.maximum(self.iters_max, other.iters_max)
        m.residual_max = max(self.residual_max, other.residual_max)
        m.site_balance_max = max(self.site_balance_max, other.site_balance_max)
        return m

    def variables(self) -> dict[str, Var]:
        return {**self._variables(), **(self._reangle_variables() if self.reangle else {})}

    def _reangle_variables(self) -> dict[str, Var]:
        return {
            "reangled_fraction": Var(
                ("row",),
                self.reangled / np.maximum(self.sites, 1),
            ),
            "reangled_fraction_se": Var(("row",), fraction_se(self.reangled_m)),
            "reangle_passes_mean": Var(
                ("row",),
                self.passes.mean(),
            ),
            "reangle_passes_mean_se": Var(("row",), self.passes.stderr()),
        }

    def _variables(self) -> dict[str, Var]:
        return {
            "rolling_fraction": Var(
                ("row",),
                self.rolled / np.maximum(self.sites, 1),
            ),
            "rolling_fraction_se": Var(("row",), fraction_se(self.rolled_m)),
            "iterations_mean": Var(("row",), self.iters.mean()),
            "iterations_mean_se": Var(("row",), self.iters.stderr()),
            "iterations_max": Var(("row",), self.iters_max),
            "residual_max": Var(
                (),
                np.float64(self.residual_max),
            ),
            "site_balance_max": Var(
                (),
                np.float64(self.site_balance_max),
            ),
        }
