"""What one site adds to the observables, as Warp functions both strategies call.

`row_observables(T)` returns:

- bond_trig: cos and sin of a site's two bond angles;
- balance_error: how well the site's two bonds carry its load (x and y), relative to the row's max V;
- stress_window: the window (of `m.window` lattice columns) a slot's site belongs to;
- add_stress: a site's stress (SPEC section 5) into its window, as window averages;
- strong_bonds: how many of a site's two bonds carry more than the row's chain threshold.

The host side of each observable (accumulation over piles, errors, outputs) is in observables.py.
"""

import functools

import warp as wp

from .buffers import buffer_types
from .site import site_stress


@functools.cache
def row_observables(T):
    Model, State, Outputs, _, _ = buffer_types(T)

    @wp.func
    def bond_trig(p: int, s: int, st: State):
        x1 = st.t1[p, s]
        x2 = st.t2[p, s]
        return wp.cos(x1), wp.sin(x1), wp.cos(x2), wp.sin(x2)

    @wp.func
    def balance_error(V: T, gx: T, f1: T, f2: T, c1: T, s1: T, c2: T, s2: T, vmax: T) -> wp.float64:
        # in the kernel's precision: what float32 costs shows here
        bx = wp.abs(f2 * c2 - f1 * c1 - gx)
        by = wp.abs(f1 * s1 + f2 * s2 - V)
        return wp.float64(wp.max(bx, by) / vmax)

    @wp.func
    def stress_window(k: int, m: Model) -> int:
        return (k + m.window + 2 * m.window * m.w0) // (2 * m.window)

    @wp.func
    def add_stress(p: int, d: int, w: int, f1: T, f2: T, c1: T, s1: T, c2: T, s2: T, pushes: T,
                   m: Model, out: Outputs):
        sxx, syy, sxy = site_stress(f1, f2, c1, s1, c2, s2, pushes)
        inv = wp.float64(1.0) / wp.float64(m.window)
        out.stress[p, d, w, 0] = out.stress[p, d, w, 0] + wp.float64(sxx) * inv
        out.stress[p, d, w, 1] = out.stress[p, d, w, 1] + wp.float64(syy) * inv
        out.stress[p, d, w, 2] = out.stress[p, d, w, 2] + wp.float64(sxy) * inv

    @wp.func
    def strong_bonds(p: int, s: int, threshold: T, st: State) -> int:
        strong = int(0)
        if st.F1[p, s] > threshold:
            strong = strong + 1
        if st.F2[p, s] > threshold:
            strong = strong + 1
        return strong

    return bond_trig, balance_error, stress_window, add_stress, strong_bonds
