"""Today's angle fields (docs/model.md section 2): independent uniform angles, the perfect lattice, and
angles given by the caller.

- independent: theta1, theta2 independent uniforms on [theta_min, theta_max) drawn from the site's key on
  streams 0 and 1, and the q-model's q on stream 2 (angles.field = "independent", effects.disorder on);
- constant: theta_min everywhere, q = 1/2 (the perfect lattice: effects.disorder off);
- array: the caller's arrays (solve_pile), column k + half width; a site outside them stops its pile.
"""

import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core.plan import FieldMode
from ..core.random_field import STREAM_Q, STREAM_THETA1, STREAM_THETA2, site_key_numpy, site_uniform_numpy
from .base import AngleField
from .hash import site_key, site_uniform


@functools.cache
def _independent_data():
    @wp.struct
    class IndependentField:
        theta_min: wp.float64
        theta_span: wp.float64

    return IndependentField


@functools.cache
def _independent_funcs():
    Data = _independent_data()

    @wp.func
    def draw_angles(f: Data, seed: wp.uint32, pid: int, r: int, k: int):
        key = site_key(seed, pid, r, k)
        a1 = f.theta_min + f.theta_span * site_uniform(key, STREAM_THETA1)
        a2 = f.theta_min + f.theta_span * site_uniform(key, STREAM_THETA2)
        return a1, a2, int(1)

    @wp.func
    def draw_q(f: Data, seed: wp.uint32, pid: int, r: int, k: int) -> wp.float64:
        return site_uniform(site_key(seed, pid, r, k), STREAM_Q)

    return SimpleNamespace(draw_angles=draw_angles, draw_q=draw_q)


class IndependentField(AngleField):
    name = FieldMode.INDEPENDENT
    gives_q = True

    def data_type(self, T):
        return _independent_data()

    def fill(self, data, params, given, device, empty):
        data.theta_min = wp.float64(params.theta_min)
        data.theta_span = wp.float64(params.theta_max - params.theta_min)
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return _independent_funcs()

    def numpy(self, seed: int, pile, r, k, params):
        key = site_key_numpy(seed, pile, r, k)
        span = params.theta_max - params.theta_min
        return (
            params.theta_min + span * site_uniform_numpy(key, STREAM_THETA1),
            params.theta_min + span * site_uniform_numpy(key, STREAM_THETA2),
        )


@functools.cache
def _constant_data():
    @wp.struct
    class ConstantField:
        theta: wp.float64

    return ConstantField


@functools.cache
def _constant_funcs():
    Data = _constant_data()

    @wp.func
    def draw_angles(f: Data, seed: wp.uint32, pid: int, r: int, k: int):
        return f.theta, f.theta, int(1)

    @wp.func
    def draw_q(f: Data, seed: wp.uint32, pid: int, r: int, k: int) -> wp.float64:
        return wp.float64(0.5)

    return SimpleNamespace(draw_angles=draw_angles, draw_q=draw_q)


class ConstantField(AngleField):
    name = FieldMode.CONSTANT
    gives_q = True  # q = 1/2 everywhere: the q-model without disorder
    from_scene = False  # effects.disorder = false

    def data_type(self, T):
        return _constant_data()

    def fill(self, data, params, given, device, empty):
        data.theta = wp.float64(params.theta_min)
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return _constant_funcs()

    def numpy(self, seed: int, pile, r, k, params):
        shape = np.broadcast_shapes(np.shape(pile), np.shape(r), np.shape(k))
        return np.full(shape, float(params.theta_min)), np.full(shape, float(params.theta_min))


@functools.cache
def _array_data():
    @wp.struct
    class ArrayField:
        field1: wp.array2d(dtype=wp.float64)
        field2: wp.array2d(dtype=wp.float64)
        half: int

    return ArrayField


@functools.cache
def _array_funcs():
    Data = _array_data()

    @wp.func
    def draw_angles(f: Data, seed: wp.uint32, pid: int, r: int, k: int):
        # ok = 0 where the given arrays do not cover the site
        a1 = wp.float64(0.0)
        a2 = wp.float64(0.0)
        ok = int(1)
        col = k + f.half
        if col >= 0 and col < f.field1.shape[1] and r < f.field1.shape[0]:
            a1 = f.field1[r, col]
            a2 = f.field2[r, col]
        else:
            ok = 0
        return a1, a2, ok

    return SimpleNamespace(draw_angles=draw_angles)


class ArrayField(AngleField):
    name = FieldMode.ARRAY
    from_scene = False  # solve_pile's angles

    def data_type(self, T):
        return _array_data()

    def fill(self, data, params, given, device, empty):
        data.field1 = wp.array(np.ascontiguousarray(given[0], dtype=np.float64), dtype=wp.float64, device=device)
        data.field2 = wp.array(np.ascontiguousarray(given[1], dtype=np.float64), dtype=wp.float64, device=device)
        data.half = given[0].shape[1] // 2
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return _array_funcs()
