"""Site physics of SPEC section 3, written once as generic Warp functions.

Every kernel (strategy, precision, geometry) calls these; they differ only in how they map sites
to threads. Compression is positive; a site's load is (Ax, -V); R and L are its pushes on its right
and left neighbours.
"""

from __future__ import annotations

from typing import Any

import warp as wp


@wp.func
def bond_forces(V: Any, gx: Any, c1: Any, s1: Any, c2: Any, s2: Any):
    """Downward bond forces (f1, f2) that carry the load (gx, -V) along n1 and n2.

    sin(theta1 + theta2) is formed as s1 c2 + c1 s2 so that both bonds use the same rounded value.
    """
    s12 = s1 * c2 + c1 * s2
    f1 = (V * c2 - gx * s2) / s12
    f2 = (V * c1 + gx * s1) / s12
    return f1, f2


@wp.func
def contact_pushes(u: Any, v: Any):
    """Exact solution of one contact (i, i+1) with its outer neighbours held fixed.

    u is the push site i would exert rightward if i+1 did not push back (Ax_i + R_{i-1} - V_i cot theta2_i),
    v the push site i+1 would exert leftward if i did not (-Ax_{i+1} + L_{i+2} - V_{i+1} cot theta1_{i+1}).
    Of R_i = max(0, u - L_{i+1}) and L_{i+1} = max(0, v - R_i) the only solution keeps the larger
    demand and drops the other. Solving the pair at once removes the slow flip-flop that plain
    site-by-site iteration shows when the two demands nearly cancel.
    """
    zero = type(u)(0.0)
    R = zero
    L = zero
    if u >= v:
        R = wp.max(zero, u)
    else:
        L = wp.max(zero, v)
    return R, L


@wp.func
def push_residual(R: Any, L: Any, Gx: Any, hi: Any, lo: Any):
    """How far (R, L) are from the rollover equations, given the received load Gx.

    hi = V cot theta2 and lo = V cot theta1 are the largest x-loads the two bonds can carry
    without tension, to the right and to the left.
    """
    zero = type(R)(0.0)
    dr = wp.abs(R - wp.max(zero, Gx - hi))
    dl = wp.abs(L - wp.max(zero, -Gx - lo))
    return wp.max(dr, dl)


@wp.func
def site_stress(f1: Any, f2: Any, c1: Any, s1: Any, c2: Any, s2: Any, pushes: Any):
    """A site's contribution to the coarse-grained stress (SPEC section 5), with y up.

    Each bond is counted once, at the site that emits it, with length one grain diameter:
    f1 n1 n1 + f2 n2 n2 with n1 = (-c1, -s1), n2 = (c2, -s2); the horizontal pushes R + L add to xx.
    Returns (sigma_xx, sigma_yy, sigma_xy) before division by the window size.
    """
    sxx = f1 * c1 * c1 + f2 * c2 * c2 + pushes
    syy = f1 * s1 * s1 + f2 * s2 * s2
    sxy = f1 * c1 * s1 - f2 * c2 * s2
    return sxx, syy, sxy


@wp.func
def reangled(theta: Any, eps: Any):
    """A rolled grain's unbroken bond angle turned towards the vertical by the fraction eps of what is left
    to it (docs/model.md, "Rolled grains re-angled"): theta + eps (pi/2 - theta)."""
    return theta + eps * (type(theta)(1.5707963267948966) - theta)
