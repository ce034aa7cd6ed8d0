"""The device side every observable shares: the site and row contexts, and the plan's hooks composed.

A strategy (thread.py, block.py) never names an observable; the caller passes the registry. Per row it
1. calls `obs.row_start` before the sites are set up (one thread of the pile);
2. after the fixpoint, builds a SiteCtx for each site it solves (`obs.make_site`) and calls
   `obs.site`, which runs every enabled observable's site hook in registry order, threading two
   float64 vectors through them: `sums` (added) and `maxs` (maxed), each observable owning a slice;
3. reduces them over the row (thread: already one thread; block: tile sums and maxima over the lanes)
   and calls `obs.row_end` once;
4. with `obs.has_pass2`, does the same over `sums2` in a second site pass that knows the row's total
   bond force (its sites, `obs.bond_site`, carry only their place, V and bond forces, read back from the
   stored row);
5. with `obs.has_segments`, runs `obs.segments(rc, start, step, ...)`: segments start, start + step, ...
   of every segmented observable, each summing its sites in order (thread: 0, 1; block: lane, block_dim).
Everything is composed at build time from the plan's observables only (closures over `wp.func`s), so
what a scene does not ask for is not in the generated code.
"""

import functools
from types import SimpleNamespace

import warp as wp

from ..core.plan import Geometry, ModelKind
from ..model import parts_of
from .buffers import buffer_types
from .lattice import lattice_funcs
from .row_setup import row_setup


@functools.cache
def contexts(T, tilted: bool = False):
    """The structs a hook sees: the row (RowCtx) and one site of it (SiteCtx); with tilted links
    (model/tilted.py) a site also carries the vertical load its bonds carry and its pushes' stress."""

    @wp.struct
    class RowCtx:
        p: int  # the pile's entry in the batch
        pid: int  # the pile's index (its random field)
        r: int  # the row
        i_row: int  # r less the launch's first row (the network's row)
        par: int  # r % 2
        s0: int  # the row's sites are slots [s0, s0 + n)
        n: int
        cur: int  # offset of this row's loads in st.V, st.Ax
        cap: int  # slots per row buffer
        d: int  # index of the measured depth, or -1
        last: int  # 1 on the bottom row
        vmax: T  # the row's largest V
        tolv: T  # the fixpoint's absolute tolerance
        W: T  # a grain's weight (0 without the weight effect)
        iters: int  # fixpoint sweep pairs
        total_f: T  # sum of the row's bond forces (set before the second pass)

    @wp.struct
    class SiteCtx:
        row: RowCtx
        j: int  # local index in the row
        s: int  # slot
        k: int  # lattice k (x = k / 2)
        inner: int  # 1 in the inner region |x| <= r / 2 (a layer: everywhere)
        V: T  # vertical load
        gx: T  # net x load the bonds carry
        Rs: T  # pushes on the right and left neighbours
        Ls: T
        f1: T  # bond forces, left-down and right-down
        f2: T
        c1: T  # cos and sin of the bond angles (q-model: 0, 1)
        s1: T
        c2: T
        s2: T

    if tilted:

        @wp.struct
        class SiteCtxTilted:
            row: RowCtx
            j: int
            s: int
            k: int
            inner: int
            V: T
            gx: T
            Rs: T
            Ls: T
            f1: T
            f2: T
            c1: T
            s1: T
            c2: T
            s2: T
            vb: T  # the vertical load the bonds carry (V with the links' vertical parts)
            pxx: T  # the pushes' stress, each along its own link: R e_i e_i + L e_{i-1} e_{i-1}
            pyy: T
            pxy: T

        SiteCtx = SiteCtxTilted
    return SimpleNamespace(RowCtx=RowCtx, SiteCtx=SiteCtx)


def _vector(n: int):
    return wp.types.vector(length=max(1, n), dtype=wp.float64)


# ---- composition: each hook kind folded over the plan's observables, ending in one that does nothing ----


