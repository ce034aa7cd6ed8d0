"""The block strategy: one block of threads per pile, parallel within each row (for CUDA).

`block_kernel(plan, observables, block_dim, max_registers)` returns a kernel for
`wp.launch_tiled(dim=[piles], block_dim=...)`: `p, lane = wp.tid()`. The threads of a block share a pile's
row buffers (the same structs as the thread strategy, see buffers.py) and step through the rows together,
through row_step.py's phases; Warp's tile reductions are the block's barriers and broadcasts. What is this
strategy's own:

- sites are taken by the lanes in turn (start lane, step block_dim), and per-row values reduced over lanes
  (deterministic for a block size);
- the fixpoint (fixpoint.py): each lane owns a contiguous run of contacts and, per sweep, holds the two
  pushes just outside its run at a snapshot (read before the residual's reduction, which is the barrier
  between those reads and the sweep's writes), then solves its run with a forward and a backward sweep of
  exact contact solves (the contact law's contact_pushes, as the thread strategy), the row solver's runs (run_forward,
  run_backward: what contacts share carried in registers); one barrier ends the sweep. The residual is a
  block-wide max (one reduction, which also carries whether the row is finite): after a sweep, of what
  each lane's backward run measured on the sites it left final and of the one site at the left end of its
  run (read after the barrier); for a row's first, of what each lane measured at setup (every push is
  zero then); after a buttress, the last residual with the two end sites'; never a pass over the row;
- where the plan's rollover rule re-angles rolled grains, the lanes take the solved row's sites in turn
  (start lane, step block_dim) and a block sum of the sites they re-angled, the barrier before the next
  sweep, says whether the row is solved again;
- setup stores the angles, not their cos and sin (two arrays fewer cost a CUDA kernel fewer registers);
- the next row's loads are gathered from each site's two ancestors (no write conflicts).

`block_kernel(..., counters=True)` (benchmarks/kernel_counters.py only) builds the same kernel with event
counters (COUNTERS: sweep pairs, contact solves, residual passes, block reductions and barriers, site
visits per phase) added into `State.counts[p, k]`; every counting line is under `wp.static(CNT)`, so the
kernel a run builds has none of them in its generated code.

Reading the neighbours' boundary values only between barriers makes the result independent of thread
scheduling; it agrees with the thread strategy to round-off (the fixpoint is unique). With
`wp.config.enable_cpu_blocks` the same kernel runs on the CPU, which is how the tests check it.
"""

import functools

import warp as wp

from ..core.plan import ERR_CAPACITY, ERR_FIELD, ERR_NONFINITE, Plan
from .fixpoint import make_fixpoint
from .row_step import row_phases

CACHES_TRIG = False
RESIDENT_THREADS = 384
FLOAT_MAX = {wp.float64: 1.7976931348623157e308, wp.float32: 3.4028234663852886e38}  # the largest finite

# what a counting build adds up per pile (State.counts[p, k], k = the index here)
COUNTERS = (
    "rows",
    "sites",
    "sweeps",
    "residuals_full",
    "residuals_reused",
    "contacts",
    "residual_sites",
    "boundary_sites",
    "reductions",
    "barriers",
    "buttresses",
    "setup_sites",
    "bond_sites",
    "gather_sites",
)
(
    C_ROWS,
    C_SITES,
    C_SWEEPS,
    C_RES_FULL,
    C_RES_REUSED,
    C_CONTACTS,
    C_RES_SITES,
    C_BOUNDARY_SITES,
    C_REDUCTIONS,
    C_BARRIERS,
    C_BUTTRESSES,
    C_SETUP_SITES,
    C_BOND_SITES,
    C_GATHER_SITES,
) = range(len(COUNTERS))


def _tick(P):
    @wp.func
    def tick(st: P.State, p: int, k: int, v: int):
        wp.atomic_add(st.counts, p, k, wp.int64(v))

    return tick


def _reductions(T):
    @wp.func
    def barrier_max(x: T) -> T:
        return wp.tile_max(wp.tile(x))[0]

    @wp.func
    def barrier_sum_i(x: int) -> int:
        return wp.tile_sum(wp.tile(x))[0]

    @wp.func
    def barrier_sum(x: T) -> T:
        return wp.tile_sum(wp.tile(x))[0]

    return barrier_max, barrier_sum_i, barrier_sum


