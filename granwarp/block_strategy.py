"""The block strategy: one block of threads per pile, parallel within each row (for CUDA).

`block_kernel(plan, block_dim)` returns a kernel for `wp.launch_tiled(dim=[piles], block_dim=...)`:
`p, lane = wp.tid()`. The threads of a block share a pile's row buffers (the same structs as the CPU
strategy, see buffers.py) and step through the rows together; Warp's tile reductions are the block's
barriers and broadcasts. Per row:

1. set up the sites (angles, the bonds' x capacities hi, lo), lanes taking sites in turn;
2. the rollover fixpoint on the device, with no host round trip: each lane owns a contiguous run of
   contacts and, per iteration, reads the two boundary pushes its neighbours own, then solves its run
   with a forward and a backward sweep of exact contact solves (site.contact_pushes, as the CPU's row
   solver); a block-wide max of the SPEC residual decides convergence; buttresses as on the CPU;
3. bond forces per site, then the plan's observables (observables/device.py, never named here): their
   per-row sums and maxima reduced over the block's lanes (deterministic for a block size), a second
   pass where they ask for one, and their segments one lane each;
4. the next row's loads gathered from each site's two ancestors (no write conflicts).

Reading the neighbours' boundary values only between barriers makes the result independent of thread
scheduling; it agrees with the CPU strategy to round-off (the fixpoint is unique). With
`wp.config.enable_cpu_blocks` the same kernel runs on the CPU, which is how the tests check it.
"""

import functools

import warp as wp

from .strategy_parts import strategy_parts
from .plan import ERR_CAPACITY, ERR_FIELD, ERR_NONFINITE, ERR_NOT_CONVERGED, Plan
from .site import bond_forces, push_residual



# How a lane runs its contacts. "reload": each contact reads its inputs from the row buffers, including
# the push the contact before it just stored (the earlier code); "carry": that push stays in a
# register; "lean": every value a contact shares with the next (the push, the shared site's Ax) stays
# in registers, the next contact's inputs are loaded before this contact's store, and the forward
# sweep does not store the L pushes that the backward sweep overwrites before anything reads them;
# "fused": lean, and the backward sweep also takes the residual of each site it leaves final, so that
# only the sites at the runs' ends are read again for the convergence test (a whole pass over the row
# only at its start and after a buttress grows). All four give the same bits
# (tests/test_block_strategy.py); they are kept to be timed against each other on a GPU (benchmarks/gpu_tune.py --sweeps), and the
# default stays the one last timed there until a GPU says otherwise: the others need more registers
# (ptxas for sm_90: 189 and 228 against 168 for the plain rows), so fewer blocks fit an SM.
SWEEP = "reload"
SWEEPS = ("fused", "lean", "carry", "reload")
# Whether setup stores each site's cos and sin (the thread strategy does: 0.78x the CPU time) or its
# angles, the forces and the gather taking cos and sin again (two arrays fewer: 168 registers against
# 182 on sm_90, one block more per SM). The same bits; to be timed on a GPU like SWEEP.
CACHE_TRIG = False


def block_kernel(plan: Plan, block_dim: int, max_registers: int = 0):
    return _block_kernel(plan, block_dim, max_registers, SWEEP, CACHE_TRIG)