def _fold_row_start(fs, Model, State, Outputs):
    if not fs:

        @wp.func
        def none(p: int, r: int, par: int, cur: int, s0: int, n: int, m: Model, st: State, out: Outputs) -> int:
            return 0

        return none
    head, rest = fs[0], _fold_row_start(fs[1:], Model, State, Outputs)

    @wp.func
    def row_start(p: int, r: int, par: int, cur: int, s0: int, n: int, m: Model, st: State, out: Outputs) -> int:
        code = head(p, r, par, cur, s0, n, m, st, out)
        if code != 0:
            return code
        return rest(p, r, par, cur, s0, n, m, st, out)

    return row_start


def _fold_site(fs, SiteCtx, Model, State, Outputs, vecS, vecM):
    if not fs:

        @wp.func
        def none(c: SiteCtx, m: Model, st: State, out: Outputs, sums: vecS, maxs: vecM):
            return sums, maxs

        return none
    head, rest = fs[0], _fold_site(fs[1:], SiteCtx, Model, State, Outputs, vecS, vecM)

    @wp.func
    def site(c: SiteCtx, m: Model, st: State, out: Outputs, sums: vecS, maxs: vecM):
        a, b = head(c, m, st, out, sums, maxs)
        return rest(c, m, st, out, a, b)

    return site


def _fold_row_end(fs, RowCtx, Model, State, Outputs, vecS, vecM):
    if not fs:

        @wp.func
        def none(rc: RowCtx, m: Model, st: State, out: Outputs, sums: vecS, maxs: vecM):
            pass

        return none
    head, rest = fs[0], _fold_row_end(fs[1:], RowCtx, Model, State, Outputs, vecS, vecM)

    @wp.func
    def row_end(rc: RowCtx, m: Model, st: State, out: Outputs, sums: vecS, maxs: vecM):
        head(rc, m, st, out, sums, maxs)
        rest(rc, m, st, out, sums, maxs)

    return row_end


def _fold_site2(fs, SiteCtx, Model, State, Outputs, vecS2):
    if not fs:

        @wp.func
        def none(c: SiteCtx, m: Model, st: State, out: Outputs, sums2: vecS2):
            return sums2

        return none
    head, rest = fs[0], _fold_site2(fs[1:], SiteCtx, Model, State, Outputs, vecS2)

    @wp.func
    def site2(c: SiteCtx, m: Model, st: State, out: Outputs, sums2: vecS2):
        return rest(c, m, st, out, head(c, m, st, out, sums2))

    return site2


def _fold_row_end2(fs, RowCtx, Model, State, Outputs, vecS2):
    if not fs:

        @wp.func
        def none(rc: RowCtx, m: Model, st: State, out: Outputs, sums2: vecS2):
            pass

        return none
    head, rest = fs[0], _fold_row_end2(fs[1:], RowCtx, Model, State, Outputs, vecS2)

    @wp.func
    def row_end2(rc: RowCtx, m: Model, st: State, out: Outputs, sums2: vecS2):
        head(rc, m, st, out, sums2)
        rest(rc, m, st, out, sums2)

    return row_end2


def _segment_pass(h, site_context, RowCtx, Model, State, Outputs):
    # one segmented observable: its segments start, start + step, ..., each summing its sites in order
    @wp.func
    def one(rc: RowCtx, start: int, step: int, m: Model, st: State, out: Outputs):
        first, last = h.seg_bounds(rc, m, out)
        w = first + start
        while w <= last:
            j0, j1 = h.seg_sites(rc, w, first, m, out)
            jj = j0
            while jj < j1:
                c = site_context(rc, jj, st)
                if h.seg_of(c, m, out) == w:
                    h.seg_add(c, w, m, st, out)
                jj += 1
            w += step

    return one


def _fold_segments(hs, site_context, RowCtx, Model, State, Outputs):
    if not hs:

        @wp.func
        def none(rc: RowCtx, start: int, step: int, m: Model, st: State, out: Outputs):
            pass

        return none
    head = _segment_pass(hs[0], site_context, RowCtx, Model, State, Outputs)
    rest = _fold_segments(hs[1:], site_context, RowCtx, Model, State, Outputs)

    @wp.func
    def segments(rc: RowCtx, start: int, step: int, m: Model, st: State, out: Outputs):
        head(rc, start, step, m, st, out)
        rest(rc, start, step, m, st, out)

    return segments


