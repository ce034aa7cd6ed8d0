"""Stored networks replayed: the observables of solved rows, without solving them again.

`replay_kernel(plan, observables)` is the thread strategy's row (thread.py) with its fixpoint and bond
solve replaced by a read of the stored row (Network: the span s0, loads V and Ax, bond forces f1, f2 and
pushes R, L, as a network plan stores them; the row's width in Outputs.widths). The angles are drawn and
set up as the solve does (row_step.setup_sites), and the observables' hooks are the plan's own
(observers.py), called in the same order with the same values: what they compute from a stored row is
bit for bit what they compute while solving it, with any of their parameters (chain factor, stress
window, measured depths).

What only the solve knows is not replayed: the fixpoint's sweeps and residuals (the diagnostics), and
the angles of a rule that re-angles rolled grains (a summary keeps the angles drawn, not those solved).
"""

import functools

import warp as wp

from ..core.plan import Plan
from .row_step import row_phases
from .thread import CACHES_TRIG


def _stored_row(P):
    zero = P.zero

    @wp.func
    def load_row(p: int, i: int, cur: int, s0: int, n: int, st: P.State, net: P.Network):
        # the row's loads, as the row above scattered them (setup_sites reads them)
        for j in range(n):
            st.V[p, cur + s0 + j] = net.V[p, i, j]
            st.Ax[p, cur + s0 + j] = net.Ax[p, i, j]

    @wp.func
    def load_pushes(p: int, i: int, s0: int, n: int, st: P.State, net: P.Network):
        # the fixpoint's pushes (setup_sites has zeroed them)
        for j in range(n):
            st.R[p, s0 + j] = net.R[p, i, j]
            st.L[p, s0 + j] = net.L[p, i, j]

    @wp.func
    def stored_site(p: int, i: int, j: int, s0: int, n: int, cur: int, st: P.State, net: P.Network):
        # site_bonds (row_step.py) with the bond forces read, not solved
        V, gx, Rs, Ls = P.rs.settled_loads(p, j, s0, n, cur, st)
        c1 = zero
        s1 = P.T(1.0)
        c2 = zero
        s2 = P.T(1.0)
        if wp.static(not P.q_model):
            c1, s1, c2, s2 = P.rs.bond_trig(p, s0 + j, st)
        return V, gx, Rs, Ls, net.f1[p, i, j], net.f2[p, i, j], c1, s1, c2, s2

    return load_row, load_pushes, stored_site


@functools.cache
def replay_kernel(plan: Plan, observables: tuple):
    """The kernel that replays rows [r_begin, r_end) of every pile of a batch from `net` (which holds
    every row: row r at index r), filling the plan's observables in `out`."""
    P = row_phases(plan, observables, CACHES_TRIG)
    zero, obs = P.zero, P.obs
    load_row, load_pushes, stored_site = _stored_row(P)
    keep_forces = obs.keeps_row_forces

    @wp.func
    def observe_row(p: int, pid: int, r: int, m: P.Model, st: P.State, out: P.Outputs, net: P.Network):
        i = r
        par = r % 2
        cur = par * m.cap
        s0 = net.s0[p, i]
        n = out.widths[p, r]
        W = zero
        if wp.static(plan.weight):
            W = m.weight
        load_row(p, i, cur, s0, n, st, net)
        vmax, bad, loc, chk = P.setup_sites(p, pid, r, par, cur, s0, n, 0, 1, m, st)
        if wp.static(plan.rollover):
            load_pushes(p, i, s0, n, st, net)
        d = int(-1)
        if wp.static(obs.uses_depths):
            d = m.depth_slot[r]
        rc = obs.row_ctx(p, pid, r, 0, par, s0, n, cur, d, vmax, m.tol * vmax, W, 0, m)
        sums = obs.vecS()
        maxs = obs.vecM()
        check = zero
        for j in range(n):
            V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2 = stored_site(p, i, j, s0, n, cur, st, net)
            check = check + f1 + f2
            if wp.static(keep_forces):
                st.F1[p, s0 + j] = f1
                st.F2[p, s0 + j] = f2
            if wp.static(obs.has_site):
                c = obs.make_site(rc, j, s0 + j, V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2)
                sums, maxs = obs.site(c, m, st, out, sums, maxs)
        rc.total_f = check
        if wp.static(obs.has_site):
            obs.row_end(rc, m, st, out, sums, maxs)
        if wp.static(obs.has_pass2):
            obs.row_end2(rc, m, st, out, P.second_pass(rc, 0, 1, m, st, out))
        if wp.static(obs.has_segments):
            obs.segments(rc, 0, 1, m, st, out)

    @wp.kernel(module="unique", enable_backward=False)
    def replay_rows(r_begin: int, r_end: int, m: P.Model, st: P.State, out: P.Outputs, net: P.Network):
        p = wp.tid()
        pid = m.pile_ids[p]
        for r in range(r_begin, r_end):
            observe_row(p, pid, r, m, st, out, net)

    return replay_rows
