"""A toy angle field from outside the package: both bonds of a site in row r at theta_min + (r mod 3) step.

It is what a newcomer writes to add an angle field (docs/contributing.md, "Adding a model component"):
one module with its class, and one line that registers it. `angles.field = "toy"` then runs it from a
scene, with its own key `angles.toy_step`.
"""

import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from granwarp.model import AngleField, register


@wp.struct
class ToyData:
    theta: wp.float64  # the first row's angle
    step: wp.float64  # what each of the next two rows adds


@wp.func
def draw_angles(f: ToyData, seed: wp.uint32, pid: int, r: int, k: int):
    a = f.theta + f.step * wp.float64(r % 3)
    return a, a, int(1)


class ToyField(AngleField):
    name = "toy"
    scene_keys = {
        "angles.toy_step": (0.1, float, lambda v: math.isfinite(v) and 0 <= v <= 0.2, "a number of radians in 0 .. 0.2")
    }

    def data_type(self, T):
        return ToyData

    def fill(self, data, params, given, device, empty):
        data.theta = wp.float64(params.theta_min)
        data.step = wp.float64(self.option(params, "angles.toy_step"))
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return SimpleNamespace(draw_angles=draw_angles)

    def numpy(self, seed: int, pile, r, k, params):
        pile, r, k = np.broadcast_arrays(np.asarray(pile), np.asarray(r), np.asarray(k))
        a = params.theta_min + self.option(params, "angles.toy_step") * (r % 3).astype(np.float64)
        return a, a.copy()


TOY = register(ToyField())
