"""The row solver: the rollover fixpoint of one row (SPEC section 3), as Warp functions.

A row's sites sit in consecutive slots [s0, s0 + n) of per-pile buffers. The fixpoint is found by
Gauss-Seidel sweeps over *contacts* (pairs of neighbours), alternating left-to-right and
right-to-left; each contact is solved exactly with its outer neighbours held (the contact law's contact_pushes, model/contact.py).
A sweep in one direction carries a push along the whole row at once, the reverse sweep carries the
answer back, and the pair solve removes the slow mode of nearly cancelling pushes, so rows converge
in a few sweeps. Convergence is judged on the SPEC's own equations (its push_residual), never on
the size of the last update.

`make_row_solver(T, periodic, contact)` returns the functions for one precision, geometry and contact law: on a line
(pile) the end sites have no outer neighbour; on a ring (periodic layer) pushes wrap around. They are
built in four groups: the neighbours' pushes, the contact solve, the residual, and the sweeps (a sweep
pair over the whole row, and a lane's run of contacts with its outer pushes held at a snapshot).

A contact law with tilted links (model/tilted.py) has the same sweeps on its own equations: a site's
rightward demand is u = cr R_{i-1} - hi, its leftward one v = cl L_{i+1} - lo, with the slopes cr, cl kept
beside the capacities (hi[p, cap + s], lo[p, cap + s]); where a horizontal link reads a site's Ax (u = Ax +
R_{i-1} - hi), a tilted one reads its slope, and the residual is the law's link_residual on the
neighbours' pushes. What a plan's law does not have is not in its code (wp.static).
"""

import functools

import warp as wp

from .lattice import lattice_funcs


@functools.cache
def _neighbours(T, periodic: bool):
    zero = T(0.0)
    lat = lattice_funcs(periodic)
    left_of, right_of = lat.left_of, lat.right_of

    @wp.func
    def push_left_of(p: int, t: int, s0: int, n: int, R: wp.array2d(dtype=T)) -> T:
        # R of the site left of contact t's left site (0 where there is none)
        if wp.static(periodic):
            return R[p, s0 + left_of(t, n)]
        if t < 1:
            return zero
        return R[p, s0 + t - 1]

    @wp.func
    def push_right_of(p: int, t: int, s0: int, n: int, L: wp.array2d(dtype=T)) -> T:
        # L of the site right of contact t's right site (0 where there is none)
        if wp.static(periodic):
            return L[p, s0 + right_of((t + 1) % n, n)]
        if t + 2 >= n:
            return zero
        return L[p, s0 + t + 2]

    return push_left_of, push_right_of


