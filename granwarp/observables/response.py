"""The response to a point force: how an extra force on one site spreads with depth (beyond the paper).

Each pile is solved once unperturbed and once per force magnitude dF of the scene's [response]
section, all as entries of the same batch: the random field is keyed by the pile index, so every
solution of a pile sees the same angles (and q's), and the difference of the loads is the response,
not noise. At each measured depth the response is, site by site, dV = V(dF) - V(0) and
dAx = Ax(dF) - Ax(0), the vertical and horizontal loads a site receives (absent sites carry 0).

Reported, per force and depth: the mean response profiles and their standard errors, their pile-to-pile
spread, the total (which equals the applied force's components: vertical and horizontal force
balance), the centre and the width (second moment) of dV, the two largest peaks of the mean dV on
either side of its centre, the fraction of piles whose rolling pattern changed above the depth, and
how far dV / dF departs from that of the smallest force (the linear regime). Across depths: the
width's power law, width ~ (depth below the force)^a (diffusive a = 1/2, propagative a = 1).

Device (ResponseObservable): at the start of the force's row the extra force, force_scale[p] x (ux, uy),
is added to the site's load, A += (dFx, -dFy) in the SPEC's sign (V += dFy, Ax += dFx), before the row
is solved; at each measured depth every site keeps its V and Ax (what it receives from above, before
pushes). A pile entry with force_scale 0 is the unperturbed pile. The statistics sum exactly
(exact.py), so a result does not depend on batches or workers.
"""

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core.plan import ERR_FORCE_SITE, slots_per_row
from ..model import ComponentKind
from ..stats.exact import ExactSum, row_sums
from ..stats.moments import Moments, VectorMoments, delta_method
from ..stats.variables import Var
from . import response_derived as rd
from .base import Observable
from .response_derived import _centre, _half_distance, _width

EDGE_BAND = 0.4  # the outer band of the light cone |x - x0| <= t / 2 where the propagating peaks run


