"""One row of a pile in phases, the same for both strategies (SPEC section 3, then the observables).

`row_phases(plan, observables, cache_trig)` returns, by name, what a strategy (thread.py, block.py) is
built from for one plan: the types, the lattice, the row setup (row_setup.py), the row solver
(row_solver.py), the plan's composed observables (observers.py), and the phases below. A strategy only
says how they map to threads: which sites a thread takes (`start`, `step`: thread 0, 1; block lane,
block_dim), how per-row values are reduced, and how the fixpoint sweeps (fixpoint.py).

- fail: record a pile's error code and row;
- setup_sites: a row's sites set up (angles, bond capacities, pushes zeroed); the largest V, whether a
  given angle field missed a site, and the thread's part of the row's first residual (loc, chk as a
  sweep measures them: the pushes are all zero, so they are the setup's own values);
- reangle_sites (a rollover rule that re-angles only): after a converged fixpoint, the sites (start, step) that roll and
  have not been re-angled get their new angle (row_setup.reangle_site); returns how many, and their
  residual and finiteness terms (loc, chk as a sweep measures them);
- site_bonds: a solved site's settled loads and its two bond forces (the q-model: its fractions q, 1 - q);
- observe_site: the observables' site hook and the network's row, for one site;
- second_pass: the observables' second pass over the row's sites (start, step);
- next_span: the next row's span, and whether it fits the row buffer;
- end_row: the row's width, residual and span kept for the next launch.

`init_kernel` sets up the top row of every pile of a batch (both strategies launch it, one thread a pile).
"""

import functools
from types import SimpleNamespace

import warp as wp

from ..core.plan import Geometry, ModelKind, Plan, TopLoad
from ..model import parts_of
from .buffers import buffer_types, dtype_of
from .lattice import lattice_funcs
from .observers import observers
from .row_setup import row_setup
from .row_solver import make_row_solver
from .site import bond_forces


def _setup_sites(plan: Plan, T, periodic: bool, lat, rs, parts, Model, State):
    q_model = plan.model == ModelKind.Q
    zero = T(0.0)
    slot_k = lat.slot_k
    draw_angles = parts.field.funcs(T, periodic).draw_angles
    law = parts.contact.funcs(T, periodic)
    push_residual = getattr(law, "push_residual", None)
    tilted = parts.contact.tilted

    @wp.func
    def setup_sites(
        p: int, pid: int, r: int, par: int, cur: int, s0: int, n: int, start: int, step: int, m: Model, st: State
    ):
        local_max = zero
        bad = int(0)
        loc = zero
        chk = zero
        j = int(start)
        while j < n:
            s = s0 + j
            if wp.static(q_model):
                local_max = wp.max(local_max, st.V[p, cur + s])
            else:
                a1, a2, good = draw_angles(m.field, m.seed, pid, r, slot_k(s, par, m.cap))
                if good == 0:
                    bad = 1
                V = st.V[p, cur + s]
                hi, lo, cr, cl = rs.setup_site(p, pid, r, par, s, V, a1, a2, m, st)
                local_max = wp.max(local_max, V)
                if wp.static(tilted):
                    # with every push zero: the sums of solver.link_site
                    loc = wp.max(loc, law.link_residual(zero, zero, zero, zero, hi, lo, cr, cl))
                    chk = chk + (zero + zero + hi + lo + cr + cl)
                elif wp.static(plan.rollover):
                    # the site's residual with every push zero: the sums of solver.received_x and push_residual
                    g = st.Ax[p, cur + s]
                    if wp.static(periodic):
                        g = g + zero
                        g = g - zero
                    else:
                        if j > 0:
                            g = g + zero
                        if j + 1 < n:
                            g = g - zero
                    loc = wp.max(loc, push_residual(zero, zero, g, hi, lo))
                    chk = chk + g + hi + lo
            j += step
        return local_max, bad, loc, chk

    return setup_sites


