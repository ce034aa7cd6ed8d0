"""Site physics of SPEC section 3, written once as generic Warp functions: a site's bond forces and
its stress.

Every kernel (strategy, precision, geometry) calls these; they differ only in how they map sites
to threads. Compression is positive; a site's load is (Ax, -V). The contact between neighbours (how
R and L are solved and judged) is a model component (model/contact.py).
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
