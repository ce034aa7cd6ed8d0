"""Today's rollover rule (SPEC section 3): a site whose received x-load exceeds what a bond can carry
without tension pushes its neighbour with the excess and loses that bond; its angles stay as drawn.

The bond capacities hi = V cot theta2 (to the right) and lo = V cot theta1 (to the left) are the rule's
`capacity(V, c, s) = V c / s`. A rule that re-angles rolled grains is another RolloverRule with
`reangles = True` and its own keys in [rollover].
"""

from types import SimpleNamespace
from typing import Any

import warp as wp

from ..core.plan import RolloverMode
from .base import RolloverRule


@wp.func
def capacity(V: Any, c: Any, s: Any):
    """The x-load a bond at angle (cos c, sin s) below the horizontal carries under load V without tension."""
    return V * c / s


class StandardRollover(RolloverRule):
    name = RolloverMode.STANDARD

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return SimpleNamespace(capacity=capacity)
