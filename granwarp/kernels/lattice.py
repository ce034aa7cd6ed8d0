"""The lattice as Warp functions: slots of a row buffer, neighbours, and the inner region.

`lattice_funcs(periodic)` returns a Lattice (slot_k, left_of, right_of, is_inner) for a geometry (pile:
an open line; layer: a ring). Every strategy uses these; a site's angles come from the plan's angle
field (model/, `parts_of(plan).field`).
"""

import functools
from typing import NamedTuple

import warp as wp


class Lattice(NamedTuple):
    slot_k: object
    left_of: object
    right_of: object
    is_inner: object


@functools.cache
def lattice_funcs(periodic: bool):
    @wp.func
    def slot_k(s: int, par: int, cap: int) -> int:
        # lattice k of slot s in a row of parity par (SPEC section 1: k = r mod 2)
        if wp.static(periodic):
            return 2 * s + par
        return 2 * s - cap + par

    @wp.func
    def left_of(j: int, n: int) -> int:
        # local index of the left neighbour, or -1 where there is none
        if wp.static(periodic):
            return (j - 1 + n) % n
        return j - 1

    @wp.func
    def right_of(j: int, n: int) -> int:
        if wp.static(periodic):
            return (j + 1) % n
        if j + 1 < n:
            return j + 1
        return -1

    @wp.func
    def is_inner(k: int, r: int) -> int:
        # the inner region of a pile's row r is |x| <= r/2, i.e. |k| <= r; a layer is all inner
        if wp.static(periodic):
            return 1
        if wp.abs(k) > r:
            return 0
        return 1

    return Lattice(slot_k, left_of, right_of, is_inner)
