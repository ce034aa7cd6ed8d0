"""Non-horizontal links (docs/model.md, "Non-horizontal links"): the link from a site to its right
neighbour at an angle phi, uniform on [-phi_max, phi_max) from stream 5 of the left site's key.

contact.tilt_deg = phi_max in degrees, 0 <= phi_max < the smallest bond angle. The link i between sites i
and i + 1 carries C_i = R_i + L_{i+1} along e_i = (cos phi_i, sin phi_i); site i's bonds carry
gx_i = Ax_i + C_{i-1} cos phi_{i-1} - C_i cos phi_i and V'_i = V_i - C_{i-1} sin phi_{i-1} + C_i sin phi_i.
The rollover equations keep the horizontal law's pair form, R_i = max(0, u_i - L_{i+1}) and
L_i = max(0, v_i - R_{i-1}), with u_i = cr_i R_{i-1} - hi_i, v_i = cl_i L_{i+1} - lo_i and, per site,

    hi = (V cos theta2 - Ax sin theta2) / sin(theta2 + phi_i)    cr = sin(theta2 + phi_{i-1}) / sin(theta2 + phi_i)
    lo = (V cos theta1 + Ax sin theta1) / sin(theta1 - phi_{i-1})  cl = sin(theta1 - phi_i) / sin(theta1 - phi_{i-1})

(`link_setup`). The kernels keep hi and cr of slot s at hi[p, s] and hi[p, cap + s] (lo, cl alike), and
the cos and sin of the link to a site's right (the tilted State's tc, ts: kernels/buffers.py). A site that
rolls and is lifted by the pushes it receives (V' < 0) keeps a pulling bond, a few sites in 10,000
(benchmarks/tilt_lift.py). Below such sites a row can have several consistent rolling patterns, or
sweeps that cycle: the law runs with the thread strategy only (its ordered sweeps), and a row whose sweeps
do not converge stops its pile (benchmarks/tilt_strategies.py). At phi_max = 0 a scene runs the horizontal
law.
"""

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..core.plan import ContactMode, FieldMode
from ..core.random_field import STREAM_TILT, site_key_numpy, site_uniform_numpy
from .base import ContactLaw
from .contact import contact_pushes
from .hash import site_key, site_uniform

TILT = "contact.tilt_deg"


def smallest_angle_deg(values: dict, ctx) -> float:
    """The smallest bond angle (degrees) a scene's field can draw: angles.min_deg, or the displaced
    field's atan2(h - 2a, 1/2 + 2a) about its mean."""
    if values.get("angles.field", FieldMode.INDEPENDENT) == FieldMode.DISPLACED:
        h = 0.5 * math.tan(math.radians(0.5 * (ctx.theta_min_deg + ctx.theta_max_deg)))
        a = values.get("angles.displacement", 0.0)
        return math.degrees(math.atan2(h - 2 * a, 0.5 + 2 * a))
    return ctx.theta_min_deg


@functools.cache
def _data():
    @wp.struct
    class TiltedLink:
        phi_max: wp.float64  # radians
        wrap: int  # 2 width in a layer (k taken modulo it), 0 in a pile

    return TiltedLink


