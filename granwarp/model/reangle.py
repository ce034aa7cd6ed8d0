"""Rolled grains re-angled (docs/model.md, "Rolled grains re-angled"): a grain that rolls turns its unbroken
bond towards the vertical above the supporter it still rests on.

rollover.reangle = epsilon in [0, 1): rolling right (R > tolerance x the row's largest V), theta2' =
theta2 + epsilon (pi/2 - theta2); rolling left, theta1' = theta1 + epsilon (pi/2 - theta1). The kernels' phase
(kernels/fixpoint.py, row_setup.reangle_site) applies it once per site and row, after the row's fixpoint with
its buttresses, and solves the row again until no new site rolls. At epsilon = 0 a scene runs today's rule
(the standard one), so none of this is in its kernels.
"""

import functools
import math
from types import SimpleNamespace

import warp as wp

from ..core.plan import RolloverMode
from .base import RolloverRule
from .rollover import capacity

REANGLE = "rollover.reangle"


@functools.cache
def _data(T):
    @wp.struct
    class ReangleRollover:
        eps: T  # the fraction of what is left to the vertical that a rolled grain's bond turns by

    return ReangleRollover


@functools.cache
def _funcs(T):
    Data = _data(T)
    half_pi = T(math.pi / 2)

    @wp.func
    def reangled(f: Data, theta: T) -> T:
        return theta + f.eps * (half_pi - theta)

    return SimpleNamespace(capacity=capacity, reangled=reangled)


class ReangleRollover(RolloverRule):
    name = RolloverMode.REANGLE
    reangles = True
    scene_keys = {
        REANGLE: (
            0.0,
            float,
            lambda v: math.isfinite(v) and 0 <= v < 1,
            "a fraction in [0, 1) (0: rolled grains keep their angles)",
        )
    }

    def refusal(self, model: str, geometry: str) -> str | None:
        if model == "q":
            return "re-angling rolled grains needs model = 'vector' (the q-model has no rollover: nothing rolls)"
        return None

    def problems(self, values: dict, ctx) -> list[str]:
        if values.get(REANGLE, 0.0) > 0 and not ctx.rollover:
            return [
                f"{REANGLE}: {values[REANGLE]!r} needs effects.rollover = true (without the rollover nothing rolls)"
            ]
        return []

    def data_type(self, T):
        return _data(T)

    def fill(self, data, params, given, device, empty):
        data.eps = float(self.option(params, REANGLE))
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return _funcs(T)

    def widening(self, value) -> float:
        # measured on the default angles: rows about 2.1, 2.7 and 4 times (r + 1) wide at 0.15, 0.3, 0.5
        # against 1.75 today; the buffer keeps a margin above that
        return (1.0 - float(value(REANGLE))) ** -1.5
