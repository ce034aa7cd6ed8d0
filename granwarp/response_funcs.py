"""Device side of the response observable (response.py): the extra force on one site, and the loads
kept at the measured depths, as Warp functions both strategies call.

`response_funcs(T, periodic)` returns a namespace:

- add_point_force: at the start of the force's row, adds force_scale[p] x (force_ux, force_uy) to the
  site's load, A += (dFx, -dFy) in the SPEC's sign (V += dFy, Ax += dFx), before the row is solved;
  returns ERR_FORCE_SITE where the row has no site at force_k;
- keep_loads: a site's V and Ax (what it receives from above, before pushes) at a measured depth.

A pile entry with force_scale 0 is the unperturbed pile: the same random field (keyed by the pile
index), so the difference of two entries is the response and not noise.
"""

import functools
from types import SimpleNamespace

import warp as wp

from .buffers import buffer_types
from .plan import ERR_FORCE_SITE


@functools.cache
def response_funcs(T, periodic: bool) -> SimpleNamespace:
    Model, State, Outputs, _, _ = buffer_types(T)

    @wp.func
    def add_point_force(p: int, par: int, cur: int, s0: int, n: int, m: Model, st: State) -> int:
        # the slot of lattice k (the inverse of lattice.slot_k)
        s = int(0)
        if wp.static(periodic):
            s = (m.force_k - par) // 2
        else:
            s = (m.force_k + m.cap - par) // 2
        if s < s0 or s >= s0 + n:
            return ERR_FORCE_SITE
        dF = T(m.force_scale[p])
        st.V[p, cur + s] = st.V[p, cur + s] + dF * m.force_uy
        st.Ax[p, cur + s] = st.Ax[p, cur + s] + dF * m.force_ux
        return 0

    @wp.func
    def keep_loads(p: int, d: int, s: int, V: T, Ax: T, out: Outputs):
        out.depth_V[p, d, s] = wp.float64(V)
        out.depth_Ax[p, d, s] = wp.float64(Ax)

    return SimpleNamespace(add_point_force=add_point_force, keep_loads=keep_loads)
