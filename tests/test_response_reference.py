"""The response to a point force on random fields, against the independent NumPy reference.

tests/test_response.py's exact cases are perfect lattices (theta1 = theta2 everywhere), where a wrong
rule of the site physics that is symmetric in the two bonds, or only acts on rolling sites, changes
nothing. Here every pile is a random field of a pile scene; the reference (tests/reference.py's row
solver, with its pile loop repeated below with the extra force added to one site's load before that
row is solved, as SPEC section 3 and granwarp's response do) solves each pile with and without the
force, and the mean dV and dAx over the piles, site by site at each measured depth (absent sites
carrying 0), must equal granwarp's response_fy and response_fx to 1e-9 of the row's largest load.
The forces are large enough (0.3 and 3 W) to change which grains roll, so the rollover rule is
exercised, not only its linearisation.

Mutation checks (issue 29; granwarp at dd16c64, this file run alone): the two bonds' capacities exchanged,
a buttress site without weight, and the horizontal terms of the two bond forces exchanged (site.bond_forces:
gx sin theta1 <-> gx sin theta2) each fail it, with the mean dV off the reference by 1.8, 1.5 and 1.3 W.
"""

import math

import numpy as np

import granwarp as gw
from reference import _solve_row

ROWS, RUNS, FORCE_DEPTH, FORCE_X = 28, 4, 5, 1.0
DEPTHS = (12, 28)
FORCES = (0.3, 3.0)
ANGLE_DEG = 20.0


def reference_loads(theta1, theta2, force=None, weight=1.0, tol=1e-13):
    """Per row, {k: (Ax, V)} of the loads each site receives (before pushes), from angle arrays (M, K),
    column k + K // 2. force = (row, k, dFx, dFy) adds (dFx, dFy) to that site's (Ax, V) before its row
    is solved (dFy > 0 pushes down)."""
    M, K = theta1.shape
    H = K // 2
    loads = {0: (0.0, weight)}
    out = []
    for r in range(M):
        if force is not None and force[0] == r:
            ax, vv = loads[force[1]]
            loads[force[1]] = (ax + force[2], vv + force[3])
        ks = sorted(loads)
        while True:
            Ax = [loads[k][0] for k in ks]
            V = [loads[k][1] for k in ks]
            t1 = [theta1[r, k + H] for k in ks]
            t2 = [theta2[r, k + H] for k in ks]
            c1 = [1 / math.tan(t) for t in t1]
            c2 = [1 / math.tan(t) for t in t2]
            R, L, G = _solve_row(ks, Ax, V, c1, c2, False, tol, 200_000)
            thr = 1e-12 * max(V)
            if R[-1] > thr:
                loads[ks[-1] + 2] = (0.0, weight)
            elif L[0] > thr:
                loads[ks[0] - 2] = (0.0, weight)
            else:
                break
            ks = sorted(loads)
        R[-1] = 0.0
        L[0] = 0.0
        out.append({k: loads[k] for k in ks})
        nxt = {}
        for i, k in enumerate(ks):
            gx = G[i] - R[i] + L[i]
            s = math.sin(t1[i] + t2[i])
            f1 = (V[i] * math.cos(t2[i]) - gx * math.sin(t2[i])) / s
            f2 = (V[i] * math.cos(t1[i]) + gx * math.sin(t1[i])) / s
            for kk in (k - 1, k + 1):
                nxt.setdefault(kk, [0.0, weight])
            nxt[k - 1][0] -= f1 * math.cos(t1[i])
            nxt[k - 1][1] += f1 * math.sin(t1[i])
            nxt[k + 1][0] += f2 * math.cos(t2[i])
            nxt[k + 1][1] += f2 * math.sin(t2[i])
        loads = {k: tuple(v) for k, v in nxt.items()}
    return out


def test_response_on_random_fields_matches_the_reference():
    s = gw.parse_scene(
        f'name = "resp-ref"\nrows = {ROWS}\nruns = {RUNS}\nseed = 17\n[angles]\nmin_deg = 25.0\nmax_deg = 65.0\n'
        f'[observables]\ndepths = [{", ".join(map(str, DEPTHS))}]\n[response]\nforces = [{", ".join(map(str, FORCES))}]\n'
        f'angle_deg = {ANGLE_DEG}\ndepth = {FORCE_DEPTH}\nx = {FORCE_X}\n[run]\nworkers = 1\n')
    res = gw.simulate_response(s)
    v = res.variables()
    x = res.stats.x
    H = 3 * ROWS
    a = math.radians(ANGLE_DEG)
    mean_v = np.zeros((len(FORCES), len(DEPTHS), len(x)))
    mean_a = np.zeros_like(mean_v)
    rolled_differently = 0
    scale = 0.0
    for p in range(RUNS):
        t1, t2 = gw.pile_field(s.seed, p, ROWS, H, s.theta_min, s.theta_max)
        base = reference_loads(t1, t2)
        for j, F in enumerate(FORCES):
            forced = reference_loads(t1, t2, force=(FORCE_DEPTH - 1, int(round(2 * FORCE_X)),
                                                    F * math.sin(a), F * math.cos(a)))
            rolled_differently += any(len(b) != len(f) for b, f in zip(base, forced))
            for d, depth in enumerate(DEPTHS):
                b, f = base[depth - 1], forced[depth - 1]
                scale = max(scale, max(vv for _, vv in f.values()))
                for k in set(b) | set(f):
                    i = int(np.flatnonzero(x == k / 2)[0])
                    fa, fv = f.get(k, (0.0, 0.0))
                    ba, bv = b.get(k, (0.0, 0.0))
                    mean_v[j, d, i] += (fv - bv) / RUNS
                    mean_a[j, d, i] += (fa - ba) / RUNS
    got_v, got_a = v["response_fy"].data, v["response_fx"].data
    assert got_v.shape == mean_v.shape
    tol = 1e-9 * scale
    assert np.abs(got_v - mean_v).max() < tol, f"mean dV differs from the reference by {np.abs(got_v - mean_v).max():.3g} W"
    assert np.abs(got_a - mean_a).max() < tol, f"mean dAx differs from the reference by {np.abs(got_a - mean_a).max():.3g} W"
    # the case is not trivial: the response spreads over many sites, and the larger force grows a pile
    # of another width in some row (its rollover pattern changed)
    assert (np.abs(mean_v[:, -1]) > 1e-3).sum(axis=-1).min() >= 10
    assert rolled_differently >= 1
