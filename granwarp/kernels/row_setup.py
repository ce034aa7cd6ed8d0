"""A row's sites around the fixpoint: their setup, the buttresses grown at the ends, the settled loads.

`row_setup(T, periodic, parts, rollover, observables, cache_trig)` returns (a RowSetup, by name) the functions
both strategies call (parts: the plan's model components, model.parts_of):

- setup_site: a site's bond angles and the x capacities of its bonds (hi: what its right bond can
  take from the right, lo: its left bond from the left: the rollover rule's `capacity`), pushes zeroed;
  returns (hi, lo, cr, cl); with tilted links (model/tilted.py) hi, lo are the law's (its link_setup, from
  the site's load and its two links' angles, drawn here) and cr, cl its slopes, kept at slot cap + s,
  else cr = cl = 0 and unused;
- outward_site: after a converged fixpoint, whether an end of the row still pushes outward above
  tolerance, and if so the slot and angles of the new end site (or the error that stops the pile);
- add_site: writes that site, loaded by its own weight only;
- settled_loads: after the fixpoint, a site's V, the net horizontal load its bonds carry (what it
  received, less the pushes it gives), its pushes R, L, and the vertical load its bonds carry (V; with
  tilted links, V with its links' vertical parts);
- link_trig (tilted links only): cos and sin of a site's left and right links (left: (1, 0) at a line's
  first site, which receives nothing through it);
- reangle_site (a rollover rule that re-angles only, model/reangle.py): after a converged fixpoint, a site
  that rolls and has not been re-angled in its row gets its unbroken bond's new angle (the rule's
  `reangled`) and capacity; returns whether it did, and that site's residual and finiteness term with its
  new capacity (its pushes are unchanged);
- bond_trig: cos and sin of a site's two bond angles (bond1_trig, bond2_trig: of one). With cache_trig, setup_site stores them and
  bond_trig loads them (the thread strategy: the CPU saves four sines and cosines a site); without,
  setup_site stores the angles and bond_trig takes cos and sin again (the block strategy's default: two
  more arrays cost a CUDA kernel registers). The same values either way.
"""

import functools
from typing import NamedTuple

import warp as wp

from ..core.plan import ERR_CAPACITY, ERR_FIELD
from .buffers import buffer_types
from .lattice import lattice_funcs
from .row_solver import make_row_solver


class RowSetup(NamedTuple):
    setup_site: object
    outward_site: object
    add_site: object
    settled_loads: object
    bond_trig: object
    bond1_trig: object
    bond2_trig: object
    reangle_site: object
    link_trig: object


