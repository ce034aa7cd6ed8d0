"""Today's contact law (SPEC section 3): a horizontal link between neighbours of a row.

Site i pushes its right neighbour with R_i >= 0 in +x and its left one with L_i >= 0 in -x; the pushes
are scalars along the row, and a site's bonds carry what is left of its received x-load. A contact law
with a link at an angle (docs/model.md) is another ContactLaw with its own `contact_pushes` and
`push_residual` (and the pushes' vertical parts carried into the loads below).
"""

from types import SimpleNamespace
from typing import Any

import warp as wp

from ..core.plan import ContactMode
from .base import ContactLaw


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


class HorizontalLink(ContactLaw):
    name = ContactMode.HORIZONTAL

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return SimpleNamespace(contact_pushes=contact_pushes, push_residual=push_residual)
