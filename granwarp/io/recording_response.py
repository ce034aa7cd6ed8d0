"""The numbers behind a response recording's picture (`granwarp response --record`), apart from rerun:
which sites of a row its field of dV/dF dots draws and how large, and the ensemble's mean response per
depth as its figure draws it.

The field: a pile 200 rows deep is a few hundred grains wide, about one pixel per grain at the overview
and rows under a pixel apart, so a dot sized in grain diameters is sub-pixel haze. Dots are sized in UI
points instead (rerun stores those radii negative): the row's largest |dV| gets FIELD_POINTS[1], a dot's
area follows |dV| down to FIELD_POINTS[0], and sites below FIELD_FLOOR of the row's largest are not
drawn, so the cone the force's load runs down stands out against the pile. A row's dots are listed by
|dV|, smallest first, so that where dots overlap the larger one is on top.

The figure: the ensemble's mean dV/dF at each measured depth against x - x0. Where the ensemble is mirror
symmetric about the force's column (`mirror_symmetric`), the line is the mean of the profile at x0 + u
and at x0 - u, which halves the noise's variance where the two sides are uncorrelated and changes no
expectation; its band is the mean of the two sides' standard errors (the standard error of the average
is at most that, whatever the two sides' correlation). Otherwise the line is the profile itself and its
band its standard error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIELD_FLOOR = 0.05  # a site whose |dV| is below this fraction of its row's largest is not drawn
FIELD_POINTS = (0.75, 2.5)  # a dot's radius in UI points: the smallest, and the row's largest |dV|'s


def field_dots(dV: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sites of a row drawn as dots (indices into dV, by |dV|, smallest first) and their radii in UI
    points (positive): area proportional to |dV| over the row's largest, at least FIELD_POINTS[0]."""
    a = np.abs(dV)
    top = a.max() if len(a) else 0.0
    if not top > 0:
        return np.zeros(0, np.int64), np.zeros(0)
    rel = a / top
    on = np.flatnonzero(rel >= FIELD_FLOOR)
    on = on[np.argsort(rel[on], kind="stable")]
    return on, np.maximum(FIELD_POINTS[1] * np.sqrt(rel[on]), FIELD_POINTS[0])


def mirror_symmetric(scene) -> bool:
    """Whether the ensemble's response is mirror symmetric about the force's column x0: a vertical force,
    the default horizontal links (tilted ones are solved by ordered sweeps, whose chosen fixpoint need not
    be mirror symmetric), and a pile forced on its axis x0 = 0 or a layer (periodic) without a point load.
    The angle laws (uniform theta1, theta2; displaced grains) are symmetric under the mirror."""
    if scene.option("response.angle_deg") != 0 or scene.component("contact.tilt_deg") != 0:
        return False
    if scene.geometry == "layer":
        return scene.layer_load != "point"
    return scene.option("response.x") == 0


@dataclass
class DepthLine:
    """One depth's line of the figure: x - x0 of its sites, the drawn mean dV/dF and its band (the
    half-width, one standard error), and the file's own mean at those sites."""

    depth: int
    x: np.ndarray
    y: np.ndarray
    band: np.ndarray
    mean: np.ndarray


def depth_lines(stats, fy, fy_se, force_index: int, *, symmetric: bool, period: int | None = None) -> list[DepthLine]:
    """The figure's lines: fy and fy_se are the file's response_fy and response_fy_se (force, depth, x);
    symmetric: average each profile with its mirror image about x0; period: a layer's width in sites
    (its k wraps modulo 2 period), None for a pile."""
    j, F = force_index, stats.forces[force_index]
    k = stats.k_lo + np.arange(fy.shape[2])
    k0 = round(2 * stats.x0)
    lines = []
    for d, depth in enumerate(stats.depths):
        y, se = fy[j, d] / F, fy_se[j, d] / F
        if symmetric:
            ym, sem = _mirror(k, y, k0, period), _mirror(k, se, k0, period)
            on = (y != 0) | (ym != 0)
            drawn, band = (y + ym) / 2, (se + sem) / 2
        else:
            on = y != 0
            drawn, band = y, se
        lines.append(DepthLine(depth, k[on] / 2.0 - stats.x0, drawn[on], band[on], y[on]))
    return lines


def _mirror(k: np.ndarray, values: np.ndarray, k0: int, period: int | None) -> np.ndarray:
    """values at the mirror image 2 k0 - k of each k of the grid (0 where the grid has no such site: no
    pile reaches it, so its mean is 0)."""
    m = 2 * k0 - k
    if period is not None:
        m = k[0] + (m - k[0]) % (2 * period)
    i = m - k[0]
    ok = (i >= 0) & (i < len(k))
    out = np.zeros_like(values)
    out[ok] = values[i[ok]]
    return out