@functools.cache
def row_setup(T, periodic: bool, parts: tuple, rollover: bool, observables: tuple, cache_trig: bool):
    zero = T(0.0)
    slot_k = lattice_funcs(periodic).slot_k
    draw_angles = parts.field.funcs(T, periodic).draw_angles
    rule = parts.rollover.funcs(T, periodic)
    capacity = rule.capacity
    reangle = parts.rollover.reangles
    law = parts.contact.funcs(T, periodic)
    push_residual = getattr(law, "push_residual", None)
    tilted = parts.contact.tilted
    lat = lattice_funcs(periodic)
    left_of, right_of = lat.left_of, lat.right_of
    one = T(1.0)
    bt = buffer_types(T, observables, parts)
    Model, State = bt.Model, bt.State
    solver = make_row_solver(T, periodic, parts.contact)

    tilted_setup = link_trig = tilted_loads = None
    if tilted:

        @wp.func
        def tilted_setup(
            p: int, pid: int, r: int, par: int, s: int, V: T, c1: T, s1: T, c2: T, s2: T, m: Model, st: State
        ):
            # the site's two links drawn (the left one keyed by the site left of it, k - 2), its capacities and
            # slopes stored, and its right link's cos and sin
            k = slot_k(s, par, m.cap)
            pr = law.draw_tilt(m.contact, m.seed, pid, r, k)
            pl = law.draw_tilt(m.contact, m.seed, pid, r, k - 2)
            hi, lo, cr, cl = law.link_setup(V, st.Ax[p, par * m.cap + s], c1, s1, c2, s2, pl, pr)
            st.hi[p, m.cap + s] = cr
            st.lo[p, m.cap + s] = cl
            st.tc[p, s] = wp.cos(pr)
            st.ts[p, s] = wp.sin(pr)
            return hi, lo, cr, cl

        @wp.func
        def link_trig(p: int, j: int, s0: int, n: int, st: State):
            s = s0 + j
            cpl = one
            spl = zero
            if wp.static(periodic):
                sl = s0 + left_of(j, n)
                cpl = st.tc[p, sl]
                spl = st.ts[p, sl]
            elif j > 0:
                cpl = st.tc[p, s - 1]
                spl = st.ts[p, s - 1]
            return cpl, spl, st.tc[p, s], st.ts[p, s]

        @wp.func
        def tilted_loads(p: int, j: int, s0: int, n: int, cur: int, st: State):
            # (gx, V') of a solved site: the links' forces on it, Cl e_{i-1} - Cr e_i, with its load from above
            s = s0 + j
            Rs = st.R[p, s]
            Ls = st.L[p, s]
            Cl = Ls
            Cr = Rs
            if wp.static(periodic):
                Cl = st.R[p, s0 + left_of(j, n)] + Ls
                Cr = Rs + st.L[p, s0 + right_of(j, n)]
            else:
                if j > 0:
                    Cl = st.R[p, s - 1] + Ls
                if j + 1 < n:
                    Cr = Rs + st.L[p, s + 1]
            cpl, spl, cpr, spr = link_trig(p, j, s0, n, st)
            return law.bond_load(st.V[p, cur + s], st.Ax[p, cur + s], Cl, Cr, cpl, spl, cpr, spr)

    @wp.func
    def setup_site(
        p: int, pid: int, r: int, par: int, s: int, V: T, a1: wp.float64, a2: wp.float64, m: Model, st: State
    ):
        x1 = T(a1)
        x2 = T(a2)
        hi = zero
        lo = zero
        cr = zero
        cl = zero
        if wp.static(reangle):
            # the angles themselves, whatever the strategy keeps: re-angling starts from them
            st.ra[p, s] = 0
            if wp.static(cache_trig):
                st.t1[p, s] = x1
                st.t2[p, s] = x2
        if wp.static(cache_trig):
            c1 = wp.cos(x1)
            s1 = wp.sin(x1)
            c2 = wp.cos(x2)
            s2 = wp.sin(x2)
            st.c1[p, s] = c1
            st.s1[p, s] = s1
            st.c2[p, s] = c2
            st.s2[p, s] = s2
            if wp.static(tilted):
                hi, lo, cr, cl = tilted_setup(p, pid, r, par, s, V, c1, s1, c2, s2, m, st)
            elif wp.static(rollover):
                hi = capacity(V, c2, s2)
                lo = capacity(V, c1, s1)
        else:
            st.t1[p, s] = x1
            st.t2[p, s] = x2
            if wp.static(tilted):
                hi, lo, cr, cl = tilted_setup(
                    p, pid, r, par, s, V, wp.cos(x1), wp.sin(x1), wp.cos(x2), wp.sin(x2), m, st
                )
            elif wp.static(rollover):
                hi = capacity(V, wp.cos(x2), wp.sin(x2))
                lo = capacity(V, wp.cos(x1), wp.sin(x1))
        if wp.static(rollover):
            st.hi[p, s] = hi
            st.lo[p, s] = lo
            st.R[p, s] = zero
            st.L[p, s] = zero
        return hi, lo, cr, cl

    @wp.func
    def outward_site(p: int, pid: int, r: int, par: int, s0: int, n: int, tolv: T, m: Model, st: State):
        # returns (error code or 0, growth: +1 right / -1 left / 0 none, new slot, its angles)
        grow = int(0)
        sb = int(0)
        code = int(0)
        a1 = wp.float64(0.0)
        a2 = wp.float64(0.0)
        if st.R[p, s0 + n - 1] > tolv:
            grow = 1
            sb = s0 + n
        elif st.L[p, s0] > tolv:
            grow = -1
            sb = s0 - 1
        if grow != 0:
            if sb < 0 or sb >= m.cap:
                code = ERR_CAPACITY
            else:
                good = int(0)
                a1, a2, good = draw_angles(m.field, m.seed, pid, r, slot_k(sb, par, m.cap))
                if good == 0:
                    code = ERR_FIELD
        return code, grow, sb, a1, a2

    @wp.func
    def add_site(
        p: int, pid: int, r: int, par: int, sb: int, W: T, a1: wp.float64, a2: wp.float64, m: Model, st: State
    ):
        cur = par * m.cap
        st.V[p, cur + sb] = W
        st.Ax[p, cur + sb] = zero
        setup_site(p, pid, r, par, sb, W, a1, a2, m, st)

    @wp.func
    def settled_loads(p: int, j: int, s0: int, n: int, cur: int, st: State):
        s = s0 + j
        gx = st.Ax[p, cur + s]
        V = st.V[p, cur + s]
        Vb = V
        Rs = zero
        Ls = zero
        if wp.static(rollover):
            Rs = st.R[p, s]
            Ls = st.L[p, s]
            if wp.static(tilted):
                gx, Vb = tilted_loads(p, j, s0, n, cur, st)
            else:
                gx = solver.received_x(p, j, s0, n, cur, st.Ax, st.R, st.L) - Rs + Ls
        return V, gx, Rs, Ls, Vb

    @wp.func
    def bond_trig(p: int, s: int, st: State):
        if wp.static(cache_trig):
            return st.c1[p, s], st.s1[p, s], st.c2[p, s], st.s2[p, s]
        x1 = st.t1[p, s]
        x2 = st.t2[p, s]
        return wp.cos(x1), wp.sin(x1), wp.cos(x2), wp.sin(x2)

    @wp.func
    def bond1_trig(p: int, s: int, st: State):
        # cos and sin of the left-down bond only (a site's upper-right descendant receives along it)
        if wp.static(cache_trig):
            return st.c1[p, s], st.s1[p, s]
        x1 = st.t1[p, s]
        return wp.cos(x1), wp.sin(x1)

    @wp.func
    def bond2_trig(p: int, s: int, st: State):
        if wp.static(cache_trig):
            return st.c2[p, s], st.s2[p, s]
        x2 = st.t2[p, s]
        return wp.cos(x2), wp.sin(x2)

    reangle_site = None
    if reangle:

        @wp.func
        def reangle_site(p: int, j: int, s0: int, n: int, cur: int, tolv: T, m: Model, st: State):
            s = s0 + j
            did = int(0)
            loc = zero
            chk = zero
            if st.ra[p, s] == 0:
                V = st.V[p, cur + s]
                if st.R[p, s] > tolv:
                    # rolls right: it rests on its right-down bond
                    x = rule.reangled(m.rollover, st.t2[p, s])
                    c = wp.cos(x)
                    sn = wp.sin(x)
                    st.t2[p, s] = x
                    if wp.static(cache_trig):
                        st.c2[p, s] = c
                        st.s2[p, s] = sn
                    st.hi[p, s] = capacity(V, c, sn)
                    did = 1
                elif st.L[p, s] > tolv:
                    x = rule.reangled(m.rollover, st.t1[p, s])
                    c = wp.cos(x)
                    sn = wp.sin(x)
                    st.t1[p, s] = x
                    if wp.static(cache_trig):
                        st.c1[p, s] = c
                        st.s1[p, s] = sn
                    st.lo[p, s] = capacity(V, c, sn)
                    did = 1
            if did != 0:
                st.ra[p, s] = 1
                g = solver.received_x(p, j, s0, n, cur, st.Ax, st.R, st.L)
                loc = push_residual(st.R[p, s], st.L[p, s], g, st.hi[p, s], st.lo[p, s])
                chk = g + st.hi[p, s] + st.lo[p, s]
            return did, loc, chk

    return RowSetup(
        setup_site,
        outward_site,
        add_site,
        settled_loads,
        bond_trig,
        bond1_trig,
        bond2_trig,
        reangle_site,
        link_trig if tilted else None,
    )
