"""The thread strategy: one thread per pile, sweeping its rows top-down (the CPU's).

`thread_kernel(plan, observables)` returns the row kernel for a Plan, cached. It advances every pile of a
batch over rows [r_begin, r_end), so a host loop can launch it in row chunks (progress, streaming) while a
pile's state stays on the device between launches: the loads waiting for the next row, and the span
[s0, s0 + n) of that row in the row buffers. After the last row the span is the bottom row's.

The row is row_step.py's phases; what is this strategy's own: the fixpoint sweeps the whole row in one
thread (on a line a run of contacts whose backward sweep also takes the residual, so the row is read for
the residual only at the start and after a buttress grows; on a ring a sweep pair that reads its outer
pushes as it goes), and a solved site scatters its bond forces to the next row's loads at once.

Layout (mujoco_warp style): the batch index comes first in every array, `p = wp.tid()`; a kernel takes its
row range, then the structs of buffers.py: Model (read only), State, Outputs, Network. Buffers are
(piles, capacity), the load buffers (piles, 2 * capacity) in two halves used by alternate rows, so memory
grows with piles x width and not with the pile's depth (except the optional full network).
"""

import functools

import warp as wp

from ..core.plan import ERR_CAPACITY, ERR_FIELD, ERR_NONFINITE, Plan
from .fixpoint import make_fixpoint
from .row_step import row_phases

CACHES_TRIG = True  # setup keeps each site's cos and sin: the CPU saves four sines and cosines a site


def _mapping(P):
    T, zero, periodic, solver = P.T, P.zero, P.periodic, P.solver

    @wp.func
    def residual(p: int, lane: int, s0: int, n: int, cur: int, full: int, loc: T, chk: T, st: P.State):
        res = loc
        if wp.static(periodic):
            res = solver.residual(p, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
        else:
            if full != 0:
                res = solver.residual(p, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
            elif not wp.isfinite(chk):
                res = chk
        bad = int(0)
        if not wp.isfinite(res):
            bad = 1
        return res, bad, zero, zero

    @wp.func
    def sweep(p: int, lane: int, s0: int, n: int, cur: int, rb: T, lb: T, st: P.State):
        loc = zero
        chk = zero
        full = int(1)
        if wp.static(periodic):
            solver.sweep_pair(p, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
        else:
            solver.run_forward(p, -1, n, zero, zero, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
            loc, chk = solver.run_backward(p, -1, n, zero, zero, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
            full = 0
        return loc, chk, full

    @wp.func
    def barrier():
        pass

    @wp.func
    def lane_sum(x: int) -> int:
        return x

    return make_fixpoint(P, residual, sweep, barrier, 1, lane_sum)


def _bonds_down(P, plan):
    zero, periodic, obs = P.zero, P.periodic, P.obs
    keep_forces = obs.keeps_row_forces

    @wp.func
    def bonds_down(
        p: int,
        pid: int,
        r: int,
        r_begin: int,
        par: int,
        s0: int,
        n: int,
        vmax: P.T,
        tolv: P.T,
        W: P.T,
        iters: int,
        rel_res: wp.float64,
        m: P.Model,
        st: P.State,
        out: P.Outputs,
        net: P.Network,
    ) -> int:
        # bond forces of the solved row, scattered to the next row's loads; the observables of the row
        cur = par * m.cap
        nxt = (1 - par) * m.cap
        ok = int(1)
        last = r + 1 >= m.n_rows
        s0n, nn, fits = P.next_span(s0, n, par, last, m)
        if fits == 0:
            P.fail(st, p, r, ERR_CAPACITY)
            ok = 0
            last = True
        if not last:
            for j in range(nn):
                st.V[p, nxt + s0n + j] = W
                st.Ax[p, nxt + s0n + j] = zero
        d = int(-1)
        if wp.static(obs.uses_depths):
            d = m.depth_slot[r]
        rc = obs.row_ctx(p, pid, r, r_begin, par, s0, n, cur, d, vmax, tolv, W, iters, m)
        sums = obs.vecS()
        maxs = obs.vecM()
        check = zero
        for j in range(n):
            s = s0 + j
            V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2 = P.site_bonds(p, pid, r, par, j, s0, n, cur, m, st)
            check = check + f1 + f2
            if not last:
                sl = s - 1 + par
                sr = s + par
                if wp.static(periodic):
                    sl = (sl + n) % n
                    sr = sr % n
                st.V[p, nxt + sl] = st.V[p, nxt + sl] + f1 * s1
                st.Ax[p, nxt + sl] = st.Ax[p, nxt + sl] - f1 * c1
                st.V[p, nxt + sr] = st.V[p, nxt + sr] + f2 * s2
                st.Ax[p, nxt + sr] = st.Ax[p, nxt + sr] + f2 * c2
            if wp.static(keep_forces):
                st.F1[p, s] = f1
                st.F2[p, s] = f2
            sums, maxs = P.observe_site(rc, j, V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2, m, st, out, net, sums, maxs)
        rc.total_f = check
        if wp.static(obs.has_site):
            obs.row_end(rc, m, st, out, sums, maxs)
        if wp.static(obs.has_pass2):
            obs.row_end2(rc, m, st, out, P.second_pass(rc, 0, 1, m, st, out))
        if wp.static(obs.has_segments):
            obs.segments(rc, 0, 1, m, st, out)
        if ok == 1 and not wp.isfinite(check):
            P.fail(st, p, r, ERR_NONFINITE)
            ok = 0
        P.end_row(p, r, r_begin, s0, n, rel_res, st, out, net)
        if ok == 1:
            P.keep_span(p, last, s0, n, s0n, nn, st)
        return ok

    return bonds_down


@functools.cache
def thread_kernel(plan: Plan, observables: tuple):
    P = row_phases(plan, observables, CACHES_TRIG)
    zero, obs = P.zero, P.obs
    fixpoint = _mapping(P)
    bonds_down = _bonds_down(P, plan)

    @wp.kernel(module="unique", enable_backward=False)
    def sweep_rows(r_begin: int, r_end: int, m: P.Model, st: P.State, out: P.Outputs, net: P.Network):
        p = wp.tid()
        pid = m.pile_ids[p]
        W = zero
        if wp.static(plan.weight):
            W = m.weight
        r = int(r_begin)
        while r < r_end and st.err_code[p] == 0:
            par = r % 2
            cur = par * m.cap
            s0 = int(st.s0[p])
            n = int(st.n[p])
            ok = int(1)
            if wp.static(obs.has_row_start):
                code = obs.row_start(p, r, par, cur, s0, n, m, st, out)
                if code != 0:
                    P.fail(st, p, r, code)
                    ok = 0
            vmax, bad, loc0, chk0 = P.setup_sites(p, pid, r, par, cur, s0, n, 0, 1, m, st)
            if bad != 0:
                P.fail(st, p, r, ERR_FIELD)
                ok = 0
            elif not wp.isfinite(vmax):
                P.fail(st, p, r, ERR_NONFINITE)
                ok = 0
            tolv = m.tol * vmax
            iters = int(0)
            rel_res = wp.float64(0.0)
            if wp.static(plan.rollover):
                ok, iters, rel_res, s0, n = fixpoint(
                    p, pid, r, par, cur, s0, n, vmax, tolv, W, ok, 0, 1, zero, zero, m, st
                )
            if ok == 1:
                bonds_down(p, pid, r, r_begin, par, s0, n, vmax, tolv, W, iters, rel_res, m, st, out, net)
            r = r + 1

    return sweep_rows