def _mapping(P, BD: int, CNT: bool):
    T, zero, periodic, solver = P.T, P.zero, P.periodic, P.solver
    push_residual = getattr(P.contact, "push_residual", None)
    barrier_max, barrier_sum_i, _ = _reductions(T)
    tick = _tick(P)
    r_left, l_right = solver.push_left_of, solver.push_right_of
    BIG = T(FLOAT_MAX[T])
    HALF = T(FLOAT_MAX[T] / 2)

    @wp.func
    def site_residual(p: int, j: int, s0: int, n: int, cur: int, loc: T, chk: T, st: P.State):
        s = s0 + j
        if wp.static(P.parts.contact.tilted):
            lj, cj = solver.link_site(p, j, s0, n, st.hi, st.lo, st.R, st.L)
            return wp.max(loc, lj), chk + cj
        else:
            g = solver.received_x(p, j, s0, n, cur, st.Ax, st.R, st.L)
            return (
                wp.max(loc, push_residual(st.R[p, s], st.L[p, s], g, st.hi[p, s], st.lo[p, s])),
                chk + g + st.hi[p, s] + st.lo[p, s],
            )

    @wp.func
    def lane_run(lane: int, n: int):
        # the contacts [c_lo, c_hi) a lane owns
        first = int(-1)
        count = n + 1
        if wp.static(periodic):
            first = 0
            count = n
        chunk = (count + BD - 1) // BD
        c_lo = first + lane * chunk
        return c_lo, wp.min(c_lo + chunk, first + count)

    @wp.func
    def residual(p: int, lane: int, s0: int, n: int, cur: int, full: int, loc_in: T, chk_in: T, st: P.State):
        # full = 0: the lane's part of the residual came with its sweep (the sites it left final and the
        # site at the left end of its run) or, for a row's first, with its setup; full = 2: a buttress site
        # was added, the last residual (loc_in) with the two end sites'. This strategy never asks for a
        # pass over the row (full = 1), and has none: its code would cost registers in every row
        loc = loc_in
        chk = chk_in
        if full == 2:
            if lane == 0:
                loc, chk = site_residual(p, 0, s0, n, cur, loc, chk, st)
                if n > 1:
                    loc, chk = site_residual(p, n - 1, s0, n, cur, loc, chk, st)
                if wp.static(CNT):
                    tick(st, p, C_BOUNDARY_SITES, 1 + int(n > 1))
        if wp.static(CNT):
            if lane == 0:
                tick(st, p, C_RES_REUSED, 1)
                tick(st, p, C_REDUCTIONS, 1)
        # one block reduction for the residual and its finiteness: a lane whose sums are not finite brings
        # BIG, above what any other lane brings (its residual, at most HALF)
        x = wp.min(loc, HALF)
        if not wp.isfinite(chk):
            x = BIG
        # the pushes just outside the lane's run, for a sweep that may follow: read before the reduction, no
        # lane writes one before every lane has read them
        c_lo, c_hi = lane_run(lane, n)
        rb = zero
        lb = zero
        if c_lo < c_hi:
            rb = r_left(p, c_lo, s0, n, st.R)
            lb = l_right(p, c_hi - 1, s0, n, st.L)
        res = barrier_max(x)
        return res, int(res == BIG), rb, lb

    @wp.func
    def sweep(p: int, lane: int, s0: int, n: int, cur: int, rb: T, lb: T, st: P.State):
        # each lane owns the contacts [c_lo, c_hi), the pushes just outside them held at rb, lb (what the
        # residual read before its reduction)
        c_lo, c_hi = lane_run(lane, n)
        loc = zero
        chk = zero
        if c_lo < c_hi:
            # the row solver's runs: what contacts share carried in registers; the backward run also
            # takes the residual of the sites it leaves final (c_lo + 1 .. c_hi - 1)
            solver.run_forward(p, c_lo, c_hi, rb, lb, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
            loc, chk = solver.run_backward(p, c_lo, c_hi, rb, lb, s0, n, cur, st.Ax, st.hi, st.lo, st.R, st.L)
        barrier_max(zero)
        # the site at the left end of the run: one of its pushes is the left lane's, final after the barrier
        if c_lo < c_hi and c_lo >= 0:
            loc, chk = site_residual(p, c_lo, s0, n, cur, loc, chk, st)
            if wp.static(CNT):
                tick(st, p, C_BOUNDARY_SITES, 1)
        if wp.static(CNT):
            if c_lo < c_hi:
                tick(st, p, C_CONTACTS, 2 * (c_hi - c_lo))
            if lane == 0:
                tick(st, p, C_SWEEPS, 1)
                tick(st, p, C_BARRIERS, 1)
        return loc, chk, int(0)

    @wp.func
    def barrier():
        barrier_max(zero)

    return make_fixpoint(P, residual, sweep, barrier, BD, barrier_sum_i)


def _bonds_down(P, plan, BD: int, CNT: bool):
    T, zero, periodic, obs = P.T, P.zero, P.periodic, P.obs
    barrier_max, _, barrier_sum = _reductions(T)
    NM = obs.NM
    tick = _tick(P)
    # the block reductions of a row's bond pass: the force sum, the observables' sums and maxima
    row_reductions = 1 + (int(obs.NS > 0) + NM if obs.has_site else 0) + int(obs.has_pass2)

    @wp.func
    def gather(p: int, par: int, s0: int, n: int, s0n: int, nn: int, W: T, lane: int, m: P.Model, st: P.State):
        # the next row's loads, each site's from its two ancestors
        nxt = (1 - par) * m.cap
        j = int(lane)
        while j < nn:
            sn = s0n + j
            V = W
            Ax = zero
            ul = sn - par  # upper-left ancestor (it sends f2 down-right)
            ur = sn + 1 - par  # upper-right ancestor (it sends f1 down-left)
            if wp.static(periodic):
                ul = (ul + n) % n
                ur = ur % n
            if ul >= s0 and ul < s0 + n:
                c2, s2 = P.rs.bond2_trig(p, ul, st)
                V = V + st.F2[p, ul] * s2
                Ax = Ax + st.F2[p, ul] * c2
            if ur >= s0 and ur < s0 + n:
                c1, s1 = P.rs.bond1_trig(p, ur, st)
                V = V + st.F1[p, ur] * s1
                Ax = Ax - st.F1[p, ur] * c1
            st.V[p, nxt + sn] = V
            st.Ax[p, nxt + sn] = Ax
            j += BD

    @wp.func
    def bonds_down(
        p: int,
        pid: int,
        r: int,
        r_begin: int,
        par: int,
        s0: int,
        n: int,
        vmax: T,
        tolv: T,
        W: T,
        iters: int,
        rel_res: wp.float64,
        lane: int,
        m: P.Model,
        st: P.State,
        out: P.Outputs,
        net: P.Network,
    ):
        # bond forces of the solved row and the observables of the row, then the next row's loads
        cur = par * m.cap
        ok = int(1)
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
            V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2 = P.site_bonds(p, pid, r, par, j, s0, n, cur, m, st)
            st.F1[p, s] = f1
            st.F2[p, s] = f2
            fsum = fsum + f1 + f2
            sums, maxs = P.observe_site(rc, j, V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2, m, st, out, net, sums, maxs)
            j += BD
        total_f = barrier_sum(fsum)
        if not wp.isfinite(total_f):
            ok = 0
            if lane == 0:
                P.fail(st, p, r, ERR_NONFINITE)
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
            tot2 = wp.tile_sum(wp.tile(P.second_pass(rc, lane, BD, m, st, out), preserve_type=True))[0]
            if lane == 0:
                obs.row_end2(rc, m, st, out, tot2)
        if wp.static(obs.has_segments):
            obs.segments(rc, lane, BD, m, st, out)
        if lane == 0:
            P.end_row(p, r, r_begin, s0, n, rel_res, st, out, net)
        s0n, nn, fits = P.next_span(s0, n, par, last, m)
        if fits == 0:
            ok = 0
            if lane == 0:
                P.fail(st, p, r, ERR_CAPACITY)
        if ok == 1 and not last:
            gather(p, par, s0, n, s0n, nn, W, lane, m, st)
        if lane == 0 and ok == 1:
            P.keep_span(p, last, s0, n, s0n, nn, st)
        barrier_max(zero)
        if wp.static(CNT):
            if lane == 0:
                tick(st, p, C_SITES, n)
                tick(st, p, C_BOND_SITES, n)
                tick(st, p, C_REDUCTIONS, row_reductions)
                tick(st, p, C_BARRIERS, 1)
                if ok == 1 and not last:
                    tick(st, p, C_GATHER_SITES, nn)
        return ok

    return bonds_down


@functools.cache
def block_kernel(plan: Plan, observables: tuple, block_dim: int, max_registers: int = 0, counters: bool = False):
    if plan.model != "vector":
        raise ValueError("the block strategy runs the vector model")
    P = row_phases(plan, observables, CACHES_TRIG)
    BD = block_dim
    CNT = counters
    zero, obs = P.zero, P.obs
    barrier_max, barrier_sum_i, _ = _reductions(P.T)
    fixpoint = _mapping(P, BD, CNT)
    bonds_down = _bonds_down(P, plan, BD, CNT)
    tick = _tick(P)
    # on CUDA the kernel keeps RESIDENT_THREADS of an SM's threads resident (3 blocks of 128: at most 168
    # registers a thread), which ptxas meets with a few spills at the kernel's entry, outside every loop
    # (benchmarks/kernel_registers.py); max_registers > 0 caps the registers instead
    opts = (
        {"cuda_max_registers": max_registers}
        if max_registers
        else {"launch_bounds": (block_dim, max(1, RESIDENT_THREADS // block_dim))}
    )

    @wp.kernel(module="unique", enable_backward=False, **opts)
    def block_sweep(r_begin: int, r_end: int, m: P.Model, st: P.State, out: P.Outputs, net: P.Network):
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
            s0 = int(st.s0[p])
            n = int(st.n[p])
            if wp.static(obs.has_row_start):
                if lane == 0:
                    code = obs.row_start(p, r, par, cur, s0, n, m, st, out)
                    if code != 0:
                        P.fail(st, p, r, code)
                barrier_max(zero)
                if st.err_code[p] != 0:
                    ok = 0
                if wp.static(CNT):
                    if lane == 0:
                        tick(st, p, C_REDUCTIONS, 1)
            local_max, bad, loc0, chk0 = P.setup_sites(p, pid, r, par, cur, s0, n, lane, BD, m, st)
            if wp.static(CNT):
                if lane == 0:
                    tick(st, p, C_ROWS, 1)
                    tick(st, p, C_SETUP_SITES, n)
                    tick(st, p, C_REDUCTIONS, 2)
            vmax = barrier_max(local_max)
            if barrier_sum_i(bad) > 0:
                ok = 0
                if lane == 0:
                    P.fail(st, p, r, ERR_FIELD)
            elif not wp.isfinite(vmax):
                ok = 0
                if lane == 0:
                    P.fail(st, p, r, ERR_NONFINITE)
            tolv = m.tol * vmax
            iters = int(0)
            rel_res = wp.float64(0.0)
            if wp.static(plan.rollover):
                if wp.static(CNT):
                    n_set = n
                # the first residual from what setup measured (full = 0): no pass over the row
                ok, iters, rel_res, s0, n = fixpoint(
                    p, pid, r, par, cur, s0, n, vmax, tolv, W, ok, lane, 0, loc0, chk0, m, st
                )
                if wp.static(CNT):
                    if lane == 0:
                        tick(st, p, C_BUTTRESSES, n - n_set)
                        tick(st, p, C_BARRIERS, 1 + n - n_set)  # fixpoint.py's barrier(): per buttress, at the end
            if ok == 1:
                ok = bonds_down(p, pid, r, r_begin, par, s0, n, vmax, tolv, W, iters, rel_res, lane, m, st, out, net)
            r = r + 1

    return block_sweep