@functools.cache
def _block_kernel(plan: Plan, block_dim: int, max_registers: int, sweep: str, cache_trig: bool):
    if sweep not in SWEEPS:
        raise ValueError(f"sweep must be one of {SWEEPS}, not {sweep!r}")
    fused = sweep == "fused"
    if plan.model != "vector":
        raise ValueError("the block strategy runs the vector model")
    P = strategy_parts(plan, cache_trig)
    BD = block_dim
    T, periodic, zero, solver, obs = P.T, P.periodic, P.zero, P.solver, P.obs
    Model, State, Outputs, Network = P.Model, P.State, P.Outputs, P.Network
    NM = obs.NM
    contact = solver.update_contact
    values = solver.contact_values
    r_left = solver.push_left_of
    l_right = solver.push_right_of

    @wp.func
    def owned_contact(p: int, t: int, c_lo: int, c_hi: int, rb: T, lb: T, s0: int, n: int, base: int,
                      st: State):
        # a lane's contact t: at the ends of its run the outer pushes come from the snapshot rb, lb
        Rl = rb
        if t > c_lo:
            Rl = r_left(p, t, s0, n, st.R)
        Lr = lb
        if t < c_hi - 1:
            Lr = l_right(p, t, s0, n, st.L)
        contact(p, t, s0, n, base, Rl, Lr, st.Ax, st.hi, st.lo, st.R, st.L)

    @wp.func
    def carry_forward(p: int, c_lo: int, c_hi: int, rb: T, lb: T, s0: int, n: int, base: int, st: State):
        # left to right: contact t's left push is the R that contact t - 1 of this run just solved
        Rl = rb
        for t in range(c_lo, c_hi):
            Lr = lb
            if t < c_hi - 1:
                Lr = l_right(p, t, s0, n, st.L)
            Ra, Lb = values(p, t, s0, n, base, Rl, Lr, st.Ax, st.hi, st.lo, st.R, st.L)
            Rl = Ra

    @wp.func
    def carry_backward(p: int, c_lo: int, c_hi: int, rb: T, lb: T, s0: int, n: int, base: int, st: State):
        # right to left: contact t's right push is the L that contact t + 1 just solved
        Lr = lb
        for i in range(c_hi - c_lo):
            t = c_hi - 1 - i
            Rl = rb
            if t > c_lo:
                Rl = r_left(p, t, s0, n, st.R)
            Ra, Lb = values(p, t, s0, n, base, Rl, Lr, st.Ax, st.hi, st.lo, st.R, st.L)
            Lr = Lb

    @wp.func
    def barrier_max(x: T) -> T:
        return wp.tile_max(wp.tile(x))[0]

    @wp.func
    def barrier_sum_i(x: int) -> int:
        return wp.tile_sum(wp.tile(x))[0]

    @wp.func
    def barrier_sum(x: T) -> T:
        return wp.tile_sum(wp.tile(x))[0]

    # max_registers caps registers per thread on CUDA (occupancy against spills); 0: nvcc's choice
    opts = {"cuda_max_registers": max_registers} if max_registers else {}

    @wp.kernel(module="unique", enable_backward=False, **opts)
    def block_sweep(r_begin: int, r_end: int, m: Model, st: State, out: Outputs, net: Network):
        p, lane = wp.tid()
        pid = m.pile_ids[p]
        W = zero
        if wp.static(plan.weight):
            W = m.weight
        ok = int(1)
        if st.err_code[p] != 0:
            ok = 0
        r = int(r_begin)
        while r < r_end and ok == 1:
            par = r % 2
            cur = par * m.cap
            nxt = (1 - par) * m.cap
            s0 = int(st.s0[p])
            n = int(st.n[p])
            if wp.static(obs.has_row_start):
                if lane == 0:
                    code = obs.row_start(p, r, par, cur, s0, n, m, st, out)
                    if code != 0:
                        st.err_code[p] = code
                        st.err_row[p] = r
                barrier_max(zero)
                if st.err_code[p] != 0:
                    ok = 0
            # 1. set up the row's sites
            local_max = zero
            bad = int(0)
            j = int(lane)
            while j < n:
                s = s0 + j
                a1, a2, good = P.draw_angles(pid, r, P.slot_k(s, par, m.cap), m.seed, m.theta_min, m.theta_span,
                                      m.field1, m.field2, m.field_half)
                if good == 0:
                    bad = 1
                V = st.V[p, cur + s]
                P.setup_site(p, s, V, a1, a2, st)
                local_max = wp.max(local_max, V)
                j += BD
            vmax = barrier_max(local_max)
            if barrier_sum_i(bad) > 0:
                ok = 0
                if lane == 0:
                    st.err_code[p] = ERR_FIELD
                    st.err_row[p] = r
            elif not wp.isfinite(vmax):
                ok = 0
                if lane == 0:
                    st.err_code[p] = ERR_NONFINITE
                    st.err_row[p] = r
            tolv = m.tol * vmax
            iters = int(0)
            rel_res = wp.float64(0.0)

            # 2. the rollover fixpoint
            if wp.static(plan.rollover):
                status = int(0)
                if ok == 0:
                    status = 2
                # the fused sweep's residual of its runs' interior sites; full = 1: read the whole row
                full = int(1)
                loc_f = zero
                chk_f = zero
                c_lo = int(0)
                c_hi = int(0)
                while status == 0:
                    # residual of the SPEC's equations over the row (block-wide max)
                    loc = zero
                    chk = zero
                    if full == 1:
                        j = int(lane)
                        while j < n:
                            s = s0 + j
                            g = solver.received_x(p, j, s0, n, cur, st.Ax, st.R, st.L)
                            loc = wp.max(loc, push_residual(st.R[p, s], st.L[p, s], g, st.hi[p, s], st.lo[p, s]))
                            chk = chk + g + st.hi[p, s] + st.lo[p, s]
                            j += BD
                    else:
                        loc = loc_f
                        chk = chk_f
                        if c_lo < c_hi and c_lo >= 0:
                            # the run's first site: its left pushes belong to the lane on the left
                            s = s0 + c_lo
                            g = solver.received_x(p, c_lo, s0, n, cur, st.Ax, st.R, st.L)
                            loc = wp.max(loc, push_residual(st.R[p, s], st.L[p, s], g, st.hi[p, s], st.lo[p, s]))
                            chk = chk + g + st.hi[p, s] + st.lo[p, s]
                    res = barrier_max(loc)
                    finite = barrier_sum_i(int(not wp.isfinite(chk)))
                    if finite > 0:
                        status = 2
                        ok = 0
                        if lane == 0:
                            st.err_code[p] = ERR_NONFINITE
                            st.err_row[p] = r
                    elif res <= tolv:
                        rel_res = wp.float64(res / vmax)
                        status = 1
                        if wp.static(not periodic):
                            code, grow, sb, a1, a2 = P.outward_site(p, pid, r, par, s0, n, tolv, m, st)
                            if code != 0:
                                status = 2
                                ok = 0
                                if lane == 0:
                                    st.err_code[p] = code
                                    st.err_row[p] = r
                            elif grow != 0:
                                if lane == 0:
                                    P.add_site(p, cur, sb, W, a1, a2, st)
                                n = n + 1
                                if grow < 0:
                                    s0 = s0 - 1
                                status = 0
                                full = 1
                                barrier_max(zero)
                    elif iters >= m.max_iter:
                        status = 2
                        ok = 0
                        if lane == 0:
                            st.err_code[p] = ERR_NOT_CONVERGED
                            st.err_row[p] = r
                            st.err_value[p] = wp.float64(res / vmax)
                    else:
                        # each lane owns the contacts [c_lo, c_hi)
                        first = int(-1)
                        count = n + 1
                        if wp.static(periodic):
                            first = 0
                            count = n
                        chunk = (count + BD - 1) // BD
                        c_lo = first + lane * chunk
                        c_hi = wp.min(c_lo + chunk, first + count)
                        rb = zero
                        lb = zero
                        if c_lo < c_hi:
                            rb = r_left(p, c_lo, s0, n, st.R)
                            lb = l_right(p, c_hi - 1, s0, n, st.L)
                        barrier_max(zero)
                        loc_f = zero
                        chk_f = zero
                        if wp.static(fused):
                            full = 0
                        if c_lo < c_hi:
                            if wp.static(sweep == "lean" or sweep == "fused"):
                                solver.run_forward(p, c_lo, c_hi, rb, lb, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
                                loc_f, chk_f = solver.run_backward(p, c_lo, c_hi, rb, lb, s0, n, cur,
                                                                   st.Ax, st.hi, st.lo, st.R, st.L)
                            elif wp.static(sweep == "carry"):
                                carry_forward(p, c_lo, c_hi, rb, lb, s0, n, cur, st)
                                carry_backward(p, c_lo, c_hi, rb, lb, s0, n, cur, st)
                            else:
                                for t in range(c_lo, c_hi):
                                    owned_contact(p, t, c_lo, c_hi, rb, lb, s0, n, cur, st)
                                for i in range(c_hi - c_lo):
                                    owned_contact(p, c_hi - 1 - i, c_lo, c_hi, rb, lb, s0, n, cur, st)
                        barrier_max(zero)
                        iters = iters + 1
                if ok == 1 and wp.static(not periodic):
                    if lane == 0:
                        st.R[p, s0 + n - 1] = zero
                        st.L[p, s0] = zero
                barrier_max(zero)
            if ok == 1:
                # 3. bond forces and the observables of the row
                d = int(-1)
                if wp.static(obs.uses_depths):
                    d = m.depth_slot[r]
                last = r + 1 >= m.n_rows
                rc = obs.row_ctx(p, pid, r, r_begin, par, s0, n, cur, d, vmax, tolv, W, iters, m)
                sums = obs.vecS()
                maxs = obs.vecM()
                fsum = zero
                j = int(lane)
                while j < n:
                    s = s0 + j
                    V, gx, Rs, Ls = P.settled_loads(p, j, s0, n, cur, st)
                    c1, s1, c2, s2 = P.bond_trig(p, s, st)
                    f1, f2 = bond_forces(V, gx, c1, s1, c2, s2)
                    st.F1[p, s] = f1
                    st.F2[p, s] = f2
                    fsum = fsum + f1 + f2
                    if wp.static(obs.has_site):
                        c = obs.make_site(rc, j, s, V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2)
                        sums, maxs = obs.site(c, m, st, out, sums, maxs)
                    if wp.static(plan.network):
                        P.store_network(net, p, r - r_begin, j, V, st.Ax[p, cur + s], f1, f2, Rs, Ls)
                    j += BD
                total_f = barrier_sum(fsum)
                if not wp.isfinite(total_f):
                    ok = 0
                    if lane == 0:
                        st.err_code[p] = ERR_NONFINITE
                        st.err_row[p] = r
                rc.total_f = total_f
                if wp.static(obs.has_site):
                    tot = sums
                    if wp.static(obs.NS > 0):
                        tot = wp.tile_sum(wp.tile(sums, preserve_type=True))[0]
                    mx = maxs
                    for q in range(wp.static(NM)):
                        mx[q] = wp.tile_max(wp.tile(maxs[q]))[0]
                    if lane == 0:
                        obs.row_end(rc, m, st, out, tot, mx)
                if wp.static(obs.has_pass2):
                    sums2 = obs.vecS2()
                    j = int(lane)
                    while j < n:
                        sums2 = obs.site2(obs.bond_site(rc, j, st), m, st, out, sums2)
                        j += BD
                    tot2 = wp.tile_sum(wp.tile(sums2, preserve_type=True))[0]
                    if lane == 0:
                        obs.row_end2(rc, m, st, out, tot2)
                if wp.static(obs.has_segments):
                    obs.segments(rc, lane, BD, m, st, out)
                if lane == 0:
                    out.widths[p, r] = n
                    st.res_max[p] = wp.max(st.res_max[p], rel_res)
                    if wp.static(plan.network):
                        net.s0[p, r - r_begin] = s0
                # 4. the next row's loads, gathered from each site's two ancestors
                s0n = int(0)
                nn = n
                if wp.static(not periodic):
                    s0n = s0 - 1 + par
                    nn = n + 1
                    if not last and (s0n < 0 or s0n + nn > m.cap):
                        ok = 0
                        if lane == 0:
                            st.err_code[p] = ERR_CAPACITY
                            st.err_row[p] = r
                if ok == 1 and not last:
                    j = int(lane)
                    while j < nn:
                        sn = s0n + j
                        V = W
                        Ax = zero
                        ul = sn - par          # upper-left ancestor (it sends f2 down-right)
                        ur = sn + 1 - par      # upper-right ancestor (it sends f1 down-left)
                        if wp.static(periodic):
                            ul = (ul + n) % n
                            ur = ur % n
                        if ul >= s0 and ul < s0 + n:
                            c1, s1, c2, s2 = P.bond_trig(p, ul, st)
                            V = V + st.F2[p, ul] * s2
                            Ax = Ax + st.F2[p, ul] * c2
                        if ur >= s0 and ur < s0 + n:
                            c1, s1, c2, s2 = P.bond_trig(p, ur, st)
                            V = V + st.F1[p, ur] * s1
                            Ax = Ax - st.F1[p, ur] * c1
                        st.V[p, nxt + sn] = V
                        st.Ax[p, nxt + sn] = Ax
                        j += BD
                if lane == 0 and ok == 1:
                    if last:
                        st.s0[p] = s0
                        st.n[p] = n
                    else:
                        st.s0[p] = s0n
                        st.n[p] = nn
                barrier_max(zero)
            r = r + 1

    return block_sweep
