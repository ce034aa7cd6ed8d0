"""The rollover fixpoint of a row with its buttresses (SPEC section 3), written once for both strategies.

Until the row is solved: take the SPEC residual of the row; if it is within tolerance, an open end that
still pushes outward above tolerance gets a buttress site and the row is solved again; where the plan's
rollover rule re-angles rolled grains (model/reangle.py, docs/model.md), a row that needs no buttress has
every rolling site not yet re-angled re-angled, and is solved again if any was; otherwise sweep.
`make_fixpoint(P, residual, sweep, barrier, step, lane_sum)` builds the loop from a strategy's mapping (P:
row_step.row_phases); lane 0 of a pile writes its shared values (errors, a buttress site):

- residual(p, lane, s0, n, cur, full, loc, chk, st) -> (residual, nonfinite, rb, lb): the row's residual,
  reduced over the pile's threads, and what a thread reads for the sweep that may follow (rb, lb: read
  before the reduction, which is then the barrier between those reads and the sweep's writes); full = 0
  lets a strategy reuse (loc, chk), what its last sweep measured;
  full = 2 follows a buttress: loc is the last residual (within tolerance), which no site but the two
  end sites can have changed (the new site has no pushes yet), so a strategy may add theirs to it;
- sweep(p, lane, s0, n, cur, rb, lb, st) -> (loc, chk, full): one sweep pair over the row;
- barrier(): all threads of a pile meet (the thread strategy: nothing to do);
- step, lane_sum(x) -> int: re-angling only: a thread re-angles the sites lane, lane + step, ... and
  lane_sum adds its count over the pile's threads (a barrier between the new capacities and the sweeps
  that read them); the residual that follows takes (full = 0) the last residual, within tolerance, with
  the re-angled sites', the only ones whose equations changed.
"""

import warp as wp

from ..core.plan import ERR_NONFINITE, ERR_NOT_CONVERGED


def make_fixpoint(P, residual, sweep, barrier, step, lane_sum):
    T, zero, periodic, rs, fail, reangle = P.T, P.zero, P.periodic, P.rs, P.fail, P.reangle

    @wp.func
    def fixpoint(
        p: int,
        pid: int,
        r: int,
        par: int,
        cur: int,
        s0: int,
        n: int,
        vmax: T,
        tolv: T,
        W: T,
        ok: int,
        lane: int,
        full0: int,
        loc0: T,
        chk0: T,
        m: P.Model,
        st: P.State,
    ):
        # returns (ok, sweep pairs, residual / vmax, the row's span s0, n with its buttresses); the first
        # residual takes (full0, loc0, chk0): 1, or 0 with what the row's setup measured (its pushes zero)
        status = int(0)  # 0: iterating, 1: solved, 2: failed
        if ok == 0:
            status = 2
        iters = int(0)
        res = zero
        full = full0
        loc = loc0
        chk = chk0
        n_re = int(0)  # sites re-angled in the row, and the passes that re-angled any
        passes = int(0)
        while status == 0:
            res, bad, rb, lb = residual(p, lane, s0, n, cur, full, loc, chk, st)
            if bad != 0:
                status = 2
                ok = 0
                if lane == 0:
                    fail(st, p, r, ERR_NONFINITE)
            elif res <= tolv:
                status = 1
                if wp.static(not periodic):
                    # buttresses: an end that pushes outward above tolerance gets a neighbour
                    code, grow, sb, a1, a2 = rs.outward_site(p, pid, r, par, s0, n, tolv, m, st)
                    if code != 0:
                        status = 2
                        ok = 0
                        if lane == 0:
                            fail(st, p, r, code)
                    elif grow != 0:
                        if lane == 0:
                            rs.add_site(p, pid, r, par, sb, W, a1, a2, m, st)
                        n = n + 1
                        if grow < 0:
                            s0 = s0 - 1
                        status = 0
                        full = 2
                        loc = res
                        chk = zero
                        barrier()
                if wp.static(reangle):
                    if status == 1:
                        count, rloc, rchk = P.reangle_sites(p, s0, n, cur, lane, step, tolv, m, st)
                        count = lane_sum(count)
                        if count > 0:
                            n_re = n_re + count
                            passes = passes + 1
                            status = 0
                            full = 0
                            loc = wp.max(res, rloc)
                            chk = rchk
            elif iters >= m.max_iter:
                status = 2
                ok = 0
                if lane == 0:
                    fail(st, p, r, ERR_NOT_CONVERGED)
            else:
                loc, chk, full = sweep(p, lane, s0, n, cur, rb, lb, st)
                iters = iters + 1
        if wp.static(not periodic):
            # what is left of an outward push at an open end is round-off: the bonds carry it
            if ok == 1 and lane == 0:
                st.R[p, s0 + n - 1] = zero
                st.L[p, s0] = zero
        if wp.static(reangle):
            if lane == 0:
                st.ra_count[p, 0] = n_re
                st.ra_count[p, 1] = passes
        barrier()
        # the residual relative to the row's largest V, divided once, out of the loop: of the solved row,
        # or of the row that did not converge (its error's value)
        rel_res = wp.float64(res / vmax)
        if status == 2 and lane == 0 and st.err_code[p] == ERR_NOT_CONVERGED:
            st.err_value[p] = rel_res
        return ok, iters, rel_res, s0, n

    return fixpoint
