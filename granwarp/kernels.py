"""Kernel factories: one thread per pile, sweeping rows top-down (the CPU strategy).

`pile_kernels(plan)` returns (init, sweep) kernels specialised for a Plan and cached. The sweep
kernel advances every pile of a batch over rows [r_begin, r_end), so a host loop can launch it in
row chunks (progress, streaming) while the state of a pile stays on the device between launches:
the loads waiting for the next row, and the span [s0, s0 + n) of that row in the row buffers.
After the last row the span is the bottom row's.

Layout (mujoco_warp style): the batch index comes first in every array, `p = wp.tid()`; a kernel
takes its row range, then the structs of buffers.py: Model (read only), State, Outputs, Network. Buffers are (piles, capacity),
the load buffers (piles, 2 * capacity) in two halves used by alternate rows, so memory grows with
piles x width and not with the pile's depth (except the optional full network).
"""


import functools

import warp as wp

from .buffers import buffer_types
from .field import STREAM_Q, site_key, site_uniform
from .lattice import lattice_funcs
from .plan import ERR_CAPACITY, ERR_FIELD, ERR_NONFINITE, ERR_NOT_CONVERGED, Plan
from .row_solver import make_row_solver
from .site import bond_forces, site_stress

# histogram of V / v_scale at the measured depths: HIST_BINS bins of width 1 / HIST_PER_UNIT, then overflow
HIST_PER_UNIT = 256
HIST_BINS = 12 * HIST_PER_UNIT
FORCE_SUMS = 6  # per pile and depth: inner sites, sum V, sum V^2, sum V_i V_i+1, neighbour pairs, V == W


@wp.func
def hist_bin(v: wp.float64, scale: wp.float64) -> int:
    """Bin of a load in the histogram of V / v_scale (the last bin counts overflow)."""
    b = int(v / scale * wp.float64(HIST_PER_UNIT))
    if b > HIST_BINS:
        b = HIST_BINS
    return b

_DTYPES = {"float64": wp.float64, "float32": wp.float32}


def dtype_of(plan: Plan):
    return _DTYPES[plan.precision]