@functools.cache
def _funcs(T, periodic: bool):
    Data = _data()

    @wp.func
    def draw_tilt(f: Data, seed: wp.uint32, pid: int, r: int, k: int) -> T:
        # the angle of the link from site (r, k) to its right neighbour
        kk = k
        if wp.static(periodic):
            kk = (k + f.wrap) % f.wrap
        u = site_uniform(site_key(seed, pid, r, kk), STREAM_TILT)
        return T(f.phi_max * (wp.float64(2.0) * u - wp.float64(1.0)))

    @wp.func
    def link_setup(V: T, ax: T, c1: T, s1: T, c2: T, s2: T, pl: T, pr: T):
        # (hi, lo, cr, cl) of a site whose left link is at pl and right link at pr (see the module's text)
        cpl = wp.cos(pl)
        spl = wp.sin(pl)
        cpr = wp.cos(pr)
        spr = wp.sin(pr)
        s2r = s2 * cpr + c2 * spr  # sin(theta2 + phi_i)
        s1l = s1 * cpl - c1 * spl  # sin(theta1 - phi_{i-1})
        hi = (V * c2 - ax * s2) / s2r
        lo = (V * c1 + ax * s1) / s1l
        cr = (s2 * cpl + c2 * spl) / s2r
        cl = (s1 * cpr - c1 * spr) / s1l
        return hi, lo, cr, cl

    @wp.func
    def link_residual(R: T, L: T, Rl: T, Lr: T, hi: T, lo: T, cr: T, cl: T):
        # how far a site's (R, L) are from its rollover equations, its neighbours' pushes Rl = R_{i-1} and
        # Lr = L_{i+1} given
        zero = type(R)(0.0)
        dr = wp.abs(R - wp.max(zero, cr * Rl - hi - Lr))
        dl = wp.abs(L - wp.max(zero, cl * Lr - lo - Rl))
        return wp.max(dr, dl)

    @wp.func
    def bond_load(V: T, ax: T, Cl: T, Cr: T, cpl: T, spl: T, cpr: T, spr: T):
        # (gx, V') the bonds carry: the load from above with the two links' forces, Cl e_{i-1} - Cr e_i
        return ax + Cl * cpl - Cr * cpr, V - Cl * spl + Cr * spr

    @wp.func
    def link_stress(R: T, L: T, cpl: T, spl: T, cpr: T, spr: T):
        # the pushes a site gives, each along its own link: R e_i e_i + L e_{i-1} e_{i-1}
        return (
            R * cpr * cpr + L * cpl * cpl,
            R * spr * spr + L * spl * spl,
            R * cpr * spr + L * cpl * spl,
        )

    return SimpleNamespace(
        contact_pushes=contact_pushes,
        draw_tilt=draw_tilt,
        link_setup=link_setup,
        link_residual=link_residual,
        bond_load=bond_load,
        link_stress=link_stress,
    )


class TiltedLink(ContactLaw):
    name = ContactMode.TILTED
    tilted = True
    scene_keys = {
        TILT: (
            0.0,
            float,
            lambda v: math.isfinite(v) and v >= 0,
            "a number of degrees >= 0, below the smallest bond angle (0: horizontal links)",
        )
    }

    def refusal(self, model: str, geometry: str) -> str | None:
        if model == "q":
            return "tilted links need model = 'vector' (the q-model has no pushes)"
        return None

    def problems(self, values: dict, ctx) -> list[str]:
        phi = values.get(TILT, 0.0)
        if phi <= 0:
            return []
        out = []
        least = smallest_angle_deg(values, ctx)
        if not phi < least:
            out.append(
                f"{TILT}: must be below the smallest bond angle, {least:.6g} degrees here (a push along a link "
                f"steeper than a bond would load that bond instead of relieving it), got {phi!r}"
            )
        if not ctx.rollover:
            out.append(f"{TILT}: {phi!r} needs effects.rollover = true (without the rollover there are no pushes)")
        if values.get("rollover.reangle", 0.0) > 0:
            out.append(f"{TILT}: tilted links cannot be combined with rollover.reangle above 0")
        if getattr(ctx, "strategy", "auto") == "block":
            out.append(
                f"run.strategy: 'block' cannot run tilted links ({TILT} = {phi!r}): a deep row can have more than "
                "one consistent rolling pattern, and the block's parallel sweeps can cycle between them or settle "
                "in another one than the ordered sweeps (docs/model.md, \"Non-horizontal links\"); use 'thread' "
                "or 'auto'"
            )
        return out

    def data_type(self, T):
        return _data()

    def fill(self, data, params, given, device, empty):
        data.phi_max = wp.float64(math.radians(float(self.option(params, TILT))))
        data.wrap = 2 * params.layer_width
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return _funcs(T, periodic)

    def numpy(self, seed: int, pile, r, k, params):
        """phi (radians) of the links from sites (r, k) to their right neighbours, as the kernels draw them."""
        phi_max = math.radians(float(self.option(params, TILT)))
        wrap = 2 * params.layer_width
        k = np.asarray(k)
        key = site_key_numpy(seed, pile, r, (k + wrap) % wrap if wrap else k)
        return phi_max * (2.0 * site_uniform_numpy(key, STREAM_TILT) - 1.0)