@functools.cache
def row_phases(plan: Plan, observables: tuple, cache_trig: bool) -> SimpleNamespace:
    T = dtype_of(plan)
    periodic = plan.geometry == Geometry.LAYER
    q_model = plan.model == ModelKind.Q
    zero = T(0.0)
    parts = parts_of(plan)
    tilted = parts.contact.tilted
    bt = buffer_types(T, observables, parts)
    Model, State, Outputs, Network = bt.Model, bt.State, bt.Outputs, bt.Network
    lat = lattice_funcs(periodic)
    rs = row_setup(T, periodic, parts, plan.rollover, observables, cache_trig)
    obs = observers(plan, T, observables, cache_trig)
    slot_k = lat.slot_k
    field = parts.field.funcs(T, periodic)

    @wp.func
    def fail(st: State, p: int, r: int, code: int):
        st.err_code[p] = code
        st.err_row[p] = r

    setup_sites = _setup_sites(plan, T, periodic, lat, rs, parts, Model, State)

    reangle_sites = None
    if parts.rollover.reangles:

        @wp.func
        def reangle_sites(p: int, s0: int, n: int, cur: int, start: int, step: int, tolv: T, m: Model, st: State):
            count = int(0)
            loc = zero
            chk = zero
            j = int(start)
            while j < n:
                did, lj, cj = rs.reangle_site(p, j, s0, n, cur, tolv, m, st)
                count += did
                loc = wp.max(loc, lj)
                chk = chk + cj
                j += step
            return count, loc, chk

    @wp.func
    def site_bonds(p: int, pid: int, r: int, par: int, j: int, s0: int, n: int, cur: int, m: Model, st: State):
        s = s0 + j
        V, gx, Rs, Ls, Vb = rs.settled_loads(p, j, s0, n, cur, st)
        c1 = zero
        s1 = T(1.0)
        c2 = zero
        s2 = T(1.0)
        f1 = zero
        f2 = zero
        if wp.static(q_model):
            # the scalar q-model (SPEC section 6): a fraction q of the load goes down-left, 1 - q
            # down-right, as vertical "bonds"; q comes from the angle field (a field that gives none is
            # refused with the q-model: model.parts_of)
            q = T(field.draw_q(m.field, m.seed, pid, r, slot_k(s, par, m.cap)))
            f1 = q * V
            f2 = V - f1
        else:
            c1, s1, c2, s2 = rs.bond_trig(p, s, st)
            # the vertical load the bonds carry: V, or with tilted links V with the links' vertical parts
            f1, f2 = bond_forces(Vb, gx, c1, s1, c2, s2)
        return V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2

    @wp.func
    def observe_site(
        rc: obs.RowCtx,
        j: int,
        V: T,
        gx: T,
        Rs: T,
        Ls: T,
        f1: T,
        f2: T,
        c1: T,
        s1: T,
        c2: T,
        s2: T,
        m: Model,
        st: State,
        out: Outputs,
        net: Network,
        sums: obs.vecS,
        maxs: obs.vecM,
    ):
        s = rc.s0 + j
        if wp.static(obs.has_site):
            c = obs.make_site(rc, j, s, V, gx, Rs, Ls, f1, f2, c1, s1, c2, s2)
            if wp.static(tilted):
                c = obs.with_links(c, st)
            sums, maxs = obs.site(c, m, st, out, sums, maxs)
        if wp.static(plan.network):
            bt.store_network(net, rc.p, rc.i_row, j, V, st.Ax[rc.p, rc.cur + s], f1, f2, Rs, Ls)
            if wp.static(parts.rollover.reangles):
                bt.store_network_angles(net, rc.p, rc.i_row, j, st.t1[rc.p, s], st.t2[rc.p, s])
        return sums, maxs

    @wp.func
    def second_pass(rc: obs.RowCtx, start: int, step: int, m: Model, st: State, out: Outputs):
        sums2 = obs.vecS2()
        j = int(start)
        while j < rc.n:
            sums2 = obs.site2(obs.bond_site(rc, j, st), m, st, out, sums2)
            j += step
        return sums2

    @wp.func
    def next_span(s0: int, n: int, par: int, last: bool, m: Model):
        # a pile's next row spans k_first - 1 .. k_last + 1; a layer's is the same ring
        s0n = int(0)
        nn = n
        fits = int(1)
        if wp.static(not periodic):
            s0n = s0 - 1 + par
            nn = n + 1
            if not last and (s0n < 0 or s0n + nn > m.cap):
                fits = 0
        return s0n, nn, fits

    @wp.func
    def end_row(
        p: int, r: int, r_begin: int, s0: int, n: int, rel_res: wp.float64, st: State, out: Outputs, net: Network
    ):
        out.widths[p, r] = n
        st.res_max[p] = wp.max(st.res_max[p], rel_res)
        if wp.static(plan.network):
            net.s0[p, r - r_begin] = s0

    @wp.func
    def keep_span(p: int, last: bool, s0: int, n: int, s0n: int, nn: int, st: State):
        # after the last row the span is the bottom row's; otherwise the next row's
        if last:
            st.s0[p] = s0
            st.n[p] = n
        else:
            st.s0[p] = s0n
            st.n[p] = nn

    return SimpleNamespace(
        T=T,
        periodic=periodic,
        q_model=q_model,
        reangle=parts.rollover.reangles,
        zero=zero,
        Model=Model,
        State=State,
        Outputs=Outputs,
        Network=Network,
        lat=lat,
        rs=rs,
        store_network=bt.store_network,
        parts=parts,
        contact=parts.contact.funcs(T, periodic),
        solver=make_row_solver(T, periodic, parts.contact),
        obs=obs,
        fail=fail,
        setup_sites=setup_sites,
        reangle_sites=reangle_sites,
        site_bonds=site_bonds,
        observe_site=observe_site,
        second_pass=second_pass,
        next_span=next_span,
        end_row=end_row,
        keep_span=keep_span,
    )


@functools.cache
def init_kernel(plan: Plan, observables: tuple, cache_trig: bool):
    """The top row of every pile of a batch: a pile's one apex site, or a layer's first row with its load."""
    P = row_phases(plan, observables, cache_trig)
    zero = P.zero

    @wp.kernel(module="unique", enable_backward=False)
    def init_piles(m: P.Model, st: P.State):
        p = wp.tid()
        W = zero
        if wp.static(plan.weight):
            W = m.weight
        st.err_code[p] = 0
        st.err_row[p] = -1
        st.err_value[p] = wp.float64(0.0)
        st.res_max[p] = wp.float64(0.0)
        if wp.static(P.periodic):
            st.s0[p] = 0
            st.n[p] = m.layer_width
            for j in range(m.layer_width):
                V = W
                if wp.static(plan.top_load == TopLoad.UNIFORM):
                    V = V + m.top_load
                if wp.static(plan.top_load == TopLoad.POINT):
                    if j == m.top_site:
                        V = V + m.top_load
                st.V[p, j] = V
                st.Ax[p, j] = zero
        else:
            st.s0[p] = m.cap // 2
            st.n[p] = 1
            st.V[p, m.cap // 2] = W
            st.Ax[p, m.cap // 2] = zero

    return init_piles