@functools.cache
def pile_kernels(plan: Plan):
    T = dtype_of(plan)
    periodic = plan.geometry == "layer"
    solver = make_row_solver(T, periodic)
    zero = T(0.0)
    use_rollover = plan.rollover
    use_weight = plan.weight
    field_mode = plan.field
    top_load = plan.top_load
    want_floor = plan.floor
    want_diag = plan.diagnostics
    want_net = plan.network
    want_stress = plan.stress
    want_forces = plan.forces
    want_chains = plan.chains
    measure = plan.measures_depths
    q_model = plan.model == "q"

    slot_k, _, _, draw_angles, is_inner = lattice_funcs(periodic, field_mode)
    Model, State, Outputs, Network, store_network = buffer_types(T)

    @wp.func
    def setup_site(
        p: int, s: int, V: T, a1: wp.float64, a2: wp.float64,
        t1: wp.array2d(dtype=T), t2: wp.array2d(dtype=T),
        hi: wp.array2d(dtype=T), lo: wp.array2d(dtype=T),
        R: wp.array2d(dtype=T), L: wp.array2d(dtype=T),
    ):
        x1 = T(a1)
        x2 = T(a2)
        t1[p, s] = x1
        t2[p, s] = x2
        if wp.static(use_rollover):
            hi[p, s] = V * wp.cos(x2) / wp.sin(x2)
            lo[p, s] = V * wp.cos(x1) / wp.sin(x1)
            R[p, s] = zero
            L[p, s] = zero

    @wp.kernel(module="unique", enable_backward=False)
    def init_kernel(m: Model, st: State):
        cap = m.cap
        weight = m.weight
        width = m.layer_width
        load = m.top_load
        load_site = m.top_site
        Vb = st.V
        Axb = st.Ax
        s0_state = st.s0
        n_state = st.n
        err_code = st.err_code
        err_row = st.err_row
        err_value = st.err_value
        res_max = st.res_max
        p = wp.tid()
        W = zero
        if wp.static(use_weight):
            W = weight
        err_code[p] = 0
        err_row[p] = -1
        err_value[p] = wp.float64(0.0)
        res_max[p] = wp.float64(0.0)
        if wp.static(periodic):
            s0_state[p] = 0
            n_state[p] = width
            for j in range(width):
                V = W
                if wp.static(top_load == "uniform"):
                    V = V + load
                if wp.static(top_load == "point"):
                    if j == load_site:
                        V = V + load
                Vb[p, j] = V
                Axb[p, j] = zero
        else:
            s0_state[p] = cap // 2
            n_state[p] = 1
            Vb[p, cap // 2] = W
            Axb[p, cap // 2] = zero

    @wp.kernel(module="unique", enable_backward=False)
    def sweep_kernel(r_begin: int, r_end: int, m: Model, st: State, out: Outputs, net: Network):
        # local names for the structs' fields keep the physics below readable
        n_rows = m.n_rows
        cap = m.cap
        seed = m.seed
        theta_min = m.theta_min
        theta_span = m.theta_span
        weight = m.weight
        tol = m.tol
        max_iter = m.max_iter
        pile_ids = m.pile_ids
        field1 = m.field1
        field2 = m.field2
        field_half = m.field_half
        depth_slot = m.depth_slot
        v_scale = m.v_scale
        window = m.window
        w0 = m.w0
        chain_factor = m.chain_factor
        Vb = st.V
        Axb = st.Ax
        t1 = st.t1
        t2 = st.t2
        hi = st.hi
        lo = st.lo
        R = st.R
        L = st.L
        F1 = st.F1
        F2 = st.F2
        s0_state = st.s0
        n_state = st.n
        err_code = st.err_code
        err_row = st.err_row
        err_value = st.err_value
        res_max = st.res_max
        site_bal = out.site_bal
        width_out = out.widths
        rolled_out = out.rolled
        iters_out = out.iters
        floor_fx = out.floor_fx
        floor_v = out.floor_v
        stress_out = out.stress
        force_sums = out.force_sums
        force_hist = out.force_hist
        chain_out = out.chains
        p = wp.tid()
        pid = pile_ids[p]
        W = zero
        if wp.static(use_weight):
            W = weight
        r = int(r_begin)
        while r < r_end and err_code[p] == 0:
            par = r % 2
            cur = par * cap
            nxt = (1 - par) * cap
            s0 = int(s0_state[p])
            n = int(n_state[p])
            vmax = zero
            for j in range(n):
                s = s0 + j
                V = Vb[p, cur + s]
                if wp.static(not q_model):
                    a1, a2, ok = draw_angles(pid, r, slot_k(s, par, cap), seed, theta_min, theta_span,
                                             field1, field2, field_half)
                    if ok == 0:
                        err_code[p] = ERR_FIELD
                        err_row[p] = r
                    setup_site(p, s, V, a1, a2, t1, t2, hi, lo, R, L)
                vmax = wp.max(vmax, V)
            if not wp.isfinite(vmax):
                err_code[p] = ERR_NONFINITE
                err_row[p] = r
            tolv = tol * vmax
            iters = int(0)
            rel_res = wp.float64(0.0)

            if wp.static(use_rollover):
                status = int(0)  # 0: iterating, 1: solved, 2: failed
                if err_code[p] != 0:
                    status = 2
                while status == 0:
                    res = solver.residual(p, s0, n, cur, Axb, hi, lo, R, L)
                    if not wp.isfinite(res):
                        err_code[p] = ERR_NONFINITE
                        err_row[p] = r
                        status = 2
                    elif res <= tolv:
                        rel_res = wp.float64(res / vmax)
                        status = 1
                        if wp.static(not periodic):
                            # buttresses: an end that pushes outward above tolerance gets a neighbour
                            grow = int(0)
                            sb = int(0)
                            if R[p, s0 + n - 1] > tolv:
                                grow = 1
                                sb = s0 + n
                            elif L[p, s0] > tolv:
                                grow = -1
                                sb = s0 - 1
                            if grow != 0:
                                if sb < 0 or sb >= cap:
                                    err_code[p] = ERR_CAPACITY
                                    err_row[p] = r
                                    status = 2
                                else:
                                    a1, a2, ok = draw_angles(pid, r, slot_k(sb, par, cap), seed, theta_min,
                                                             theta_span, field1, field2, field_half)
                                    if ok == 0:
                                        err_code[p] = ERR_FIELD
                                        err_row[p] = r
                                        status = 2
                                    else:
                                        Vb[p, cur + sb] = W
                                        Axb[p, cur + sb] = zero
                                        setup_site(p, sb, W, a1, a2, t1, t2, hi, lo, R, L)
                                        n = n + 1
                                        if grow < 0:
                                            s0 = s0 - 1
                                        status = 0
                    elif iters >= max_iter:
                        err_code[p] = ERR_NOT_CONVERGED
                        err_row[p] = r
                        err_value[p] = wp.float64(res / vmax)
                        status = 2
                    else:
                        solver.sweep_pair(p, s0, n, cur, Axb, hi, lo, R, L)
                        iters = iters + 1
                if wp.static(not periodic):
                    # what is left of an outward push at an open end is round-off: the bonds carry it
                    R[p, s0 + n - 1] = zero
                    L[p, s0] = zero

            if err_code[p] == 0:
                res_max[p] = wp.max(res_max[p], rel_res)
                # next row's span and fresh loads
                s0n = int(0)
                nn = n
                last = r + 1 >= n_rows
                if wp.static(not periodic):
                    s0n = s0 - 1 + par
                    nn = n + 1
                    if not last and (s0n < 0 or s0n + nn > cap):
                        err_code[p] = ERR_CAPACITY
                        err_row[p] = r
                        last = True
                if not last:
                    for j in range(nn):
                        Vb[p, nxt + s0n + j] = W
                        Axb[p, nxt + s0n + j] = zero
                check = zero
                rolled = int(0)
                d = int(-1)
                if wp.static(measure):
                    d = depth_slot[r]
                prev_inner = int(0)
                row_bal = wp.float64(0.0)
                prev_v = wp.float64(0.0)
                first_v = wp.float64(0.0)
                for j in range(n):
                    s = s0 + j
                    V = Vb[p, cur + s]
                    gx = Axb[p, cur + s]
                    Rs = zero
                    Ls = zero
                    if wp.static(use_rollover):
                        Rs = R[p, s]
                        Ls = L[p, s]
                        gx = solver.received_x(p, j, s0, n, cur, Axb, R, L) - Rs + Ls
                        if Rs > tolv or Ls > tolv:
                            rolled = rolled + 1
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
                        if wp.static(field_mode == "hash"):
                            q = T(site_uniform(site_key(seed, pid, r, slot_k(s, par, cap)), STREAM_Q))
                        f1 = q * V
                        f2 = V - f1
                    else:
                        x1 = t1[p, s]
                        x2 = t2[p, s]
                        c1 = wp.cos(x1)
                        s1 = wp.sin(x1)
                        c2 = wp.cos(x2)
                        s2 = wp.sin(x2)
                        f1, f2 = bond_forces(V, gx, c1, s1, c2, s2)
                    check = check + f1 + f2
                    if wp.static(want_diag):
                        # how well the two bonds carry the site's load, in the kernel's precision
                        bx = wp.abs(f2 * c2 - f1 * c1 - gx)
                        by = wp.abs(f1 * s1 + f2 * s2 - V)
                        row_bal = wp.max(row_bal, wp.float64(wp.max(bx, by) / vmax))
                    if not last:
                        sl = s - 1 + par
                        sr = s + par
                        if wp.static(periodic):
                            sl = (sl + n) % n
                            sr = sr % n
                        Vb[p, nxt + sl] = Vb[p, nxt + sl] + f1 * s1
                        Axb[p, nxt + sl] = Axb[p, nxt + sl] - f1 * c1
                        Vb[p, nxt + sr] = Vb[p, nxt + sr] + f2 * s2
                        Axb[p, nxt + sr] = Axb[p, nxt + sr] + f2 * c2
                    if wp.static(want_floor):
                        if r == n_rows - 1:
                            floor_fx[p, s] = gx
                            floor_v[p, s] = V
                    if wp.static(want_chains):
                        F1[p, s] = f1
                        F2[p, s] = f2
                    if wp.static(want_stress):
                        if d >= 0:
                            kk = slot_k(s, par, cap)
                            w = (kk + window + 2 * window * w0) // (2 * window)
                            sxx, syy, sxy = site_stress(f1, f2, c1, s1, c2, s2, Rs + Ls)
                            inv = wp.float64(1.0) / wp.float64(window)
                            stress_out[p, d, w, 0] = stress_out[p, d, w, 0] + wp.float64(sxx) * inv
                            stress_out[p, d, w, 1] = stress_out[p, d, w, 1] + wp.float64(syy) * inv
                            stress_out[p, d, w, 2] = stress_out[p, d, w, 2] + wp.float64(sxy) * inv
                    if wp.static(want_forces):
                        if d >= 0:
                            inner = is_inner(slot_k(s, par, cap), r)
                            if inner == 1:
                                vd = wp.float64(V)
                                force_sums[p, d, 0] = force_sums[p, d, 0] + wp.float64(1.0)
                                force_sums[p, d, 1] = force_sums[p, d, 1] + vd
                                force_sums[p, d, 2] = force_sums[p, d, 2] + vd * vd
                                if prev_inner == 1:
                                    force_sums[p, d, 3] = force_sums[p, d, 3] + vd * prev_v
                                    force_sums[p, d, 4] = force_sums[p, d, 4] + wp.float64(1.0)
                                if j == 0:
                                    first_v = vd
                                if V - W <= tolv:
                                    force_sums[p, d, 5] = force_sums[p, d, 5] + wp.float64(1.0)
                                wp.atomic_add(force_hist, d, hist_bin(vd, v_scale[d]), 1)
                                prev_v = vd
                            prev_inner = inner
                    if wp.static(want_net):
                        store_network(net, p, r - r_begin, j, V, Axb[p, cur + s], f1, f2, Rs, Ls)
                if wp.static(want_forces and periodic):
                    # the ring closes: the last site neighbours the first
                    if d >= 0:
                        force_sums[p, d, 3] = force_sums[p, d, 3] + prev_v * first_v
                        force_sums[p, d, 4] = force_sums[p, d, 4] + wp.float64(1.0)
                if wp.static(want_chains):
                    threshold = chain_factor * check / T(2 * n)
                    total = int(0)
                    inside = int(0)
                    for j in range(n):
                        s = s0 + j
                        strong = int(0)
                        if F1[p, s] > threshold:
                            strong = strong + 1
                        if F2[p, s] > threshold:
                            strong = strong + 1
                        total = total + strong
                        if is_inner(slot_k(s, par, cap), r) == 1:
                            inside = inside + strong
                    chain_out[p, r, 0] = total
                    chain_out[p, r, 1] = inside
                if not wp.isfinite(check) and err_code[p] == 0:
                    err_code[p] = ERR_NONFINITE
                    err_row[p] = r
                if wp.static(want_net):
                    net.s0[p, r - r_begin] = s0
                width_out[p, r] = n
                if wp.static(want_diag):
                    rolled_out[p, r] = rolled
                    iters_out[p, r] = iters
                    site_bal[p] = wp.max(site_bal[p], row_bal)
                if err_code[p] == 0:
                    if last:
                        s0_state[p] = s0
                        n_state[p] = n
                    else:
                        s0_state[p] = s0n
                        n_state[p] = nn
            r = r + 1

    return init_kernel, sweep_kernel
