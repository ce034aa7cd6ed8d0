"""The response's derived numbers as functions of its ensemble means, and their errors over runs.

`derived(means, ctx)` computes, from the mean profile dV (force, depth, x) and the mean moments of each
pile's profile, the numbers a reader is given: the peaks left and right of the centre, their
separation, the peaks' height, the width and the halves' distance, the nonlinearity, and the power-law
fits in t = depth below the force (with the R^2 of the peak height's fit). ResponseStats reports them
for all its piles, and again for resamples of its piles: a bootstrap over groups of runs, pile p in
group p mod GROUPS (one pile a group when there are fewer piles than groups). Each resample draws the
groups that hold piles with replacement (BOOTSTRAP resamples, from a fixed seed, so a result is the
same bits for any split of the work) and computes every number again from the resampled sums.

The bootstrap, not the jackknife: a peak's position is an argmax of a noisy profile, a statistic that
is not smooth, and the delete-a-group jackknife can leave a noise spike in every replicate (an error
of 0 on a peak that is noise), while a resample moves the spikes. Error: the standard deviation of
the resampled values; bias: their mean less the full sample's value. The nonlinearity, a sum of
absolute values of noisy differences, and R^2 are biased by noise at small pile counts: the file gives
each with its bias so estimated.

A number is *resolved* when it stands MARGIN of its errors away from zero (a peak's position: its
distance from x0). An unresolved one is reported as such, with about how many runs would resolve
it: the error falls as 1/sqrt(N), so N (MARGIN se / |theta|)^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GROUPS = 20  # groups of piles for the bootstrap (pile p in group p mod GROUPS)
BOOTSTRAP = 200  # resamples of the groups
SEED = 20261221  # of the resamples: fixed, so that the errors are a function of the piles alone
MARGIN = 3.0  # a number is resolved when |theta| >= MARGIN x its error over runs


@dataclass(frozen=True)
class Context:
    x: np.ndarray  # grid positions
    x0: float
    forces: np.ndarray
    t: np.ndarray  # depth below the force, per measured depth


def _centre(m):
    return m[..., 1] / m[..., 0]


def _width(m):
    c = m[..., 1] / m[..., 0]
    return np.sqrt(np.maximum(m[..., 2] / m[..., 0] - c * c, 0.0))


def _half_distance(m):
    # m: (L0, L1, L2, R0, R1, R2), moments of dV about x0 over x < x0 and x > x0: how far each half's
    # centroid lies from x0, averaged over the two halves
    return 0.5 * (m[..., 4] / m[..., 3] - m[..., 1] / m[..., 0])


def peaks(prof: np.ndarray, centre: np.ndarray, ctx: Context) -> np.ndarray:
    """(force, depth, 2): x of the largest mean dV left and right of the profile's centre."""
    x = ctx.x
    out = np.full((*prof.shape[:2], 2), np.nan)
    for j in range(prof.shape[0]):
        for d in range(prof.shape[1]):
            xc = ctx.x0 + centre[j, d]
            for side, sel in enumerate((x < xc, x > xc)):
                if sel.any() and np.nanmax(prof[j, d, sel]) > 0:
                    out[j, d, side] = x[sel][np.nanargmax(prof[j, d, sel])]
    return out


def peak_height(prof: np.ndarray, pk: np.ndarray, ctx: Context, se: np.ndarray | None = None):
    """(height, se) per (force, depth): the two peaks' mean dV / dF, averaged; se from the sites' own
    errors (without the peaks' positions moving: the bootstrap has that)."""
    h = np.full(pk.shape[:2], np.nan)
    h_se = np.full(pk.shape[:2], np.nan)
    for j in range(pk.shape[0]):
        for d in range(pk.shape[1]):
            if np.all(np.isfinite(pk[j, d])):
                i = [int(np.flatnonzero(ctx.x == p)[0]) for p in pk[j, d]]
                h[j, d] = 0.5 * (prof[j, d, i[0]] + prof[j, d, i[1]]) / ctx.forces[j]
                if se is not None:
                    h_se[j, d] = 0.5 * math.hypot(se[j, d, i[0]], se[j, d, i[1]]) / ctx.forces[j]
    return h, h_se