# ---- a row and a site as the hooks see them ----


@functools.cache
def _site_builders(plan, T, observables: tuple, cache_trig: bool) -> SimpleNamespace:
    parts = parts_of(plan)
    bt = buffer_types(T, observables, parts)
    Model, State = bt.Model, bt.State
    tilted = parts.contact.tilted
    ctx = contexts(T, tilted)
    RowCtx, SiteCtx = ctx.RowCtx, ctx.SiteCtx
    periodic = plan.geometry == Geometry.LAYER
    law = parts.contact.funcs(T, periodic)
    lat = lattice_funcs(periodic)
    slot_k, is_inner = lat.slot_k, lat.is_inner
    rs = row_setup(T, periodic, parts, plan.rollover, observables, cache_trig)
    q_model = plan.model == ModelKind.Q

    @wp.func
    def row_ctx(
        p: int,
        pid: int,
        r: int,
        r_begin: int,
        par: int,
        s0: int,
        n: int,
        cur: int,
        d: int,
        vmax: T,
        tolv: T,
        W: T,
        iters: int,
        m: Model,
    ) -> RowCtx:
        rc = RowCtx()
        rc.p = p
        rc.pid = pid
        rc.r = r
        rc.i_row = r - r_begin
        rc.par = par
        rc.s0 = s0
        rc.n = n
        rc.cur = cur
        rc.cap = m.cap
        rc.d = d
        rc.last = int(r + 1 >= m.n_rows)
        rc.vmax = vmax
        rc.tolv = tolv
        rc.W = W
        rc.iters = iters
        rc.total_f = T(0.0)
        return rc

    @wp.func
    def make_site(
        rc: RowCtx, j: int, s: int, V: T, gx: T, Rs: T, Ls: T, f1: T, f2: T, c1: T, s1: T, c2: T, s2: T
    ) -> SiteCtx:
        c = SiteCtx()
        c.row = rc
        c.j = j
        c.s = s
        c.k = slot_k(s, rc.par, rc.cap)
        c.inner = is_inner(c.k, rc.r)
        c.V = V
        c.gx = gx
        c.Rs = Rs
        c.Ls = Ls
        c.f1 = f1
        c.f2 = f2
        c.c1 = c1
        c.s1 = s1
        c.c2 = c2
        c.s2 = s2
        return c

    with_links = None
    if tilted:

        @wp.func
        def with_links(c: SiteCtx, st: State) -> SiteCtx:
            # tilted links: the site's bond load V' and its pushes' stress, from the stored row
            rc = c.row
            _, _, _, _, vb = rs.settled_loads(rc.p, c.j, rc.s0, rc.n, rc.cur, st)
            cpl, spl, cpr, spr = rs.link_trig(rc.p, c.j, rc.s0, rc.n, st)
            c.vb = vb
            pxx, pyy, pxy = law.link_stress(c.Rs, c.Ls, cpl, spl, cpr, spr)
            c.pxx = pxx
            c.pyy = pyy
            c.pxy = pxy
            return c

    @wp.func
    def site_context(rc: RowCtx, j: int, st: State) -> SiteCtx:
        # a site of the solved row, rebuilt from the stored row (its bond forces from st.F1, st.F2)
        s = rc.s0 + j
        V, gx, Rs, Ls, _ = rs.settled_loads(rc.p, j, rc.s0, rc.n, rc.cur, st)
        c1 = T(0.0)
        s1 = T(1.0)
        c2 = T(0.0)
        s2 = T(1.0)
        if wp.static(not q_model):
            c1, s1, c2, s2 = rs.bond_trig(rc.p, s, st)
        c = make_site(rc, j, s, V, gx, Rs, Ls, st.F1[rc.p, s], st.F2[rc.p, s], c1, s1, c2, s2)
        if wp.static(tilted):
            c = with_links(c, st)
        return c

    @wp.func
    def bond_site(rc: RowCtx, j: int, st: State) -> SiteCtx:
        # the second pass's site: its place, V and bond forces from the stored row; its angles, gx and
        # pushes are not rebuilt (zero): that pass runs on every row, and a full site_context would
        # redo the settled loads and four cos/sin per site for hooks that read only the bond forces
        s = rc.s0 + j
        z = T(0.0)
        return make_site(rc, j, s, st.V[rc.p, rc.cur + s], z, z, z, st.F1[rc.p, s], st.F2[rc.p, s], z, z, z, z)

    return SimpleNamespace(
        row_ctx=row_ctx, make_site=make_site, site_context=site_context, bond_site=bond_site, with_links=with_links
    )


