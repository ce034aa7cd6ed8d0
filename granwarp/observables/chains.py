"""Force chains: per row, the bonds whose force exceeds c times the row's mean bond force, and those
emitted by the inner region.

Device: a second site pass (kernels/observers.py), once the row's total bond force is known: each site counts
its strong bonds, into the row's total and, for an inner site, the inner count.
"""

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core import plotting
from ..stats.moments import Moments, VectorMoments, delta_method
from ..stats.variables import Var
from .base import Observable


class ChainsObservable(Observable):
    name = "chains"

    flag = "chains"
    scene_keys = {
        "chains": (False, bool, None, "true or false"),
        "chain_factor": (4.0, float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0"),
    }
    written = True
    paper = True

    def summary_attrs(self, scene):
        return {"chain_factor": np.float64(scene.option("chain_factor"))}

    def figures(self):
        return [(fig_pile, ("net_row", "net_k", "net_f1", "net_f2", "net_pile"))]

    n_sums2 = 2  # strong bonds of the row, of its inner sites
    reads_row_forces = True

    def data_type(self, T):
        return _data_type(T)

    def hooks(self, T, plan, at):
        o = at.s2

        @wp.func
        def site2(c: at.SiteCtx, m: at.Model, st: at.State, out: at.Outputs, sums2: at.vecS2):
            a = sums2
            threshold = out.chains.factor * c.row.total_f / T(2 * c.row.n)
            strong = int(0)
            if c.f1 > threshold:
                strong = strong + 1
            if c.f2 > threshold:
                strong = strong + 1
            a[wp.static(o)] = a[wp.static(o)] + wp.float64(strong)
            if c.inner == 1:
                a[wp.static(o + 1)] = a[wp.static(o + 1)] + wp.float64(strong)
            return a

        @wp.func
        def row_end2(rc: at.RowCtx, m: at.Model, st: at.State, out: at.Outputs, sums2: at.vecS2):
            out.chains.counts[rc.p, rc.r, 0] = int(sums2[wp.static(o)])
            out.chains.counts[rc.p, rc.r, 1] = int(sums2[wp.static(o + 1)])

        return SimpleNamespace(site2=site2, row_end2=row_end2)

    def allocate(self, b, used):
        d = _data_type(b.T)()
        d.factor = b.T(self.option(b.params, "chain_factor"))
        d.counts = b.empty((b.P, b.M, 2), wp.int32, used)
        return d

    def read(self, data, b):
        return {"counts": data.counts.numpy()}

    def accumulator(self, scene):
        return ChainStats(scene.rows, scene.option("chain_factor"), scene.geometry)


@functools.cache
def _data_type(T):
    @wp.struct
    class ChainsData:
        factor: T  # c: a chain bond carries more than c x its row's mean
        counts: wp.array3d(dtype=wp.int32)  # (P, rows, 2): chain bonds, and those of inner sites

    return ChainsData


class ChainStats:
    """Force chains: bonds of row r whose force exceeds c times the mean bond force of row r."""

    name = "chains"
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = ("m", "sites", "inner_sites", "totals")

    def __init__(self, rows: int, factor: float, geometry: str = "pile"):
        self.factor = factor
        self.geometry = geometry
        self.m = Moments.zeros((rows, 2))
        self.sites = 0.0
        self.inner_sites = 0.0
        # per pile: (chain bonds, of inner sites, sites, inner sites), for the fractions' errors over piles
        self.totals = VectorMoments.zeros((), 4)

    def add(self, out) -> None:
        self.m.add(out.data["chains"]["counts"])
        self.sites += float(out.widths.sum())
        rows = out.widths.shape[1]
        inner = np.minimum(np.arange(1, rows + 1)[None, :], out.widths) if self.geometry == "pile" else out.widths
        self.inner_sites += float(inner.sum())
        counts = out.data["chains"]["counts"].sum(axis=1)
        self.totals.add(np.stack([counts[:, 0], counts[:, 1], out.widths.sum(axis=1), inner.sum(axis=1)], axis=-1))

    def merge(self, other: "ChainStats") -> "ChainStats":
        c = ChainStats(self.m.shape[0], self.factor, self.geometry)
        c.m = self.m.merged(other.m)
        c.sites = self.sites + other.sites
        c.inner_sites = self.inner_sites + other.inner_sites
        c.totals = self.totals.merged(other.totals)
        return c

    def inner_fraction(self) -> float:
        total = self.m.s1[:, 0].sum()
        return float(self.m.s1[:, 1].sum() / total) if total else float("nan")

    def variables(self) -> dict[str, Var]:
        mean, se = self.m.mean(), self.m.stderr()
        return {
            "chain_bonds": Var(("row",), mean[:, 0]),
            "chain_bonds_se": Var(("row",), se[:, 0]),
            "chain_bonds_inner": Var(("row",), mean[:, 1]),
            "chain_bonds_inner_se": Var(("row",), se[:, 1]),
            "chain_inner_fraction": Var(
                (),
                np.float64(self.inner_fraction()),
            ),
            "chain_inner_fraction_se": Var((), self._fraction_se(1, 0)),
            "inner_site_fraction": Var(
                (),
                np.float64(self.inner_sites / max(self.sites, 1)),
            ),
            "inner_site_fraction_se": Var((), self._fraction_se(3, 2)),
        }

    def _fraction_se(self, num: int, den: int) -> np.float64:
        with np.errstate(divide="ignore", invalid="ignore"):
            _, se = delta_method(lambda x: x[..., num] / x[..., den], self.totals.mean(), self.totals.cov_of_mean())
        return np.float64(se)


# ---- its figure for `granwarp report` (report.py draws it where a summary has the variables it needs) ----


def fig_pile(plt, v, attrs, out, fmt="png"):
    """The pile with its chains (Fig. 2): bonds coloured by force over their row's mean, chains in black."""
    from matplotlib.collections import LineCollection

    sel = v["net_pile"] == v["net_pile"].min()
    r, k, f1, f2 = v["net_row"][sel], v["net_k"][sel], v["net_f1"][sel], v["net_f2"][sel]
    M = int(r.max()) + 1
    theta_mean = float(attrs.get("theta_mean_rad", math.pi / 4))
    h = math.tan(theta_mean) / 2
    rowsum = np.bincount(r, weights=f1 + f2, minlength=M)
    rowcnt = np.bincount(r, minlength=M) * 2
    mean = (rowsum / np.maximum(rowcnt, 1))[r]
    c = float(attrs.get("chain_factor", 4.0))
    x0, y0 = k / 2, -r * h
    segs, rel = [], []
    for dx, f in ((-0.5, f1), (0.5, f2)):
        segs.append(np.stack([np.stack([x0, y0], -1), np.stack([x0 + dx, y0 - h], -1)], 1))
        rel.append(f / mean)
    segs, rel = np.concatenate(segs), np.concatenate(rel)
    fig, ax = plt.subplots(figsize=(10, min(14.0, 10 * (M * h) / max(1.0, (k.max() - k.min()) / 2) + 1.5)))
    weak = rel <= c
    lc = LineCollection(segs[weak], array=np.clip(rel[weak], 0, c), cmap="viridis", linewidths=0.3)
    ax.add_collection(lc)
    ax.add_collection(LineCollection(segs[~weak], colors="black", linewidths=1.2))
    ax.plot([-M / 2, 0, M / 2], [-M * h, 0, -M * h], color="red", lw=0.6, ls="--", label="inner region $|x| = r/2$")
    ax.set_xlim(k.min() / 2 - 1, k.max() / 2 + 1)
    ax.set_ylim(-(M + 1) * h, h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (grain diameters)")
    ax.set_ylabel("y (grain diameters)")
    fig.colorbar(lc, ax=ax, shrink=0.6, label="bond force / row mean")
    ax.set_title(
        f"pile {int(v['net_pile'].min())} of {attrs['scene_name']}: chains (black) are bonds above "
        f"{c:g} x their row's mean"
    )
    ax.legend(loc="lower right")
    return plotting.save(fig, out / "fig2_pile_chains.png", fmt)
