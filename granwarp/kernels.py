"""Kernel factories: one thread per pile, sweeping rows top-down (the CPU strategy).

`pile_kernels(plan)` returns (init, sweep) kernels specialised for a Plan and cached. The sweep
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

import numpy as np

import warp as wp

from .buffers import buffer_types
from .field import STREAM_Q, site_key, site_uniform
from .lattice import lattice_funcs
from .plan import ERR_CAPACITY, ERR_FIELD, ERR_NONFINITE, ERR_NOT_CONVERGED, Plan
from .row_observables import row_observables
from .row_setup import row_setup
from .response_funcs import response_funcs
from .row_solver import make_row_solver
from .site import bond_forces

# histogram of the inner-site loads at the measured depths, in fine bins of log2(V / v_scale):
# HIST_PER_OCTAVE bins per octave from 2^HIST_LOG2_MIN to 2^HIST_LOG2_MAX (bins 1 .. HIST_BINS), bin 0
# below, bin HIST_BINS + 1 above. Fine bins 0.034% wide in f lie many to an output bin of f = V / <V>
# (log or linear; <V> is known only at the end), so apportioning each fine bin by overlap
# (ForceStats.density) is within 1% of the exact count in every bin of 100 sites or more (measured up
# to 0.9%, tests/test_pf_exact.py): what is left is one straddled fine bin at each edge. Sites that carry only their own weight (V - W <= tol, the arching
# point mass) are counted apart (force_sums[..., 5]) and not histogrammed: a point mass must land in one
# output bin, not be spread over a fine bin's width.
HIST_PER_OCTAVE = 2048
HIST_LOG2_MIN = -10
HIST_LOG2_MAX = 6
HIST_BINS = (HIST_LOG2_MAX - HIST_LOG2_MIN) * HIST_PER_OCTAVE
HIST_SLOTS = HIST_BINS + 2
HIST_XMIN = 2.0 ** HIST_LOG2_MIN
FORCE_SUMS = 6  # per pile and depth: inner sites, sum V, sum V^2, sum V_i V_i+1, neighbour pairs, V == W


@wp.func
def hist_bin(v: wp.float64, scale: wp.float64) -> int:
    """Fine bin of a load in the histogram of log2(V / v_scale) (see HIST_PER_OCTAVE)."""
    x = v / scale
    if x < wp.float64(HIST_XMIN):
        return 0
    b = int(wp.floor((wp.log2(x) - wp.float64(HIST_LOG2_MIN)) * wp.float64(HIST_PER_OCTAVE))) + 1
    return wp.min(b, HIST_BINS + 1)


def hist_bins_numpy(v: np.ndarray, scale: float) -> np.ndarray:
    """hist_bin on the host, for checks and synthetic data (same arithmetic as the kernel)."""
    x = np.asarray(v, dtype=np.float64) / scale
    with np.errstate(divide="ignore"):
        b = np.floor((np.log2(x) - HIST_LOG2_MIN) * HIST_PER_OCTAVE).astype(np.int64) + 1
    b = np.where(x < 2.0 ** HIST_LOG2_MIN, 0, b)
    return np.minimum(b, HIST_BINS + 1)


def hist_edges() -> np.ndarray:
    """Lower edges of the slots (0 for the underflow slot), then the top edge, in units of v_scale."""
    inner = 2.0 ** (HIST_LOG2_MIN + np.arange(HIST_BINS + 1) / HIST_PER_OCTAVE)
    return np.concatenate([[0.0], inner])


_DTYPES = {"float64": wp.float64, "float32": wp.float32}


def dtype_of(plan: Plan):
    return _DTYPES[plan.precision]


@functools.cache
def pile_kernels(plan: Plan):
    T = dtype_of(plan)
    periodic = plan.geometry == "layer"
    solver = make_row_solver(T, periodic)
    zero = T(0.0)
    q_model = plan.model == "q"

    slot_k, _, _, draw_angles, is_inner = lattice_funcs(periodic, plan.field)
    Model, State, Outputs, Network, store_network = buffer_types(T)
    setup_site, outward_site, add_site, settled_loads = row_setup(T, periodic, plan.field, plan.rollover)
    bond_trig, balance_error, stress_window, add_stress, strong_bonds = row_observables(T)
    resp = response_funcs(T, periodic)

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
            if wp.static(plan.response):
                if r == m.force_row:
                    code = resp.add_point_force(p, par, cur, s0, n, m, st)
                    if code != 0:
                        st.err_code[p] = code
                        st.err_row[p] = r
            vmax = zero
            for j in range(n):
                s = s0 + j
                V = st.V[p, cur + s]
                if wp.static(not q_model):
                    a1, a2, ok = draw_angles(pid, r, slot_k(s, par, m.cap), m.seed, m.theta_min, m.theta_span,
                                             m.field1, m.field2, m.field_half)
                    if ok == 0:
                        st.err_code[p] = ERR_FIELD
                        st.err_row[p] = r
                    setup_site(p, s, V, a1, a2, st)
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
                while status == 0:
                    res = solver.residual(p, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
                    if not wp.isfinite(res):
                        st.err_code[p] = ERR_NONFINITE
                        st.err_row[p] = r
                        status = 2
                    elif res <= tolv:
                        rel_res = wp.float64(res / vmax)
                        status = 1
                        if wp.static(not periodic):
                            # buttresses: an end that pushes outward above tolerance gets a neighbour
                            code, grow, sb, a1, a2 = outward_site(p, pid, r, par, s0, n, tolv, m, st)
                            if code != 0:
                                st.err_code[p] = code
                                st.err_row[p] = r
                                status = 2
                            elif grow != 0:
                                add_site(p, cur, sb, W, a1, a2, st)
                                n = n + 1
                                if grow < 0:
                                    s0 = s0 - 1
                                status = 0
                    elif iters >= m.max_iter:
                        st.err_code[p] = ERR_NOT_CONVERGED
                        st.err_row[p] = r
                        st.err_value[p] = wp.float64(res / vmax)
                        status = 2
                    else:
                        solver.sweep_pair(p, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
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
                rolled = int(0)
                d = int(-1)
                if wp.static(plan.measures_depths):
                    d = m.depth_slot[r]
                prev_inner = int(0)
                row_bal = wp.float64(0.0)
                prev_v = wp.float64(0.0)
                first_v = wp.float64(0.0)
                for j in range(n):
                    s = s0 + j
                    V, gx, Rs, Ls = settled_loads(p, j, s0, n, cur, st)
                    if wp.static(plan.rollover):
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
                        if wp.static(plan.field == "hash"):
                            q = T(site_uniform(site_key(m.seed, pid, r, slot_k(s, par, m.cap)), STREAM_Q))
                        f1 = q * V
                        f2 = V - f1
                    else:
                        c1, s1, c2, s2 = bond_trig(p, s, st)
                        f1, f2 = bond_forces(V, gx, c1, s1, c2, s2)
                    check = check + f1 + f2
                    if wp.static(plan.diagnostics):
                        row_bal = wp.max(row_bal, balance_error(V, gx, f1, f2, c1, s1, c2, s2, vmax))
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
                    if wp.static(plan.floor):
                        if r == m.n_rows - 1:
                            out.floor_fx[p, s] = gx
                            out.floor_v[p, s] = V
                    if wp.static(plan.chains):
                        st.F1[p, s] = f1
                        st.F2[p, s] = f2
                    if wp.static(plan.stress):
                        if d >= 0:
                            w = stress_window(slot_k(s, par, m.cap), m)
                            add_stress(p, d, w, f1, f2, c1, s1, c2, s2, Rs + Ls, m, out)
                    if wp.static(plan.forces):
                        if d >= 0:
                            inner = is_inner(slot_k(s, par, m.cap), r)
                            if inner == 1:
                                vd = wp.float64(V)
                                out.force_sums[p, d, 0] = out.force_sums[p, d, 0] + wp.float64(1.0)
                                out.force_sums[p, d, 1] = out.force_sums[p, d, 1] + vd
                                out.force_sums[p, d, 2] = out.force_sums[p, d, 2] + vd * vd
                                if prev_inner == 1:
                                    out.force_sums[p, d, 3] = out.force_sums[p, d, 3] + vd * prev_v
                                    out.force_sums[p, d, 4] = out.force_sums[p, d, 4] + wp.float64(1.0)
                                if j == 0:
                                    first_v = vd
                                if V - W <= tolv:
                                    out.force_sums[p, d, 5] = out.force_sums[p, d, 5] + wp.float64(1.0)
                                else:
                                    wp.atomic_add(out.force_hist, d, hist_bin(vd, m.v_scale[d]), 1)
                                prev_v = vd
                            prev_inner = inner
                    if wp.static(plan.response):
                        if d >= 0:
                            resp.keep_loads(p, d, s, V, st.Ax[p, cur + s], out)
                    if wp.static(plan.network):
                        store_network(net, p, r - r_begin, j, V, st.Ax[p, cur + s], f1, f2, Rs, Ls)
                if wp.static(plan.forces and periodic):
                    # the ring closes: the last site neighbours the first
                    if d >= 0:
                        out.force_sums[p, d, 3] = out.force_sums[p, d, 3] + prev_v * first_v
                        out.force_sums[p, d, 4] = out.force_sums[p, d, 4] + wp.float64(1.0)
                if wp.static(plan.chains):
                    threshold = m.chain_factor * check / T(2 * n)
                    total = int(0)
                    inside = int(0)
                    for j in range(n):
                        s = s0 + j
                        strong = strong_bonds(p, s, threshold, st)
                        total = total + strong
                        if is_inner(slot_k(s, par, m.cap), r) == 1:
                            inside = inside + strong
                    out.chains[p, r, 0] = total
                    out.chains[p, r, 1] = inside
                if not wp.isfinite(check) and st.err_code[p] == 0:
                    st.err_code[p] = ERR_NONFINITE
                    st.err_row[p] = r
                if wp.static(plan.network):
                    net.s0[p, r - r_begin] = s0
                out.widths[p, r] = n
                if wp.static(plan.diagnostics):
                    out.rolled[p, r] = rolled
                    out.iters[p, r] = iters
                    out.site_bal[p] = wp.max(out.site_bal[p], row_bal)
                if st.err_code[p] == 0:
                    if last:
                        st.s0[p] = s0
                        st.n[p] = n
                    else:
                        st.s0[p] = s0n
                        st.n[p] = nn
            r = r + 1

    return init_kernel, sweep_kernel
