"""The displaced field (docs/model.md, "Angles from displaced grains"): bond angles that follow from
grain positions, so that the bonds meeting at a grain, and those leaving it, are correlated.

Grain (r, k) sits at P(r, k) = (k/2 + a xi_x, -r h + a xi_y), h = tan(theta_mean)/2, a =
angles.displacement (grain diameters), xi_x, xi_y uniform on [-1, 1) from the site's key on streams 3
and 4. A bond's angle below the horizontal is that of the segment from a grain to its descendant:

    theta1(r, k) = atan2(h + a (yi(r, k) - yi(r+1, k-1)), 1/2 + a (xi(r, k) - xi(r+1, k-1)))
    theta2(r, k) = atan2(h + a (yi(r, k) - yi(r+1, k+1)), 1/2 + a (xi(r+1, k+1) - xi(r, k)))

(the lattice's parts of the differences, h and 1/2, are exact). 0 <= a < min(1/2, h)/2 keeps every
angle strictly inside (0, pi/2). In a layer k wraps modulo 2 width, so the seam's grains are shared too.
"""

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core.plan import FieldMode
from ..core.random_field import STREAM_XI_X, STREAM_XI_Y, site_key_numpy, site_uniform_numpy
from .base import AngleField
from .hash import site_key, site_uniform

DISPLACEMENT = "angles.displacement"


def displacement_bound(theta_mean: float) -> float:
    """The largest displacement a (exclusive): min(1/2, h)/2 with h = tan(theta_mean)/2."""
    return min(0.5, 0.5 * math.tan(theta_mean)) / 2


@functools.cache
def _data():
    @wp.struct
    class DisplacedField:
        h: wp.float64  # row spacing tan(theta_mean)/2
        a: wp.float64  # displacement amplitude
        wrap: int  # 2 width in a layer (k taken modulo it), 0 in a pile

    return DisplacedField


@functools.cache
def _funcs(periodic: bool):
    Data = _data()

    @wp.func
    def xi(key: wp.uint32, stream: int) -> wp.float64:
        return wp.float64(2.0) * site_uniform(key, stream) - wp.float64(1.0)

    @wp.func
    def wrapped(k: int, wrap: int) -> int:
        if wp.static(periodic):
            return (k + wrap) % wrap
        return k

    @wp.func
    def draw_angles(f: Data, seed: wp.uint32, pid: int, r: int, k: int):
        ka = site_key(seed, pid, r, k)
        kl = site_key(seed, pid, r + 1, wrapped(k - 1, f.wrap))
        kr = site_key(seed, pid, r + 1, wrapped(k + 1, f.wrap))
        xa = xi(ka, STREAM_XI_X)
        ya = xi(ka, STREAM_XI_Y)
        dy1 = f.h + f.a * (ya - xi(kl, STREAM_XI_Y))
        dx1 = wp.float64(0.5) + f.a * (xa - xi(kl, STREAM_XI_X))
        dy2 = f.h + f.a * (ya - xi(kr, STREAM_XI_Y))
        dx2 = wp.float64(0.5) + f.a * (xi(kr, STREAM_XI_X) - xa)
        return wp.atan2(dy1, dx1), wp.atan2(dy2, dx2), int(1)

    return SimpleNamespace(draw_angles=draw_angles)


def _xi(key, stream):
    return 2.0 * site_uniform_numpy(key, stream) - 1.0


class DisplacedField(AngleField):
    name = FieldMode.DISPLACED
    scene_keys = {
        DISPLACEMENT: (
            0.0,
            float,
            lambda v: math.isfinite(v) and v >= 0,
            "a number of grain diameters >= 0 (with angles.field = 'displaced')",
        )
    }

    def problems(self, values: dict, ctx) -> list[str]:
        out = []
        a = values.get(DISPLACEMENT, 0.0)
        bound = displacement_bound(math.radians(0.5 * (ctx.theta_min_deg + ctx.theta_max_deg)))
        if not a < bound:
            out.append(
                f"{DISPLACEMENT}: must be below min(1/2, h)/2 = {bound:.6g} with h = tan(theta_mean)/2 "
                f"(so that every bond angle stays inside 0 .. 90 degrees), got {a!r}"
            )
        # the angles come from the positions: a spread other than the defaults' (which a scene written
        # back by scene_to_dict gives explicitly) is refused, min_deg = max_deg gives the mean
        if ctx.theta_min_deg != ctx.theta_max_deg and (ctx.theta_min_deg, ctx.theta_max_deg) != (30.0, 60.0):
            out.append(
                "angles.min_deg, angles.max_deg: with angles.field = 'displaced' the angles come from grain "
                "positions and only their mean sets the lattice; give min_deg = max_deg (the mean), or leave "
                "both out (mean 45 degrees)"
            )
        return out

    def refusal(self, model: str, geometry: str) -> str | None:
        if model == "q":
            return "the displaced field gives bond angles, not the q-model's q (model = 'q' takes 'independent')"
        return None

    def data_type(self, T):
        return _data()

    def _h_a(self, params):
        theta_mean = 0.5 * (params.theta_min + params.theta_max)
        return 0.5 * math.tan(theta_mean), float(self.option(params, DISPLACEMENT))

    def fill(self, data, params, given, device, empty):
        h, a = self._h_a(params)
        data.h, data.a = wp.float64(h), wp.float64(a)
        data.wrap = 2 * params.layer_width
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return _funcs(periodic)

    def numpy(self, seed: int, pile, r, k, params):
        h, a = self._h_a(params)
        pile, r, k = np.broadcast_arrays(np.asarray(pile), np.asarray(r), np.asarray(k))
        wrap = 2 * params.layer_width

        def key(rr, kk):
            return site_key_numpy(seed, pile, rr, (kk + wrap) % wrap if wrap else kk)

        ka, kl, kr = key(r, k), key(r + 1, k - 1), key(r + 1, k + 1)
        xa, ya = _xi(ka, STREAM_XI_X), _xi(ka, STREAM_XI_Y)
        dy1 = h + a * (ya - _xi(kl, STREAM_XI_Y))
        dx1 = 0.5 + a * (xa - _xi(kl, STREAM_XI_X))
        dy2 = h + a * (ya - _xi(kr, STREAM_XI_Y))
        dx2 = 0.5 + a * (_xi(kr, STREAM_XI_X) - xa)
        return np.arctan2(dy1, dx1), np.arctan2(dy2, dx2)
