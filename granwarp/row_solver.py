"""The row solver: the rollover fixpoint of one row (SPEC section 3), as Warp functions.

A row's sites sit in consecutive slots [s0, s0 + n) of per-pile buffers. The fixpoint is found by
Gauss-Seidel sweeps over *contacts* (pairs of neighbours), alternating left-to-right and
right-to-left; each contact is solved exactly with its outer neighbours held (site.contact_pushes).
A sweep in one direction carries a push along the whole row at once, the reverse sweep carries the
answer back, and the pair solve removes the slow mode of nearly cancelling pushes, so rows converge
in a few sweeps. Convergence is judged on the SPEC's own equations (site.push_residual), never on
the size of the last update.

`make_row_solver(T, periodic)` returns the functions for one precision and geometry: on a line
(pile) the end sites have no outer neighbour; on a ring (periodic layer) pushes wrap around.
"""


import functools

import warp as wp

from .lattice import lattice_funcs
from .site import contact_pushes, push_residual


@functools.cache
def make_row_solver(T, periodic: bool):
    zero = T(0.0)

    lat = lattice_funcs(periodic, "constant")
    left_of, right_of = lat.left_of, lat.right_of

    @wp.func
    def push_left_of(p: int, t: int, s0: int, n: int, R: wp.array2d(dtype=T)) -> T:
        # R of the site left of contact t's left site (0 where there is none)
        if t < 0:
            return zero
        am = left_of(t, n)
        if am < 0:
            return zero
        return R[p, s0 + am]

    @wp.func
    def push_right_of(p: int, t: int, s0: int, n: int, L: wp.array2d(dtype=T)) -> T:
        # L of the site right of contact t's right site (0 where there is none)
        b = t + 1
        if wp.static(periodic):
            b = (t + 1) % n
        if b >= n:
            return zero
        bp = right_of(b, n)
        if bp < 0:
            return zero
        return L[p, s0 + bp]

    @wp.func
    def contact_values(
        p: int, t: int, s0: int, n: int, base: int, Rl: T, Lr: T,
        Ax: wp.array2d(dtype=T), hi: wp.array2d(dtype=T), lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T), L: wp.array2d(dtype=T),
    ):
        # contact t joins local sites a = t and b = t + 1 (wrapped on a ring; on a line t = -1 and
        # t = n - 1 are the open ends, where only the inner site's outward push is updated). Rl and Lr
        # are the outer neighbours' pushes, passed in so that a parallel strategy can use a snapshot.
        # Returns the pushes written, (R_a, L_b), zero for a site that is not there: a sweep carries
        # them to the next contact in registers instead of reading back what it just stored.
        a = t
        b = t + 1
        if wp.static(periodic):
            b = (t + 1) % n
        u = zero
        v = zero
        if a >= 0:
            u = Ax[p, base + s0 + a] + Rl - hi[p, s0 + a]
        if b < n:
            v = -Ax[p, base + s0 + b] + Lr - lo[p, s0 + b]
        Ra = zero
        Lb = zero
        if a >= 0 and b < n:
            Ra, Lb = contact_pushes(u, v)
            R[p, s0 + a] = Ra
            L[p, s0 + b] = Lb
        elif a >= 0:
            Ra = wp.max(zero, u)
            R[p, s0 + a] = Ra
        else:
            Lb = wp.max(zero, v)
            L[p, s0 + b] = Lb
        return Ra, Lb

    @wp.func
    def update_contact(
        p: int, t: int, s0: int, n: int, base: int, Rl: T, Lr: T,
        Ax: wp.array2d(dtype=T), hi: wp.array2d(dtype=T), lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T), L: wp.array2d(dtype=T),
    ):
        contact_values(p, t, s0, n, base, Rl, Lr, Ax, hi, lo, R, L)

    @wp.func
    def solve_contact(
        p: int, t: int, s0: int, n: int, base: int,
        Ax: wp.array2d(dtype=T), hi: wp.array2d(dtype=T), lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T), L: wp.array2d(dtype=T),
    ):
        update_contact(p, t, s0, n, base, push_left_of(p, t, s0, n, R), push_right_of(p, t, s0, n, L),
                       Ax, hi, lo, R, L)

    @wp.func
    def sweep_pair(
        p: int, s0: int, n: int, base: int,
        Ax: wp.array2d(dtype=T), hi: wp.array2d(dtype=T), lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T), L: wp.array2d(dtype=T),
    ):
        first = -1
        count = n + 1
        if wp.static(periodic):
            first = 0
            count = n
        for i in range(count):
            solve_contact(p, first + i, s0, n, base, Ax, hi, lo, R, L)
        for i in range(count):
            solve_contact(p, first + count - 1 - i, s0, n, base, Ax, hi, lo, R, L)

    @wp.func
    def received_x(
        p: int, j: int, s0: int, n: int, base: int,
        Ax: wp.array2d(dtype=T), R: wp.array2d(dtype=T), L: wp.array2d(dtype=T),
    ) -> T:
        # Gx_j = Ax_j + R_{j-1} - L_{j+1}
        g = Ax[p, base + s0 + j]
        jl = left_of(j, n)
        if jl >= 0:
            g = g + R[p, s0 + jl]
        jr = right_of(j, n)
        if jr >= 0:
            g = g - L[p, s0 + jr]
        return g

    @wp.func
    def row_residual(
        p: int, s0: int, n: int, base: int,
        Ax: wp.array2d(dtype=T), hi: wp.array2d(dtype=T), lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T), L: wp.array2d(dtype=T),
    ) -> T:
        res = zero
        check = zero
        for j in range(n):
            Gx = received_x(p, j, s0, n, base, Ax, R, L)
            res = wp.max(res, push_residual(R[p, s0 + j], L[p, s0 + j], Gx, hi[p, s0 + j], lo[p, s0 + j]))
            check = check + Gx + hi[p, s0 + j] + lo[p, s0 + j]
        # a NaN compares false and would look converged: hand a non-finite residual to the caller
        if not wp.isfinite(check):
            res = check
        return res

    return _RowSolver(sweep_pair, row_residual, received_x, update_contact, contact_values, push_left_of,
                      push_right_of)


class _RowSolver:
    """The row solver's functions: a sweep pair, the residual, and the pieces a parallel strategy uses."""

    def __init__(self, sweep_pair, residual, received_x, update_contact, contact_values, push_left_of,
                 push_right_of):
        self.sweep_pair = sweep_pair
        self.residual = residual
        self.received_x = received_x
        self.update_contact = update_contact
        self.contact_values = contact_values
        self.push_left_of = push_left_of
        self.push_right_of = push_right_of