class ResponseObservable(Observable):
    name = "response"
    flag = "response"
    needs = ("diagnostics",)  # its statistics read the rolling counts (whether rolling changed)
    measured = True
    uses_depths = True
    section = "response"
    section_keys = {
        "forces": (
            (),
            list,
            lambda v: (
                1 <= len(v) <= 8
                and all(
                    isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f) and f > 0 for f in v
                )
            ),
            "a list of 1 to 8 finite numbers > 0 (force magnitudes in units of W)",
        ),
        "angle_deg": (
            0.0,
            float,
            lambda v: math.isfinite(v) and -90 < v < 90,
            "a number of degrees strictly between -90 and 90 (from the vertical)",
        ),
        "depth": (1, int, lambda v: v >= 1, "an integer >= 1 (rows from the top)"),
        "x": (
            0.0,
            float,
            lambda v: math.isfinite(v) and (2 * v) == int(2 * v),
            "a multiple of 0.5 (a site's x = k / 2)",
        ),
    }

    def section_values(self, c, ctx):
        problems = ctx.problems
        got = super().section_values(c, ctx)
        forces, angle, depth, x = (got[f"response.{k}"] for k in ("forces", "angle_deg", "depth", "x"))
        if "response" in ctx.data and "forces" not in (ctx.data.get("response") or {}):
            problems.append("response.forces: missing (a list of force magnitudes > 0, in units of W)")
        if ctx.model == "q" and angle != 0.0:
            problems.append("response.angle_deg: the q-model is scalar: only a vertical force (0)")
        if forces and ctx.rows is not None:
            problems += _placement_problems(ctx, depth, x)
        return {**got, "response.forces": tuple(float(f) for f in forces)}

    def section_dict(self, scene):
        d = super().section_dict(scene)
        return {**d, "forces": list(d["forces"])} if d["forces"] else {}

    def special_rows(self, params):
        return set(params.depths) | {params.option("force_row", -1)}

    def data_type(self, T):
        return _data_type(T)

    def hooks(self, T, plan, at):
        periodic = plan.geometry == "layer"

        @wp.func
        def row_start(
            p: int, r: int, par: int, cur: int, s0: int, n: int, m: at.Model, st: at.State, out: at.Outputs
        ) -> int:
            if r != out.response.row:
                return 0
            # the slot of lattice k (the inverse of lattice.slot_k)
            s = int(0)
            if wp.static(periodic):
                s = (out.response.k - par) // 2
            else:
                s = (out.response.k + m.cap - par) // 2
            if s < s0 or s >= s0 + n:
                return ERR_FORCE_SITE
            dF = T(out.response.scale[p])
            st.V[p, cur + s] = st.V[p, cur + s] + dF * out.response.uy
            st.Ax[p, cur + s] = st.Ax[p, cur + s] + dF * out.response.ux
            return 0

        @wp.func
        def site(c: at.SiteCtx, m: at.Model, st: at.State, out: at.Outputs, sums: at.vecS, maxs: at.vecM):
            rc = c.row
            if rc.d >= 0:
                out.response.V[rc.p, rc.d, c.s] = wp.float64(c.V)
                out.response.Ax[rc.p, rc.d, c.s] = wp.float64(st.Ax[rc.p, rc.cur + c.s])
            return sums, maxs

        return SimpleNamespace(row_start=row_start, site=site)

    def allocate(self, b, used):
        d = _data_type(b.T)()
        opt = b.params.option
        d.row, d.k = opt("force_row", -1), opt("force_k", 0)
        d.ux, d.uy = b.T(opt("force_ux", 0.0)), b.T(opt("force_uy", 1.0))
        if used:
            if b.force_scale is None or len(b.force_scale) != b.P:
                raise ValueError("a response plan needs force_scale, one per pile entry")
            d.scale = b.array(np.asarray(b.force_scale, dtype=np.float64), wp.float64)
        else:
            d.scale = b.empty(1, wp.float64, False)
        d.V = b.empty((b.P, b.D, b.cap), wp.float64, used)
        d.Ax = b.empty((b.P, b.D, b.cap), wp.float64, used)
        return d

    def read(self, data, b):
        return {"V": data.V.numpy(), "Ax": data.Ax.numpy()}

    def accumulator(self, scene):
        cap0 = slots_per_row(
            scene.geometry,
            scene.rows,
            scene.layer_width,
            scene.chosen()[ComponentKind.ROLLOVER].widening(scene.component),
        )
        opt = scene.option
        return ResponseStats(
            opt("response.forces"),
            scene.measured_depths,
            opt("response.depth"),
            opt("response.x"),
            opt("response.angle_deg"),
            -cap0 if scene.geometry == "pile" else 0,
            1,
        )


def _placement_problems(ctx, depth: int, x: float) -> list[str]:
    """Where the force may act: above the bottom row and every measured depth, on a site of its row."""
    problems = []
    rows, is_layer, width = ctx.rows, ctx.geometry == "layer", ctx.layer_width
    r = depth - 1
    k = int(2 * x)
    measured = ctx.depths or [rows]
    if depth >= rows:
        problems.append(f"response.depth: must be above the bottom row, in 1 .. {rows - 1}, got {depth}")
    elif any(d <= depth for d in measured):
        problems.append(
            f"observables.depths: the response is measured below its force: every depth must "
            f"exceed response.depth ({depth}), got {measured!r}"
        )
    if (k - r) % 2:
        problems.append(
            f"response.x: row {depth} has sites at x = {'integers' if r % 2 == 0 else 'half-integers'}"
            f" (k = 2 x has the parity of depth - 1), got {x!r}"
        )
    elif is_layer and width >= 3 and not 0 <= k < 2 * width:
        problems.append(f"response.x: must be in 0 .. {width - 0.5} (the layer's width), got {x!r}")
    elif not is_layer and abs(k) > r:
        problems.append(
            f"response.x: row {depth} of a pile has sites at |x| <= {r / 2:g} (its inner region, "
            f"which every pile has), got {x!r}"
        )
    return problems


