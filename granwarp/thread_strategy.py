"""Kernel factories: one thread per pile, sweeping rows top-down (the CPU strategy).

`pile_kernels(plan)` returns (init, sweep) kernels specialised for a Plan and cached; the plan's
observables come in through observables/device.py (`observers`), which this file never names. The sweep
kernel advances every pile of a batch over rows [r_begin, r_end), so a host loop can launch it in
row chunks (progress, streaming) while the state of a pile stays on the device between launches:
the loads waiting for the next row, and the span [s0, s0 + n) of that row in the row buffers.
After the last row the span is the bottom row's.

Layout (mujoco_warp style): the batch index comes first in every array, `p = wp.tid()`; a kernel
takes its row range, then the structs of buffers.py: Model (read only), State, Outputs, Network.
Buffers are (piles, capacity), the load buffers (piles, 2 * capacity) in two halves used by
alternate rows, so memory grows with piles x width and not with the pile's depth (except the
optional full network).
"""


import functools

import warp as wp

from .field import STREAM_Q, site_key, site_uniform
from .strategy_parts import strategy_parts
from .plan import ERR_CAPACITY, ERR_FIELD, ERR_NONFINITE, ERR_NOT_CONVERGED, Plan
from .site import bond_forces


@functools.cache
def pile_kernels(plan: Plan):
    P = strategy_parts(plan, True)
    T, periodic, zero, solver, obs = P.T, P.periodic, P.zero, P.solver, P.obs
    Model, State, Outputs, Network = P.Model, P.State, P.Outputs, P.Network
    q_model = plan.model == "q"
    keep_forces = obs.keeps_row_forces

    @wp.kernel(module="unique", enable_backward=False)
    def init_kernel(m: Model, st: State):
        p = wp.tid()
        W = zero
        if wp.static(plan.weight):
            W = m.weight
        st.err_code[p] = 0
        st.err_row[p] = -1
        st.err_value[p] = wp.float64(0.0)
        st.res_max[p] = wp.float64(0.0)
        if wp.static(periodic):
            st.s0[p] = 0
            st.n[p] = m.layer_width
            for j in range(m.layer_width):
                V = W
                if wp.static(plan.top_load == "uniform"):
                    V = V + m.top_load
                if wp.static(plan.top_load == "point"):
                    if j == m.top_site:
                        V = V + m.top_load
                st.V[p, j] = V
                st.Ax[p, j] = zero
        else:
            st.s0[p] = m.cap // 2
            st.n[p] = 1
            st.V[p, m.cap // 2] = W
            st.Ax[p, m.cap // 2] = zero

    @wp.kernel(module="unique", enable_backward=False)
    def sweep_kernel(r_begin: int, r_end: int, m: Model, st: State, out: Outputs, net: Network):
        p = wp.tid()
        pid = m.pile_ids[p]
        W = zero
        if wp.static(plan.weight):
            W = m.weight
        r = int(r_begin)
        while r < r_end and st.err_code[p] == 0:
            par = r % 2
            cur = par * m.cap
            nxt = (1 - par) * m.cap
            s0 = int(st.s0[p])
            n = int(st.n[p])
            if wp.static(obs.has_row_start):
                code = obs.row_start(p, r, par, cur, s0, n, m, st, out)
                if code != 0:
                    st.err_code[p] = code
                    st.err_row[p] = r
            vmax = zero
            for j in range(n):
                s = s0 + j
                V = st.V[p, cur + s]
                if wp.static(not q_model):
                    a1, a2, ok = P.draw_angles(pid, r, P.slot_k(s, par, m.cap), m.seed, m.theta_min, m.theta_span,
                                             m.field1, m.field2, m.field_half)
                    if ok == 0:
                        st.err_code[p] = ERR_FIELD
                        st.err_row[p] = r
                    P.setup_site(p, s, V, a1, a2, st)
                vmax = wp.max(vmax, V)
            if not wp.isfinite(vmax):
                st.err_code[p] = ERR_NONFINITE
                st.err_row[p] = r
            tolv = m.tol * vmax
            iters = int(0)
            rel_res = wp.float64(0.0)

            if wp.static(plan.rollover):
                status = int(0)  # 0: iterating, 1: solved, 2: failed
                if st.err_code[p] != 0:
                    status = 2
                # on a line the sweep pair is one run of contacts with no outer pushes, whose backward
                # sweep takes the residual of every site (row_solver.run_backward): the whole row is
                # read for the residual only at the start and after a buttress grows
                full = int(1)
                loc_f = zero
                chk_f = zero
                while status == 0:
                    res = zero
                    if wp.static(periodic) or full == 1:
                        res = solver.residual(p, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
                    else:
                        res = loc_f
                        if not wp.isfinite(chk_f):
                            res = chk_f
                    if not wp.isfinite(res):
                        st.err_code[p] = ERR_NONFINITE
                        st.err_row[p] = r
                        status = 2
                    elif res <= tolv:
                        rel_res = wp.float64(res / vmax)
                        status = 1
                        if wp.static(not periodic):
                            # buttresses: an end that pushes outward above tolerance gets a neighbour
                            code, grow, sb, a1, a2 = P.outward_site(p, pid, r, par, s0, n, tolv, m, st)
                            if code != 0:
                                st.err_code[p] = code
                                st.err_row[p] = r
                                status = 2
                            elif grow != 0:
                                P.add_site(p, cur, sb, W, a1, a2, st)
                                n = n + 1
                                if grow < 0:
                                    s0 = s0 - 1
                                status = 0
                                full = 1
                    elif iters >= m.max_iter:
                        st.err_code[p] = ERR_NOT_CONVERGED
                        st.err_row[p] = r
                        st.err_value[p] = wp.float64(res / vmax)
                        status = 2
                    else:
                        if wp.static(periodic):
                            solver.sweep_pair(p, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
                        else:
                            solver.run_forward(p, -1, n, zero, zero, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
                            loc_f, chk_f = solver.run_backward(p, -1, n, zero, zero, s0, n, cur,
                                                               st.Ax, st.hi, st.lo, st.R, st.L)
                            full = 0
                        iters = iters + 1
                if wp.static(not periodic):
                    # what is left of an outward push at an open end is round-off: the bonds carry it
                    st.R[p, s0 + n - 1] = zero
                    st.L[p, s0] = zero

            if st.err_code[p] == 0:
                st.res_max[p] = wp.max(st.res_max[p], rel_res)
                # next row's span and fresh loads
                s0n = int(0)
                nn = n
                last = r + 1 >= m.n_rows
                if wp.static(not periodic):
                    s0n = s0 - 1 + par
                    nn = n + 1
                    if not last and (s0n < 0 or s0n + nn > m.cap):
                        st.err_code[p] = ERR_CAPACITY
                        st.err_row[p] = r
                        last = True
                if not last:
                    for j in range(nn):
                        st.V[p, nxt + s0n + j] = W
                        st.Ax[p, nxt + s0n + j] = zero
                check = zero
                d = int(-1)
                if wp.static(obs.uses_depths):
                    d = m.depth_slot[r]
                if wp.static(obs.has_hooks):
                    rc = obs.row_ctx(p, pid, r, r_begin, par, s0, n, cur, d, vmax, tolv, W, iters, m)
                    sums = obs.vecS()
                    maxs = obs.vecM()
                for j in range(n):
                    s = s0 + j
                    V, gx, Rs, Ls = P.settled_loads(p, j, s0, n, cur, st)
                    c1 = zero
                    s1 = T(1.0)
                    c2 = zero
                    s2 = T(1.0)
                    f1 = zero
                    f2 = zero
                    if wp.static(q_model):
                        # the scalar q-model (SPEC section 6): a fraction q of the load goes down-left,
                        # 1 - q down-right, as vertical "bonds"; q is keyed like the angles
                        q = T(0.5)
                        if wp.static(plan.field == "hash"):
                            q = T(site_uniform(site_key(m.seed, pid, r, P.slot_k(s, par, m.cap)), STREAM_Q))
                        f1 = q * V
                        f2 = V - f1
                    else:
                        c1, s1, c2, s2 = P.bond_trig(p, s, st)
                        f1, f2 = bond_forces(V, gx, c1, s1, c2, s2)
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
                    if wp.static(obs.has_site):
                        c = obs.make_site(rc, j, s, V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2)
                        sums, maxs = obs.site(c, m, st, out, sums, maxs)
                    if wp.static(plan.network):
                        P.store_network(net, p, r - r_begin, j, V, st.Ax[p, cur + s], f1, f2, Rs, Ls)
                if wp.static(obs.has_hooks):
                    rc.total_f = check
                if wp.static(obs.has_site):
                    obs.row_end(rc, m, st, out, sums, maxs)
                if wp.static(obs.has_pass2):
                    sums2 = obs.vecS2()
                    for j in range(n):
                        sums2 = obs.site2(obs.bond_site(rc, j, st), m, st, out, sums2)
                    obs.row_end2(rc, m, st, out, sums2)
                if wp.static(obs.has_segments):
                    obs.segments(rc, 0, 1, m, st, out)
                if not wp.isfinite(check) and st.err_code[p] == 0:
                    st.err_code[p] = ERR_NONFINITE
                    st.err_row[p] = r
                if wp.static(plan.network):
                    net.s0[p, r - r_begin] = s0
                out.widths[p, r] = n
                if st.err_code[p] == 0:
                    if last:
                        st.s0[p] = s0
                        st.n[p] = n
                    else:
                        st.s0[p] = s0n
                        st.n[p] = nn
            r = r + 1

    return init_kernel, sweep_kernel