@functools.cache
def _contacts(T, periodic: bool, contact):
    zero = T(0.0)
    contact_pushes = contact.funcs(T, periodic).contact_pushes
    tilted = contact.tilted
    push_left_of, push_right_of = _neighbours(T, periodic)

    @wp.func
    def demand_right(ax: T, hi: T, Rl: T) -> T:
        # what site a would push rightward if b did not push back; ax: its Ax, or with tilted links its slope cr
        if wp.static(tilted):
            return ax * Rl - hi
        return ax + Rl - hi

    @wp.func
    def demand_left(ax: T, lo: T, Lr: T) -> T:
        if wp.static(tilted):
            return ax * Lr - lo
        return -ax + Lr - lo

    @wp.func
    def pair_pushes(has_a: bool, has_b: bool, ax_a: T, hi_a: T, Rl: T, ax_b: T, lo_b: T, Lr: T):
        # the contact of sites a and b from their x-loads and capacities and the outer pushes Rl, Lr:
        # (R_a, L_b), zero for a site that is not there (an open end of a line)
        u = zero
        v = zero
        if has_a:
            u = demand_right(ax_a, hi_a, Rl)
        if has_b:
            v = demand_left(ax_b, lo_b, Lr)
        Ra = zero
        Lb = zero
        if has_a and has_b:
            Ra, Lb = contact_pushes(u, v)
        elif has_a:
            Ra = wp.max(zero, u)
        else:
            Lb = wp.max(zero, v)
        return Ra, Lb

    @wp.func
    def left_site(p: int, a: int, s0: int, base: int, Ax: wp.array2d(dtype=T), hi: wp.array2d(dtype=T)):
        # (Ax, hi) of a contact's left site, zeros where there is none (a = -1); tilted links: (cr, hi)
        if a >= 0:
            if wp.static(tilted):
                return hi[p, hi.shape[1] // 2 + s0 + a], hi[p, s0 + a]
            return Ax[p, base + s0 + a], hi[p, s0 + a]
        return zero, zero

    @wp.func
    def right_site(p: int, b: int, s0: int, n: int, base: int, Ax: wp.array2d(dtype=T), lo: wp.array2d(dtype=T)):
        # (Ax, lo) of a contact's right site, zeros where there is none (b = n); tilted links: (cl, lo)
        if b < n:
            if wp.static(tilted):
                return lo[p, lo.shape[1] // 2 + s0 + b], lo[p, s0 + b]
            return Ax[p, base + s0 + b], lo[p, s0 + b]
        return zero, zero

    @wp.func
    def contact_values(
        p: int,
        t: int,
        s0: int,
        n: int,
        base: int,
        Rl: T,
        Lr: T,
        Ax: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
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
        if wp.static(tilted):
            if a >= 0:
                u = demand_right(hi[p, hi.shape[1] // 2 + s0 + a], hi[p, s0 + a], Rl)
            if b < n:
                v = demand_left(lo[p, lo.shape[1] // 2 + s0 + b], lo[p, s0 + b], Lr)
        else:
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
        p: int,
        t: int,
        s0: int,
        n: int,
        base: int,
        Rl: T,
        Lr: T,
        Ax: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
    ):
        contact_values(p, t, s0, n, base, Rl, Lr, Ax, hi, lo, R, L)

    @wp.func
    def solve_contact(
        p: int,
        t: int,
        s0: int,
        n: int,
        base: int,
        Ax: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
    ):
        update_contact(p, t, s0, n, base, push_left_of(p, t, s0, n, R), push_right_of(p, t, s0, n, L), Ax, hi, lo, R, L)

    return pair_pushes, left_site, right_site, contact_values, update_contact, solve_contact


@functools.cache
def _residual(T, periodic: bool, contact):
    zero = T(0.0)
    tilted = contact.tilted
    law = contact.funcs(T, periodic)
    push_residual = getattr(law, "push_residual", None)
    link_residual = getattr(law, "link_residual", None)
    lat = lattice_funcs(periodic)
    left_of, right_of = lat.left_of, lat.right_of

    @wp.func
    def received_x(
        p: int,
        j: int,
        s0: int,
        n: int,
        base: int,
        Ax: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
    ) -> T:
        # Gx_j = Ax_j + R_{j-1} - L_{j+1}
        g = Ax[p, base + s0 + j]
        if wp.static(periodic):
            g = g + R[p, s0 + left_of(j, n)]
            g = g - L[p, s0 + right_of(j, n)]
        else:
            if j > 0:
                g = g + R[p, s0 + j - 1]
            if j + 1 < n:
                g = g - L[p, s0 + j + 1]
        return g

    @wp.func
    def link_site(
        p: int,
        j: int,
        s0: int,
        n: int,
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
    ):
        # tilted links: site j's residual and its finiteness term (the neighbours' pushes, its capacities)
        s = s0 + j
        Rl = zero
        Lr = zero
        if wp.static(periodic):
            Rl = R[p, s0 + left_of(j, n)]
            Lr = L[p, s0 + right_of(j, n)]
        else:
            if j > 0:
                Rl = R[p, s - 1]
            if j + 1 < n:
                Lr = L[p, s + 1]
        h = hi[p, s]
        lw = lo[p, s]
        cr = hi[p, hi.shape[1] // 2 + s]
        cl = lo[p, lo.shape[1] // 2 + s]
        return link_residual(R[p, s], L[p, s], Rl, Lr, h, lw, cr, cl), Rl + Lr + h + lw + cr + cl

    @wp.func
    def row_residual(
        p: int,
        s0: int,
        n: int,
        base: int,
        Ax: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
    ) -> T:
        res = zero
        check = zero
        for j in range(n):
            if wp.static(tilted):
                loc, chk = link_site(p, j, s0, n, hi, lo, R, L)
                res = wp.max(res, loc)
                check = check + chk
            else:
                Gx = received_x(p, j, s0, n, base, Ax, R, L)
                res = wp.max(res, push_residual(R[p, s0 + j], L[p, s0 + j], Gx, hi[p, s0 + j], lo[p, s0 + j]))
                check = check + Gx + hi[p, s0 + j] + lo[p, s0 + j]
        # a NaN compares false and would look converged: hand a non-finite residual to the caller
        if not wp.isfinite(check):
            res = check
        return res

    return received_x, row_residual, link_site


@functools.cache
def _runs(T, periodic: bool, contact):
    zero = T(0.0)
    tilted = contact.tilted
    law = contact.funcs(T, periodic)
    push_residual = getattr(law, "push_residual", None)
    link_residual = getattr(law, "link_residual", None)
    push_left_of, push_right_of = _neighbours(T, periodic)
    pair_pushes, left_site, right_site, _, _, solve_contact = _contacts(T, periodic, contact)

    @wp.func
    def sweep_pair(
        p: int,
        s0: int,
        n: int,
        base: int,
        Ax: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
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
    def wrap(b: int, n: int) -> int:
        if wp.static(periodic):
            return b % n
        return b

    # A lane's run of contacts [c_lo, c_hi) in the block strategy (one run per lane, the pushes just
    # outside the run held at the snapshot rb, lb; the thread strategy's sweep_pair is one run over
    # the whole row, reading its outer pushes as it goes). Every value a contact shares with the next
    # (the solved push, the shared site's Ax and capacity) stays in registers, and the next contact's
    # inputs are loaded before this contact's store. The forward sweep stores no L: the backward sweep
    # rewrites every L of the run before anything reads one. The same arithmetic as update_contact,
    # so the same bits.
    @wp.func
    def run_forward(
        p: int,
        c_lo: int,
        c_hi: int,
        rb: T,
        lb: T,
        s0: int,
        n: int,
        base: int,
        Ax: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
    ):
        # the registers hold contact t's inputs at the top of each step: its left site a = t (Ax, hi),
        # its right site b (Ax, lo) and the outer pushes Rl (carried) and Lr
        ax_a, hi_a = left_site(p, c_lo, s0, base, Ax, hi)
        ax_b, lo_b = right_site(p, wrap(c_lo + 1, n), s0, n, base, Ax, lo)
        Lr = lb
        if c_lo < c_hi - 1:
            Lr = push_right_of(p, c_lo, s0, n, L)
        Rl = rb
        for t in range(c_lo, c_hi):
            b = wrap(t + 1, n)
            Ra, Lb = pair_pushes(t >= 0, b < n, ax_a, hi_a, Rl, ax_b, lo_b, Lr)
            if t + 1 < c_hi:
                # the next contact's left site is b (inside the row: t + 1 < c_hi <= n on a line)
                if wp.static(tilted):
                    ax_a = hi[p, hi.shape[1] // 2 + s0 + b]
                else:
                    ax_a = ax_b
                hi_a = hi[p, s0 + b]
                ax_b, lo_b = right_site(p, wrap(t + 2, n), s0, n, base, Ax, lo)
                Lr = lb
                if t + 1 < c_hi - 1:
                    Lr = push_right_of(p, t + 1, s0, n, L)
            if t >= 0:
                R[p, s0 + t] = Ra
            Rl = Ra

    @wp.func
    def run_backward(
        p: int,
        c_lo: int,
        c_hi: int,
        rb: T,
        lb: T,
        s0: int,
        n: int,
        base: int,
        Ax: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T),
        lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T),
        L: wp.array2d(dtype=T),
    ):
        # also returns the SPEC residual (and a finiteness sum) of the run's interior sites c_lo + 1 ..
        # c_hi - 1, each taken as soon as its pushes are final: after contact t, site t + 1 has all four
        # (R_t from this contact, L_{t+1} from it, R_{t+1} and L_{t+2} from contact t + 1)
        loc = zero
        chk = zero
        Ra_prev = zero
        hi_prev = zero
        ax_prev = zero
        t0 = c_hi - 1
        ax_b, lo_b = right_site(p, wrap(t0 + 1, n), s0, n, base, Ax, lo)
        ax_a, hi_a = left_site(p, t0, s0, base, Ax, hi)
        Rl = rb
        if t0 > c_lo:
            Rl = push_left_of(p, t0, s0, n, R)
        Lr = lb
        for i in range(c_hi - c_lo):
            t = c_hi - 1 - i
            b = wrap(t + 1, n)
            Ra, Lb = pair_pushes(t >= 0, b < n, ax_a, hi_a, Rl, ax_b, lo_b, Lr)
            if i >= 1:
                if wp.static(tilted):
                    # site b = t + 1 < n, its neighbours' pushes R_t and L_{t+2}, the same sums as link_site
                    Rl_b = zero
                    Lr_b = zero
                    if wp.static(periodic) or t >= 0:
                        Rl_b = Ra
                    if wp.static(periodic) or b + 1 < n:
                        Lr_b = Lr
                    loc = wp.max(loc, link_residual(Ra_prev, Lb, Rl_b, Lr_b, hi_prev, lo_b, ax_prev, ax_b))
                    chk = chk + (Rl_b + Lr_b + hi_prev + lo_b + ax_prev + ax_b)
                else:
                    # site b = t + 1 < n: Gx_b = Ax_b + R_t - L_{t+2}, the same sums as received_x
                    g = ax_b
                    if wp.static(periodic) or t >= 0:
                        g = g + Ra
                    if wp.static(periodic) or b + 1 < n:
                        g = g - Lr
                    loc = wp.max(loc, push_residual(Ra_prev, Lb, g, hi_prev, lo_b))
                    chk = chk + g + hi_prev + lo_b
            Ra_prev = Ra
            hi_prev = hi_a
            if wp.static(tilted):
                ax_prev = ax_a
            if t - 1 >= c_lo:
                # the next contact's right site is t (so t >= 0)
                if wp.static(tilted):
                    ax_b = lo[p, lo.shape[1] // 2 + s0 + t]
                else:
                    ax_b = ax_a
                lo_b = lo[p, s0 + t]
                ax_a, hi_a = left_site(p, t - 1, s0, base, Ax, hi)
                Rl = rb
                if t - 1 > c_lo:
                    Rl = push_left_of(p, t - 1, s0, n, R)
            if t >= 0:
                R[p, s0 + t] = Ra
            if b < n:
                L[p, s0 + b] = Lb
            Lr = Lb
        return loc, chk

    return sweep_pair, run_forward, run_backward


@functools.cache
def make_row_solver(T, periodic: bool, contact):
    push_left_of, push_right_of = _neighbours(T, periodic)
    _, _, _, contact_values, update_contact, _ = _contacts(T, periodic, contact)
    received_x, row_residual, link_site = _residual(T, periodic, contact)
    sweep_pair, run_forward, run_backward = _runs(T, periodic, contact)
    return _RowSolver(
        sweep_pair,
        row_residual,
        received_x,
        update_contact,
        contact_values,
        push_left_of,
        push_right_of,
        run_forward,
        run_backward,
        link_site,
    )


class _RowSolver:
    """The row solver's functions: a sweep pair, the residual, and the pieces a parallel strategy uses."""

    def __init__(
        self,
        sweep_pair,
        residual,
        received_x,
        update_contact,
        contact_values,
        push_left_of,
        push_right_of,
        run_forward,
        run_backward,
        link_site,
    ):
        self.link_site = link_site  # tilted links: a site's residual and finiteness term
        self.run_forward = run_forward
        self.run_backward = run_backward
        self.sweep_pair = sweep_pair
        self.residual = residual
        self.received_x = received_x
        self.update_contact = update_contact
        self.contact_values = contact_values
        self.push_left_of = push_left_of
        self.push_right_of = push_right_of