@functools.cache
def observers(plan, T, observables: tuple, cache_trig: bool = True) -> SimpleNamespace:
    """The plan's observables (those of `observables` it enables), composed into the functions a strategy
    calls (see the module's text)."""
    bt = buffer_types(T, observables, parts_of(plan))
    Model, State, Outputs = bt.Model, bt.State, bt.Outputs
    tilted = parts_of(plan).contact.tilted
    ctx = contexts(T, tilted)
    RowCtx, SiteCtx = ctx.RowCtx, ctx.SiteCtx
    sb = _site_builders(plan, T, observables, cache_trig)

    on = [o for o in observables if o.enabled(plan)]
    NS, NM, NS2 = (sum(getattr(o, a) for o in on) for a in ("n_sums", "n_maxs", "n_sums2"))
    vecS, vecM, vecS2 = _vector(NS), _vector(NM), _vector(NS2)
    hooks, s, m_, s2 = [], 0, 0, 0
    for o in on:
        # what a hook factory gets: its offsets in the row's sums and maxima, and the types to annotate with
        at = SimpleNamespace(
            s=s,
            m=m_,
            s2=s2,
            vecS=vecS,
            vecM=vecM,
            vecS2=vecS2,
            Model=Model,
            State=State,
            Outputs=Outputs,
            RowCtx=RowCtx,
            SiteCtx=SiteCtx,
            tilted=tilted,  # tilted links (model/tilted.py): SiteCtx also has vb, pxx, pyy, pxy
        )
        hooks.append(o.hooks(T, plan, at))
        s, m_, s2 = s + o.n_sums, m_ + o.n_maxs, s2 + o.n_sums2

    def having(name):
        return [getattr(h, name) for h in hooks if hasattr(h, name)]

    seg_hooks = [h for o, h in zip(on, hooks) if o.segmented]
    return SimpleNamespace(
        observables=tuple(o.name for o in on),
        RowCtx=RowCtx,
        SiteCtx=SiteCtx,
        vecS=vecS,
        vecM=vecM,
        vecS2=vecS2,
        NS=NS,
        NM=NM,
        NS2=NS2,
        has_row_start=bool(having("row_start")),
        has_site=bool(having("site") or having("row_end")),
        has_pass2=NS2 > 0 or bool(having("site2")),
        has_segments=bool(seg_hooks),
        has_hooks=bool(having("site") or having("row_end") or having("site2") or seg_hooks),
        keeps_row_forces=any(o.reads_row_forces for o in on),
        uses_depths=any(o.uses_depths for o in on),
        row_start=_fold_row_start(having("row_start"), Model, State, Outputs),
        site=_fold_site(having("site"), SiteCtx, Model, State, Outputs, vecS, vecM),
        row_end=_fold_row_end(having("row_end"), RowCtx, Model, State, Outputs, vecS, vecM),
        site2=_fold_site2(having("site2"), SiteCtx, Model, State, Outputs, vecS2),
        row_end2=_fold_row_end2(having("row_end2"), RowCtx, Model, State, Outputs, vecS2),
        segments=_fold_segments(seg_hooks, sb.site_context, RowCtx, Model, State, Outputs),
        row_ctx=sb.row_ctx,
        make_site=sb.make_site,
        site_context=sb.site_context,
        bond_site=sb.bond_site,
        with_links=sb.with_links,
    )