@functools.cache
def _data_type(T):
    @wp.struct
    class ResponseData:
        row: int  # the extra force's row, its site's k, its direction
        k: int
        ux: T
        uy: T
        scale: wp.array(dtype=wp.float64)  # per pile entry: the force's magnitude (0: none)
        V: wp.array3d(dtype=wp.float64)  # (P, depth, slot): the loads V and Ax at the depths
        Ax: wp.array3d(dtype=wp.float64)

    return ResponseData


class ResponseStats:
    """Mergeable statistics of the response (exact sums: the same for any split of the piles)."""

    name = "response"
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = (
        "k_lo",
        "fy",
        "fx",
        "totals",
        "shape_m",
        "half_m",
        "edge",
        "changed",
        "balance_max",
        "n_piles",
        "group_n",
        "group_fy",
        "group_shape",
        "group_half",
    )
    spans = {"fy": 2, "fx": 2, "group_fy": 3}  # axes that grow as piles come (a pile's span of x)

    def __init__(self, forces, depths, force_depth: int, x0: float, angle_deg: float, k_lo: int, nk: int):
        self.forces = np.asarray(forces, dtype=np.float64)
        self.depths = tuple(depths)  # 1-based, like observables.depths
        self.force_depth = force_depth
        self.x0 = x0
        self.angle_deg = angle_deg
        J, D = len(self.forces), len(self.depths)
        self.k_lo = k_lo  # k of grid column 0 (the grid steps by 1 in k)
        self.fy = Moments.zeros((J, D, nk))
        self.fx = Moments.zeros((J, D, nk))
        self.totals = Moments.zeros((J, D, 2))
        self.shape_m = VectorMoments.zeros((J, D), 3)  # per pile: sum dV, sum (x - x0) dV, sum (x - x0)^2 dV
        self.half_m = VectorMoments.zeros((J, D), 6)  # the same over x < x0, then over x > x0
        self.edge = Moments.zeros((J, D))  # per pile: sum of dV / dF over |x - x0| >= EDGE_BAND t
        self.changed = np.zeros((J, D), dtype=np.int64)
        self.balance_max = 0.0
        self.n_piles = 0
        # the bootstrap's groups (response_derived.GROUPS, pile p in group p mod GROUPS): each group's
        # pile count and exact sums of dV and of the profile's moments
        G = rd.GROUPS
        self.group_n = np.zeros(G, dtype=np.int64)
        self.group_fy = ExactSum((G, J, D, nk))
        self.group_shape = ExactSum((G, J, D, 3))
        self.group_half = ExactSum((G, J, D, 6))

    @property
    def x(self) -> np.ndarray:
        return (self.k_lo + np.arange(self.fy.shape[2])) / 2.0

    def _fit_grid(self, k_lo: int, nk: int) -> None:
        have = self.fy.shape[2]
        before = max(0, self.k_lo - k_lo)
        after = max(0, (k_lo + nk) - (self.k_lo + have))
        if before or after:
            for m in (self.fy, self.fx):
                m.pad(2, before, after)
            self.group_fy.pad(3, before, after)
            self.k_lo -= before

    def add(self, out) -> None:
        """out: a batch of (J + 1) x P entries, the unperturbed piles first, then each force's."""
        J = len(self.forces)
        P = len(out.pile_ids) // (J + 1)
        cap = out.capacity
        D = len(self.depths)
        slots = np.arange(cap)
        k = np.stack([out.slot_k(slots, d - 1) for d in self.depths])  # (D, cap)
        k_lo = int(k.min())
        nk = int(k.max()) - k_lo + 1
        self._fit_grid(k_lo, nk)
        i0 = k_lo - self.k_lo
        cols = k - k_lo  # (D, cap) grid columns
        V = out.data["response"]["V"].reshape(J + 1, P, D, cap)
        A = out.data["response"]["Ax"].reshape(J + 1, P, D, cap)
        dV = V[1:] - V[:1]  # (J, P, D, cap)
        dA = A[1:] - A[:1]
        grid_v = np.zeros((P, J, D, nk))
        grid_a = np.zeros((P, J, D, nk))
        for d in range(D):
            grid_v[:, :, d, cols[d]] = np.moveaxis(dV[:, :, d], 0, 1)
            grid_a[:, :, d, cols[d]] = np.moveaxis(dA[:, :, d], 0, 1)
        sl = (slice(None), slice(None), slice(i0, i0 + nk))
        for mom, g in ((self.fy, grid_v), (self.fx, grid_a)):
            part = Moments.zeros(g.shape[1:])
            part.add(g)
            mom.S1.iadd(part.S1, sl)
            mom.S2.iadd(part.S2, sl)
            mom.n += P
        # per pile: totals and the profile's moments, each summed exactly (exact.row_sums)
        xr = (k / 2.0 - self.x0)[None, None]  # (1, 1, D, cap)
        flat = lambda a: a.reshape(-1, cap)  # noqa: E731
        tv = row_sums(flat(dV)).reshape(J, P, D)
        ta = row_sums(flat(dA)).reshape(J, P, D)
        m1 = row_sums(flat(dV * xr)).reshape(J, P, D)
        m2 = row_sums(flat(dV * xr * xr)).reshape(J, P, D)
        self.totals.add(np.moveaxis(np.stack([tv, ta], -1), 1, 0))
        self.shape_m.add(np.moveaxis(np.stack([tv, m1, m2], -1), 1, 0))
        halves = []
        for side in (xr < 0, xr > 0):
            part = np.where(side, dV, 0.0)
            halves += [row_sums(flat(part * xr**i)).reshape(J, P, D) for i in range(3)]
        self.half_m.add(np.moveaxis(np.stack(halves, -1), 1, 0))
        self._add_groups(np.asarray(out.pile_ids[:P]), grid_v, sl, np.stack([tv, m1, m2], -1), np.stack(halves, -1))
        # the share of the vertical force in the outer band of the light cone, |x - x0| >= 0.4 t
        t = (np.asarray(self.depths) - self.force_depth).astype(np.float64)[None, None, :, None]
        edge = np.where(np.abs(xr) >= EDGE_BAND * t, dV, 0.0)
        self.edge.add(np.moveaxis(row_sums(flat(edge)).reshape(J, P, D), 1, 0) / self.forces[None, :, None])
        phi = math.radians(self.angle_deg)
        F = self.forces[:, None, None]
        err = np.maximum(np.abs(tv - F * math.cos(phi)), np.abs(ta - F * math.sin(phi))) / F
        self.balance_max = max(self.balance_max, float(err.max()))
        # a changed rolling pattern: a row above the depth (below the force) with another count of
        # rolling sites or another width than the unperturbed pile's
        rolled = out.data["diagnostics"]["rolled"].reshape(J + 1, P, -1)
        widths = out.widths.reshape(J + 1, P, -1)
        diff = (rolled[1:] != rolled[:1]) | (widths[1:] != widths[:1])  # (J, P, rows)
        for d, depth in enumerate(self.depths):
            self.changed[:, d] += diff[:, :, :depth].any(axis=2).sum(axis=1)
        self.n_piles += P

    def _add_groups(self, pids, grid_v, sl, shape, half) -> None:
        """Each group's sums (grid_v: (P, J, D, nk) at the grid's slice sl; shape, half: (J, P, D, k))."""
        groups = pids % rd.GROUPS
        for g in np.unique(groups):
            sel = groups == g
            self.group_n[g] += int(sel.sum())
            for acc, part, index in (
                (self.group_fy, grid_v[sel], (int(g), *sl)),
                (self.group_shape, np.moveaxis(shape[:, sel], 1, 0), (int(g),)),
                (self.group_half, np.moveaxis(half[:, sel], 1, 0), (int(g),)),
            ):
                e = ExactSum(part.shape[1:])
                e.add(part)
                acc.iadd(e, index)

    def merge(self, other: "ResponseStats") -> "ResponseStats":
        m = ResponseStats(
            self.forces, self.depths, self.force_depth, self.x0, self.angle_deg, self.k_lo, self.fy.shape[2]
        )
        for src in (self, other):
            nk = src.fy.shape[2]
            m._fit_grid(src.k_lo, nk)
            i0 = src.k_lo - m.k_lo
            sl = (slice(None), slice(None), slice(i0, i0 + nk))
            for mine, theirs in ((m.fy, src.fy), (m.fx, src.fx)):
                mine.S1.iadd(theirs.S1, sl)
                mine.S2.iadd(theirs.S2, sl)
        m.fy.n = m.fx.n = self.fy.n + other.fy.n
        m.totals = self.totals.merged(other.totals)
        m.shape_m = self.shape_m.merged(other.shape_m)
        m.half_m = self.half_m.merged(other.half_m)
        m.edge = self.edge.merged(other.edge)
        m.changed = self.changed + other.changed
        for src in (self, other):
            i0 = src.k_lo - m.k_lo
            m.group_fy.iadd(src.group_fy, (slice(None), slice(None), slice(None), slice(i0, i0 + src.fy.shape[2])))
            m.group_shape.iadd(src.group_shape)
            m.group_half.iadd(src.group_half)
        m.group_n = self.group_n + other.group_n
        m.balance_max = max(self.balance_max, other.balance_max)
        m.n_piles = self.n_piles + other.n_piles
        return m

    # ---- derived quantities ----------------------------------------------------------------------

    def centre_width(self):
        with np.errstate(divide="ignore", invalid="ignore"):
            mean, cov = self.shape_m.mean(), self.shape_m.cov_of_mean()
            return delta_method(_centre, mean, cov), delta_method(_width, mean, cov)

    def half_distance(self):
        """(distance, se) per (force, depth): each half's (x < x0, x > x0) centroid distance from x0,
        averaged over the two halves, by the delta method."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return delta_method(_half_distance, self.half_m.mean(), self.half_m.cov_of_mean())

    def context(self) -> rd.Context:
        t = np.asarray(self.depths, dtype=np.float64) - self.force_depth
        return rd.Context(self.x, self.x0, self.forces, t)

    def peak_height(self) -> tuple[np.ndarray, np.ndarray]:
        """(height, se) per (force, depth): the two peaks' mean dV / dF, averaged (a peak that keeps its
        weight and broadens as t^b falls as t^-b); se from the two sites' errors."""
        return rd.peak_height(self.fy.mean(), self.peaks(), self.context(), self.fy.stderr())

    def peaks(self) -> np.ndarray:
        """(force, depth, 2): x of the largest mean dV left and right of the profile's centre."""
        (c, _), _ = self.centre_width()
        return rd.peaks(self.fy.mean(), c, self.context())

    def nonlinearity(self) -> np.ndarray:
        """(force, depth): sum |<dV>_j / dF_j - <dV>_0 / dF_0| / sum |<dV>_0 / dF_0| (0 for the smallest force)."""
        return rd.nonlinearity(self.fy.mean(), self.forces)

    def exponent(self, y: np.ndarray, se: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per force: the slope a of log y = a log(depth - force depth) + b, weighted by y's errors,
        and its standard error (NaN with fewer than two usable depths)."""
        a, a_se, _ = rd.power_law(self.context().t, y, se)
        return a, a_se

    def derived_errors(self) -> tuple[dict, dict, dict]:
        """(values, se, bias) of the derived numbers (response_derived.derived): the bootstrap over the
        groups of piles that hold any (fewer than two groups: NaN errors)."""
        ctx = self.context()
        (_, _), (_, w_se) = self.centre_width()
        _, hd_se = self.half_distance()
        _, ph_se = self.peak_height()
        weights = {"width": w_se, "half_distance": hd_se, "peak_height": ph_se}
        full = rd.derived(self.fy.mean(), self.shape_m.mean(), self.half_m.mean(), ctx, weights)
        parts = [a.value() for a in (self.group_fy, self.group_shape, self.group_half)]
        se, bias = rd.errors_over_runs(self.group_n, parts, ctx, weights, full)
        return full, se, bias

    def variables(self) -> dict[str, Var]:
        fy, fy_se = self.fy.mean(), self.fy.stderr()
        fx, fx_se = self.fx.mean(), self.fx.stderr()
        n = max(self.fy.n, 1)
        spread = lambda se: se * math.sqrt(max(n - 1, 0))  # noqa: E731  (the population sd over piles)
        tot, tot_se = self.totals.mean(), self.totals.stderr()
        (c, c_se), (w, w_se) = self.centre_width()
        pk = self.peaks()
        a, a_se = self.exponent(w, w_se)
        hd, hd_se = self.half_distance()
        hd_a, hd_a_se = self.exponent(hd, hd_se)
        ph, ph_se = self.peak_height()
        ph_a, ph_a_se = self.exponent(ph, ph_se)
        ew, ew_se = self.edge.mean(), self.edge.stderr()
        sep = pk[..., 1] - pk[..., 0]
        FDX, FD = ("force", "depth", "x"), ("force", "depth")
        out = {
            "response_fy": Var(FDX, fy),
            "response_fy_se": Var(FDX, fy_se),
            "response_fx": Var(FDX, fx),
            "response_fx_se": Var(FDX, fx_se),
            "response_fy_spread": Var(FDX, spread(fy_se)),
            "response_fx_spread": Var(FDX, spread(fx_se)),
            "response_total_fy": Var(FD, tot[..., 0]),
            "response_total_fy_se": Var(FD, tot_se[..., 0]),
            "response_total_fx": Var(FD, tot[..., 1]),
            "response_total_fx_se": Var(FD, tot_se[..., 1]),
            "response_balance_max": Var(
                (),
                np.float64(self.balance_max),
            ),
            "response_centre": Var(FD, c),
            "response_centre_se": Var(FD, c_se),
            "response_width": Var(FD, w),
            "response_width_se": Var(FD, w_se),
            "response_peak_left": Var(FD, pk[..., 0]),
            "response_peak_right": Var(FD, pk[..., 1]),
            "response_peak_separation": Var(FD, sep),
            "response_changed_fraction": Var(
                FD,
                self.changed / max(self.n_piles, 1),
            ),
            "response_nonlinearity": Var(
                FD,
                self.nonlinearity(),
            ),
            "response_width_exponent": Var(
                ("force",),
                a,
            ),
            "response_width_exponent_se": Var(("force",), a_se),
            "response_half_distance": Var(
                FD,
                hd,
            ),
            "response_half_distance_se": Var(FD, hd_se),
            "response_peak_height": Var(FD, ph),
            "response_peak_height_se": Var(FD, ph_se),
            "response_edge_weight": Var(
                FD,
                ew,
            ),
            "response_edge_weight_se": Var(FD, ew_se),
            "response_half_distance_exponent": Var(
                ("force",),
                hd_a,
            ),
            "response_half_distance_exponent_se": Var(("force",), hd_a_se),
            "response_peak_height_exponent": Var(
                ("force",),
                ph_a,
            ),
            "response_peak_height_exponent_se": Var(("force",), ph_a_se),
        }
        out.update(self._run_error_variables())
        return out

    def _run_error_variables(self) -> dict[str, Var]:
        """The derived numbers' errors over runs (a bootstrap over groups of piles, response_derived),
        and the biases of the nonlinearity and of R^2, which noise pushes."""
        full, se, bias = self.derived_errors()
        FD = ("force", "depth")
        out = {"response_bootstrap_groups": Var((), np.int64(np.count_nonzero(self.group_n)))}
        # _se where the number had no error; _runs_se beside the delta method's _se where it had one
        for name, suffix in (
            ("peak_left", "_se"),
            ("peak_right", "_se"),
            ("peak_separation", "_se"),
            ("nonlinearity", "_se"),
            ("peak_height", "_runs_se"),
        ):
            out[f"response_{name}{suffix}"] = Var(FD, se[name])
        for name in ("width_exponent", "half_distance_exponent", "peak_height_exponent"):
            out[f"response_{name}_runs_se"] = Var(("force",), se[name])
        out["response_nonlinearity_bias"] = Var(FD, bias["nonlinearity"])
        out["response_peak_height_r2"] = Var(("force",), full["peak_height_r2"])
        out["response_peak_height_r2_se"] = Var(("force",), se["peak_height_r2"])
        out["response_peak_height_r2_bias"] = Var(("force",), bias["peak_height_r2"])
        return out