def nonlinearity(prof: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """(force, depth): sum |<dV>_j / dF_j - <dV>_0 / dF_0| / sum |<dV>_0 / dF_0| (0 for the smallest force)."""
    g = prof / forces[:, None, None]
    i0 = int(np.argmin(forces))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(g - g[i0]).sum(axis=2) / np.abs(g[i0]).sum(axis=1)


def power_law(t: np.ndarray, y: np.ndarray, se: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per force: the slope a of log y = a log t + b, weighted by y's errors, its standard error, and the
    fit's weighted R^2 (NaN with fewer than two usable depths; R^2 with fewer than three)."""
    lt_all = np.log(t)
    J = y.shape[0]
    a, a_se, r2 = np.full(J, np.nan), np.full(J, np.nan), np.full(J, np.nan)
    for j in range(J):
        ok = np.isfinite(y[j]) & (y[j] > 0)
        if ok.sum() < 2:
            continue
        ly, tt = np.log(y[j][ok]), lt_all[ok]
        e = se[j][ok]
        weighted = bool(np.all(np.isfinite(e) & (e > 0)))
        w = (y[j][ok] / e) ** 2 if weighted else np.ones_like(ly)  # var(log y) = (se / y)^2
        W, Wt, Wtt = w.sum(), (w * tt).sum(), (w * tt * tt).sum()
        det = W * Wtt - Wt * Wt
        if det <= 0:
            continue
        a[j] = (W * (w * tt * ly).sum() - Wt * (w * ly).sum()) / det
        b = ((w * ly).sum() - a[j] * Wt) / W
        if weighted:
            a_se[j] = math.sqrt(W / det)
        elif len(ly) > 2:  # from the scatter about the line (a perfect lattice: no spread)
            s2 = ((ly - a[j] * tt - b) ** 2).sum() / (len(ly) - 2)
            a_se[j] = math.sqrt(s2 * W / det)
        if len(ly) > 2:
            mean = (w * ly).sum() / W
            tot = (w * (ly - mean) ** 2).sum()
            r2[j] = 1.0 - (w * (ly - a[j] * tt - b) ** 2).sum() / tot if tot > 0 else np.nan
    return a, a_se, r2


def derived(prof: np.ndarray, shape_mean: np.ndarray, half_mean: np.ndarray, ctx: Context, se: dict) -> dict:
    """The derived numbers from the means (prof: mean dV on the grid; shape_mean, half_mean: the mean
    moments of the profile and of its halves). se: the full sample's errors that weight the fits
    (width, half_distance, peak_height), held fixed in every resample."""
    with np.errstate(divide="ignore", invalid="ignore"):
        c, w, hd = _centre(shape_mean), _width(shape_mean), _half_distance(half_mean)
    pk = peaks(prof, c, ctx)
    ph, _ = peak_height(prof, pk, ctx)
    out = {
        "peak_left": pk[..., 0],
        "peak_right": pk[..., 1],
        "peak_separation": pk[..., 1] - pk[..., 0],
        "peak_height": ph,
        "nonlinearity": nonlinearity(prof, ctx.forces),
        "width": w,
        "half_distance": hd,
    }
    for name in ("width", "half_distance", "peak_height"):
        a, _, r2 = power_law(ctx.t, out[name], se[name])
        out[f"{name}_exponent"] = a
        if name == "peak_height":
            out["peak_height_r2"] = r2
    return out


def resamples(groups: int) -> np.ndarray:
    """(BOOTSTRAP, groups): how many times each group is drawn in each resample."""
    rng = np.random.default_rng(SEED)
    draws = rng.integers(0, groups, size=(BOOTSTRAP, groups))
    return np.stack([np.bincount(d, minlength=groups) for d in draws])


def bootstrap(full: dict, replicates: list[dict]) -> tuple[dict, dict]:
    """(se, bias) of every derived number from its resampled values (NaN with fewer than two
    replicates, and where fewer than half the resamples find it: a peak that is not always there)."""
    se, bias = {}, {}
    for name, theta in full.items():
        if len(replicates) < 2:
            se[name] = bias[name] = np.full(np.shape(theta), np.nan)
            continue
        reps = np.stack([r[name] for r in replicates])
        found = np.isfinite(reps).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.nanmean(np.where(found >= 2, reps, 0.0), axis=0)
            sd = np.nanstd(np.where(found >= 2, reps, 0.0), axis=0, ddof=1)
        keep = found >= len(replicates) / 2
        se[name] = np.where(keep, sd, np.nan)
        bias[name] = np.where(keep, mean - theta, np.nan)
    return se, bias


def errors_over_runs(group_n: np.ndarray, parts: list[np.ndarray], ctx: Context, se: dict, full: dict):
    """(se, bias) of the derived numbers by the bootstrap over groups: group_n (GROUPS,) piles per group,
    parts the groups' sums (GROUPS, ...) of dV, of the profile's moments and of its halves' moments."""
    held = np.flatnonzero(group_n)
    reps = []
    if len(held) >= 2:
        n = group_n[held].astype(np.float64)
        parts = [p[held] for p in parts]
        for c in resamples(len(held)).astype(np.float64):
            means = [np.tensordot(c, p, axes=1) / (c @ n) for p in parts]
            reps.append(derived(*means, ctx, se))
    return bootstrap(full, reps)


def resolved(signal: np.ndarray, se: np.ndarray) -> np.ndarray:
    """Whether |signal| stands MARGIN errors above zero (False where either is not finite)."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(signal) & np.isfinite(se) & (np.abs(signal) >= MARGIN * se)


def runs_to_resolve(signal: np.ndarray, se: np.ndarray, n: int) -> np.ndarray:
    """About how many runs would resolve it: the error falls as 1/sqrt(N), so N (MARGIN se / |signal|)^2
    (NaN where the signal is 0 or not finite; n where it is resolved already)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        m = n * (MARGIN * se / np.abs(signal)) ** 2
    m = np.where(np.isfinite(m), np.ceil(np.maximum(m, n)), np.nan)
    return m
