"""The fabric tensor of the load-carrying bonds, per row (beyond the paper).

F_ij(r) = <n_i n_j> over the bonds of row r that carry load (f > the row's solver tolerance), n a
bond's unit vector from its site down to its support: n1 = (-cos t1, -sin t1), n2 = (cos t2, -sin t2).
With the fraction of a row's bonds that carry, it shows how the rollover, which unloads bonds, makes
the contact network anisotropic with depth. On the perfect lattice F = diag(cos^2 t, sin^2 t); on
every lattice F_xx + F_yy = 1.

Device: each site adds its carrying bonds to four per-row sums (count, nx^2, ny^2, nx ny); the row's
end stores them per pile. Host: ensemble ratios of those sums, errors by the delta method over piles.
"""

import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core import plotting
from ..stats.moments import VectorMoments, delta_method
from ..stats.variables import Var
from .base import Observable


class FabricObservable(Observable):
    name = "fabric"
    flag = "fabric"
    scene_keys = {"fabric": (False, bool, None, "true or false")}
    n_sums = 4  # per row: carrying bonds, sum of nx^2, ny^2, nx ny

    # ---- device ----

    def data_type(self, T):
        return _data_type()

    def hooks(self, T, plan, at):
        o = at.s

        @wp.func
        def site(c: at.SiteCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            a = sums
            if c.f1 > c.row.tolv:
                a[wp.static(o)] = a[wp.static(o)] + wp.float64(1.0)
                a[wp.static(o + 1)] = a[wp.static(o + 1)] + wp.float64(c.c1 * c.c1)
                a[wp.static(o + 2)] = a[wp.static(o + 2)] + wp.float64(c.s1 * c.s1)
                a[wp.static(o + 3)] = a[wp.static(o + 3)] + wp.float64(c.c1 * c.s1)
            if c.f2 > c.row.tolv:
                a[wp.static(o)] = a[wp.static(o)] + wp.float64(1.0)
                a[wp.static(o + 1)] = a[wp.static(o + 1)] + wp.float64(c.c2 * c.c2)
                a[wp.static(o + 2)] = a[wp.static(o + 2)] + wp.float64(c.s2 * c.s2)
                a[wp.static(o + 3)] = a[wp.static(o + 3)] - wp.float64(c.c2 * c.s2)
            return a, maxs

        @wp.func
        def row_end(rc: at.RowCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            for q in range(4):
                out.fabric.sums[rc.p, rc.r, q] = sums[wp.static(o) + q]

        return SimpleNamespace(site=site, row_end=row_end)

    # ---- host ----

    def allocate(self, b, used):
        d = _data_type()()
        d.sums = b.empty((b.P, b.M, 4), wp.float64, used)
        return d

    def read(self, data, b):
        return {"sums": data.sums.numpy()}

    def accumulator(self, scene):
        return FabricStats(scene.rows)

    def figures(self):
        return [(fig_fabric, ("fabric_xx", "fabric_yy", "carrying_fraction"))]


@functools.cache
def _data_type():
    @wp.struct
    class FabricData:
        sums: wp.array3d(dtype=wp.float64)  # (P, rows, 4): carrying bonds, sums of nx^2, ny^2, nx ny

    return FabricData


def _component(i):
    return lambda m: m[..., i] / m[..., 0]


def _carrying(m):
    return m[..., 0] / m[..., 4]


class FabricStats:
    """Per row, over piles: the sums of the carrying bonds' n n and their count, and the row's bonds."""

    name = "fabric"
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = ("m",)

    def __init__(self, rows: int):
        self.m = VectorMoments.zeros(rows, 5)

    def add(self, out) -> None:
        bonds = 2.0 * out.widths[..., None]
        self.m.add(np.concatenate([out.data["fabric"]["sums"], bonds], axis=-1))

    def merge(self, other: "FabricStats") -> "FabricStats":
        f = FabricStats(self.m.shape[0])
        f.m = self.m.merged(other.m)
        return f

    def variables(self) -> dict[str, Var]:
        mean, cov = self.m.mean(), self.m.cov_of_mean()
        out = {}
        with np.errstate(divide="ignore", invalid="ignore"):
            for i, name in enumerate(("xx", "yy", "xy"), start=1):
                v, se = delta_method(_component(i), mean, cov)
                out[f"fabric_{name}"] = Var(
                    ("row",),
                    v,
                )
                out[f"fabric_{name}_se"] = Var(("row",), se)
            v, se = delta_method(lambda m: (m[..., 2] - m[..., 1]) / m[..., 0], mean, cov)
            out["fabric_anisotropy"] = Var(("row",), v)
            out["fabric_anisotropy_se"] = Var(("row",), se)
            v, se = delta_method(_carrying, mean, cov)
            out["carrying_fraction"] = Var(("row",), v)
            out["carrying_fraction_se"] = Var(("row",), se)
        return out


def fig_fabric(plt, v, attrs, out, fmt="png"):
    """(a) the anisotropy F_yy - F_xx and (b) the carrying fraction against depth. F_xx = 1 - F_yy, so
    the two components drawn apart would mirror each other about 1/2 and overlap; their difference
    carries all of it."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    r = np.arange(1, len(v["fabric_xx"]) + 1)
    if "fabric_anisotropy" in v:
        an, an_se = v["fabric_anisotropy"], v.get("fabric_anisotropy_se")
    else:
        se = v.get("fabric_yy_se")
        an, an_se = 2 * v["fabric_yy"] - 1, None if se is None else 2 * se
    plotting.band(a, r, an, an_se, r"$F_{yy} - F_{xx}$")
    a.axhline(0, color="0.5", ls=":", lw=0.9)
    a.set_ylabel(r"$F_{yy} - F_{xx}$ ($F_{xx} + F_{yy} = 1$; 0: isotropic)")
    a.set_title(r"(a) anisotropy of $\langle n\,n \rangle$ over the carrying bonds")
    plotting.band(b, r, v["carrying_fraction"], v.get("carrying_fraction_se"), "bonds that carry", color="C2")
    b.set_ylabel("fraction of the row's bonds that carry")
    b.set_title("(b) bonds that carry load")
    for ax in (a, b):
        ax.set_xscale("log")
        ax.set_xlabel("depth (rows)")
    fig.suptitle(f"fabric of the load-carrying bonds: {plotting.title(attrs)}")
    fig.tight_layout()
    return plotting.save(fig, out / "fabric.png", fmt)
