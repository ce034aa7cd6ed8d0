"""The floor: the bottom row's forces on the floor by position, and the whole pile's balance.

Device: on the bottom row each site writes its net loads (f_x = F_x, f_y = V); the host bins them by
x = k / 2 over the ensemble (absent sites count as zero force) and checks each pile's total against
its weight.
"""

import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core import plotting
from ..stats.exact import cov_of_means, exact_mean
from ..stats.moments import Moments, _pad
from ..stats.variables import Var
from .base import Observable


class FloorObservable(Observable):
    name = "floor"

    flag = "floor"
    scene_keys = {"floor": (True, bool, None, "true or false")}
    written = True
    paper = True

    def figures(self):
        return [(fig_floor, ("floor_fx", "floor_fy", "x"))]

    measured = True

    def special_rows(self, params):
        return {params.rows - 1}

    def data_type(self, T):
        return _data_type(T)

    def hooks(self, T, plan, at):

        @wp.func
        def site(c: at.SiteCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            if c.row.last == 1:
                out.floor.fx[c.row.p, c.s] = c.gx
                if wp.static(at.tilted):
                    # tilted links: the vertical load the bonds carry to the floor
                    out.floor.v[c.row.p, c.s] = c.vb
                else:
                    out.floor.v[c.row.p, c.s] = c.V
            return sums, maxs

        return SimpleNamespace(site=site)

    def allocate(self, b, used):
        d = _data_type(b.T)()
        d.fx = b.empty((b.P, b.cap), b.T, used)
        d.v = b.empty((b.P, b.cap), b.T, used)
        return d

    def read(self, data, b):
        return {"fx": data.fx.numpy().astype(np.float64), "v": data.v.numpy().astype(np.float64)}

    def accumulator(self, scene):
        W = scene.weight if scene.weight_effect else 0.0
        top = 0.0
        if scene.geometry == "layer" and scene.layer_load != "none":
            top = scene.layer_load_value * (scene.layer_width if scene.layer_load == "uniform" else 1)
        return FloorStats(scene.rows, W, top)

    def coords(self, acc, scene):
        return {"x": acc.x}


@functools.cache
def _data_type(T):
    @wp.struct
    class FloorData:
        fx: wp.array2d(dtype=T)  # (P, capacity): the bottom row's F_x, zero elsewhere
        v: wp.array2d(dtype=T)  # and its V

    return FloorData


class FloorStats:
    """Bottom-row floor forces by position x = k / 2: f_x = F_x, f_y = -F_y (= V), and V of present grains.

    f_x and f_y are means over piles with an absent site counting as zero force; V is the mean load of
    the grains present at x (its count gives the occupancy). Bins are the bottom row's sites.
    """

    name = "floor"
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = ("k_lo", "n_piles", "fx", "fy", "v_count", "balance_max")
    spans = {"fx": 0, "fy": 0, "v_count": 0}  # axes that grow as piles come (a pile's span of x)

    def __init__(self, rows: int, weight: float, top_load: float = 0.0):
        self.parity = (rows - 1) % 2
        self.weight = weight  # W of every grain (0 without the weight effect)
        self.top_load = top_load  # total load put on the top row (layer)
        self.k_lo = 0  # k of bin 0; bins step by 2 in k
        self.n_piles = 0
        self.fx = Moments.zeros(0)
        self.fy = Moments.zeros(0)
        self.v_count = np.zeros(0, dtype=np.int64)  # grains present at x; fy's sums are those of their V
        self.balance_max = 0.0  # largest |floor force sum - (0, -N W)| / (N W) over piles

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
        floor_fx, floor_v = out.data["floor"]["fx"], out.data["floor"]["v"]
        P, cap = floor_v.shape
        row = len(out.widths[0]) - 1
        slots = np.arange(cap)
        present = (slots[None, :] >= out.bottom_s0[:, None]) & (
            slots[None, :] < (out.bottom_s0 + out.bottom_n)[:, None]
        )
        k_all = out.slot_k(slots, row)
        used = present.any(axis=0)
        k_lo, k_hi = int(k_all[used].min()), int(k_all[used].max())
        self._grow(k_lo, k_hi)
        sel = slice(int(np.flatnonzero(used)[0]), int(np.flatnonzero(used)[-1]) + 1)
        i0 = (k_lo - self.k_lo) // 2
        idx = (slice(i0, i0 + sel.stop - sel.start),)
        fx = np.where(present, floor_fx, 0.0)[:, sel]
        v = np.where(present, floor_v, 0.0)[:, sel]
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

    def occupancy_se(self) -> np.ndarray:
        """sqrt(p (1 - p) / (n - 1)): the error over piles of a mean of 0/1 per pile, as Moments.stderr."""
        n = self.n_piles
        p = self.v_count / max(n, 1)
        return np.sqrt(p * (1 - p) / (n - 1)) if n >= 2 else np.full(p.shape, np.nan)

    def variables(self) -> dict[str, Var]:
        v, v_se = self.v_mean()
        return {
            "floor_fx": Var(("x",), self.fx.mean()),
            "floor_fx_se": Var(("x",), self.fx.stderr()),
            "floor_fy": Var(("x",), self.fy.mean()),
            "floor_fy_se": Var(("x",), self.fy.stderr()),
            "floor_v": Var(("x",), v),
            "floor_v_se": Var(("x",), v_se),
            "floor_occupancy": Var(
                ("x",),
                self.v_count / max(self.n_piles, 1),
            ),
            "floor_occupancy_se": Var(("x",), self.occupancy_se()),
            "floor_balance_max": Var(
                (),
                np.float64(self.balance_max),
            ),
        }


# ---- its figure for `granwarp report` (report.py draws it where a summary has the variables it needs) ----


def fig_floor(plt, v, attrs, out, fmt="png"):
    x = v["x"]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    plotting.band(ax, x, v["floor_fy"], v.get("floor_fy_se"), r"$f_y$")
    plotting.band(ax, x, v["floor_fx"], v.get("floor_fx_se"), r"$f_x$")
    where = plotting.across(ax, attrs, (int(attrs["rows"]) - 1) / 2, lo=-0.5)
    ax.set_xlabel("x (grain diameters)")
    ax.set_ylabel("floor force per site (W)")
    ax.set_title(f"floor forces across the base; {where}\n{plotting.title(attrs)}")
    ax.legend()
    return plotting.save(fig, out / "floor_forces.png", fmt)
