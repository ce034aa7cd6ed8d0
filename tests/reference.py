"""An independent, plain NumPy/Python implementation of SPEC section 3, for checking granwarp.

It shares no code with granwarp: site-by-site Gauss-Seidel sweeps in alternating directions on the
SPEC's own equations, buttresses added one at a time, dictionaries keyed by k. Slow, small piles only.
"""

from __future__ import annotations

import math

import numpy as np

SWEEPS: list[int] = []  # sweeps each row solve took (for finding slow cases)


def _solve_row(ks, Ax, V, c1, c2, periodic, tol, max_sweeps):
    n = len(ks)
    R = np.zeros(n)
    L = np.zeros(n)

    def nb(i, d):
        j = i + d
        if periodic:
            return j % n
        return j if 0 <= j < n else None

    def Gx(i):
        g = Ax[i]
        jl, jr = nb(i, -1), nb(i, +1)
        if jl is not None:
            g += R[jl]
        if jr is not None:
            g -= L[jr]
        return g

    vmax = max(V)
    for sweep in range(max_sweeps):
        order = range(n) if sweep % 2 == 0 else range(n - 1, -1, -1)
        for i in order:
            g = Gx(i)
            R[i] = max(0.0, g - V[i] * c2[i])
            L[i] = max(0.0, -g - V[i] * c1[i])
        res = max(
            max(abs(R[i] - max(0.0, Gx(i) - V[i] * c2[i])), abs(L[i] - max(0.0, -Gx(i) - V[i] * c1[i])))
            for i in range(n)
        )
        if res <= tol * vmax:
            SWEEPS.append(sweep + 1)
            return R, L, [Gx(i) for i in range(n)]
    raise RuntimeError("reference row did not converge")


def _solve_row_tilted(Ax, V, t1, t2, phl, phr, tol, max_sweeps):
    """A line's row with links at angles (docs/model.md, "Non-horizontal links"), from the vector balance of
    each site: the link to the right of site i has direction (cos phr[i], sin phr[i]) and carries the
    compression C_i = R_i + L_{i+1}; site i's bonds carry its load with the links' forces on it. A site
    whose bond would pull with its own pushes zero pushes along its link just enough to unload that bond."""
    n = len(V)
    R = np.zeros(n)
    L = np.zeros(n)

    def bond_load(i, Ri, Li):
        # (gx, V') the bonds of site i carry with its own pushes (Ri, Li) and the neighbours' as they are
        cl = (R[i - 1] if i > 0 else 0.0) + Li
        cr = Ri + (L[i + 1] if i + 1 < n else 0.0)
        gx = Ax[i] + cl * math.cos(phl[i]) - cr * math.cos(phr[i])
        vy = V[i] - cl * math.sin(phl[i]) + cr * math.sin(phr[i])
        return gx, vy

    def forces(i, gx, vy):
        s12 = math.sin(t1[i] + t2[i])
        return (vy * math.cos(t2[i]) - gx * math.sin(t2[i])) / s12, (vy * math.cos(t1[i]) + gx * math.sin(t1[i])) / s12

    def update(i):
        # f1 grows with R_i at the rate sin(theta2 + phi_right) / s12, f2 with L_i at sin(theta1 - phi_left) / s12
        f1, f2 = forces(i, *bond_load(i, 0.0, 0.0))
        s12 = math.sin(t1[i] + t2[i])
        r = max(0.0, -f1 * s12 / math.sin(t2[i] + phr[i]))
        lft = max(0.0, -f2 * s12 / math.sin(t1[i] - phl[i]))
        return r, lft

    vmax = max(V)
    for sweep in range(max_sweeps):
        order = range(n) if sweep % 2 == 0 else range(n - 1, -1, -1)
        for i in order:
            R[i], L[i] = update(i)
        res = max(max(abs(R[i] - a), abs(L[i] - b)) for i, (a, b) in enumerate(update(i) for i in range(n)))
        if res <= tol * vmax:
            SWEEPS.append(sweep + 1)
            return R, L, bond_load, forces
    raise RuntimeError("reference row did not converge")


def tilt_field(seed: int, pile: int, rows: int, half_width: int, phi_max: float):
    """phi (rows, 2 half_width + 1), column k + half_width: the angle of the link from site (r, k) to
    (r, k + 2), uniform on [-phi_max, phi_max) from stream 5 of site (r, k)."""
    K = 2 * half_width + 1
    phi = np.zeros((rows, K))
    for r in range(rows):
        for c in range(K):
            phi[r, c] = phi_max * (2 * _site_uniform(seed, pile, r, c - half_width, 5) - 1)
    return phi


def reference_tilted_pile(theta1, theta2, phi, *, weight=1.0, tol=1e-13, max_sweeps=200_000):
    """Rows of a pile with links at angles phi (M, K) (tilt_field's layout), with the rollover: list of
    dicts k, V, Ax, gx, Vb (the vertical load the bonds carry), f1, f2, R, L."""
    M, K = theta1.shape
    H = K // 2
    loads = {0: (0.0, weight)}
    out = []
    for r in range(M):
        while True:
            ks = sorted(loads)
            Ax = [loads[k][0] for k in ks]
            V = [loads[k][1] for k in ks]
            t1 = [float(theta1[r, k + H]) for k in ks]
            t2 = [float(theta2[r, k + H]) for k in ks]
            phl = [float(phi[r, k - 2 + H]) for k in ks]
            phr = [float(phi[r, k + H]) for k in ks]
            R, L, bond_load, forces = _solve_row_tilted(Ax, V, t1, t2, phl, phr, tol, max_sweeps)
            thr = 1e-12 * max(V)
            if R[-1] > thr:
                loads[ks[-1] + 2] = (0.0, weight)
                continue
            if L[0] > thr:
                loads[ks[0] - 2] = (0.0, weight)
                continue
            break
        R[-1] = 0.0
        L[0] = 0.0
        gx, vb, f1, f2 = [], [], [], []
        for i in range(len(ks)):
            g, v = bond_load(i, R[i], L[i])
            a, b = forces(i, g, v)
            gx.append(g)
            vb.append(v)
            f1.append(a)
            f2.append(b)
        out.append(
            dict(
                k=np.array(ks),
                V=np.array(V),
                Ax=np.array(Ax),
                gx=np.array(gx),
                Vb=np.array(vb),
                f1=np.array(f1),
                f2=np.array(f2),
                R=np.array(R),
                L=np.array(L),
            )
        )
        nxt = {}
        for i, k in enumerate(ks):
            for kk in (k - 1, k + 1):
                nxt.setdefault(kk, [0.0, weight])
            nxt[k - 1][0] -= f1[i] * math.cos(t1[i])
            nxt[k - 1][1] += f1[i] * math.sin(t1[i])
            nxt[k + 1][0] += f2[i] * math.cos(t2[i])
            nxt[k + 1][1] += f2[i] * math.sin(t2[i])
        loads = {k: tuple(v) for k, v in nxt.items()}
    return out


def _turn(angle, eps):
    # a rolled grain's unbroken bond, turned towards the vertical by the fraction eps of what is left
    return angle + eps * (math.pi / 2 - angle)


def reference_pile(
    theta1, theta2, *, weight=1.0, rollover=True, tol=1e-13, max_sweeps=200_000, force=None, reangle=0.0
):
    """Rows of a pile from angle arrays (M, K), column k + K // 2: list of dicts k, V, Ax, f1, f2, R, L,
    theta1, theta2 (the angles as solved), reangled (sites re-angled) and passes (re-angling passes).
    force = (row, k, dFx, dFy) adds (dFx, dFy) to that site's (Ax, V) before its row is solved.
    reangle = eps > 0: once a row with its buttresses is solved, every site that rolls (R or L above
    1e-12 max V) and has not turned yet turns its remaining bond by eps towards the vertical, and the row
    is solved again, until no new site rolls."""
    M, K = theta1.shape
    H = K // 2
    loads = {0: (0.0, weight)}
    out = []
    for r in range(M):
        if force is not None and force[0] == r:
            ax, vv = loads[force[1]]
            loads[force[1]] = (ax + force[2], vv + force[3])
        ks = sorted(loads)
        ang1, ang2 = {}, {}  # this row's angles by k, as turned so far
        turned = set()
        passes = 0
        while True:
            for k in ks:
                ang1.setdefault(k, float(theta1[r, k + H]))
                ang2.setdefault(k, float(theta2[r, k + H]))
            Ax = [loads[k][0] for k in ks]
            V = [loads[k][1] for k in ks]
            t1 = [ang1[k] for k in ks]
            t2 = [ang2[k] for k in ks]
            c1 = [1 / math.tan(t) for t in t1]
            c2 = [1 / math.tan(t) for t in t2]
            if rollover:
                R, L, G = _solve_row(ks, Ax, V, c1, c2, False, tol, max_sweeps)
                thr = 1e-12 * max(V)
                if R[-1] > thr:
                    loads[ks[-1] + 2] = (0.0, weight)
                    ks = sorted(loads)
                    continue
                if L[0] > thr:
                    loads[ks[0] - 2] = (0.0, weight)
                    ks = sorted(loads)
                    continue
                new = [i for i, k in enumerate(ks) if k not in turned and (R[i] > thr or L[i] > thr)]
                if reangle > 0 and new:
                    for i in new:
                        if R[i] > thr:
                            ang2[ks[i]] = _turn(ang2[ks[i]], reangle)
                        else:
                            ang1[ks[i]] = _turn(ang1[ks[i]], reangle)
                        turned.add(ks[i])
                    passes += 1
                    continue
                R[-1] = 0.0
                L[0] = 0.0
                gx = [G[i] - R[i] + L[i] for i in range(len(ks))]
            else:
                R, L = np.zeros(len(ks)), np.zeros(len(ks))
                gx = Ax
            break
        f1, f2 = [], []
        for i in range(len(ks)):
            s = math.sin(t1[i] + t2[i])
            f1.append((V[i] * math.cos(t2[i]) - gx[i] * math.sin(t2[i])) / s)
            f2.append((V[i] * math.cos(t1[i]) + gx[i] * math.sin(t1[i])) / s)
        out.append(
            dict(
                k=np.array(ks),
                V=np.array(V),
                Ax=np.array(Ax),
                f1=np.array(f1),
                f2=np.array(f2),
                R=np.array(R),
                L=np.array(L),
                theta1=np.array(t1),
                theta2=np.array(t2),
                reangled=len(turned),
                passes=passes,
            )
        )
        nxt = {}
        for i, k in enumerate(ks):
            for kk in (k - 1, k + 1):
                nxt.setdefault(kk, [0.0, weight])
            nxt[k - 1][0] -= f1[i] * math.cos(t1[i])
            nxt[k - 1][1] += f1[i] * math.sin(t1[i])
            nxt[k + 1][0] += f2[i] * math.cos(t2[i])
            nxt[k + 1][1] += f2[i] * math.sin(t2[i])
        loads = {k: tuple(v) for k, v in nxt.items()}
    return out


# ---- the displaced angle field (docs/model.md, "Angles from displaced grains"), from its equations ----

_MASK = 0xFFFFFFFF
_HASH_M = 0x45D9F3B
_HASH_GOLD = 0x3C6EF372


def _mix(h: int) -> int:
    h = (((h >> 16) ^ h) * _HASH_M) & _MASK
    h = (((h >> 16) ^ h) * _HASH_M) & _MASK
    return (h >> 16) ^ h


def _site_uniform(seed: int, pile: int, r: int, k: int, stream: int) -> float:
    """The site hash of the angle fields in plain integers: uniform on [0, 1) with 53 bits."""
    h = _mix((seed ^ _HASH_GOLD) & _MASK)
    h = _mix(h ^ (pile & _MASK))
    h = _mix(h ^ (r & _MASK))
    key = _mix(h ^ ((k + (1 << 30)) & _MASK))
    a = _mix((key + (2 * stream + 1) * _HASH_GOLD) & _MASK)
    b = _mix((key + (2 * stream + 2) * _HASH_GOLD) & _MASK)
    return ((a >> 5) * 67108864 + (b >> 6)) / 2.0**53


def displaced_field(seed: int, pile: int, rows: int, half_width: int, theta_mean: float, a: float):
    """theta1, theta2 (rows, 2 half_width + 1) of a pile from its grains' positions: grain (r, k) at
    (k/2 + a xi_x, -r h + a xi_y), xi on [-1, 1) from streams 3 (x) and 4 (y), h = tan(theta_mean)/2;
    each bond's angle is that of the segment from the grain to its descendant."""
    h = math.tan(theta_mean) / 2
    pos = {}

    def at(r, k):
        if (r, k) not in pos:
            xi_x = 2 * _site_uniform(seed, pile, r, k, 3) - 1
            xi_y = 2 * _site_uniform(seed, pile, r, k, 4) - 1
            pos[r, k] = (k / 2 + a * xi_x, -r * h + a * xi_y)
        return pos[r, k]

    K = 2 * half_width + 1
    t1, t2 = np.zeros((rows, K)), np.zeros((rows, K))
    for r in range(rows):
        for c in range(K):
            k = c - half_width
            x, y = at(r, k)
            xl, yl = at(r + 1, k - 1)
            xr, yr = at(r + 1, k + 1)
            t1[r, c] = math.atan2(y - yl, x - xl)
            t2[r, c] = math.atan2(y - yr, xr - x)
    return t1, t2


def strong_bonds(rows, chain_factor: float) -> np.ndarray:
    """SPEC's force chains: (row, k, to_k, force, force / row mean) of every bond of a pile's rows (RowForces)
    above chain_factor x its row's mean bond force, row by row, left bond before right."""
    out = []
    for r, row in enumerate(rows):
        mean = (row.f1.sum() + row.f2.sum()) / (2 * len(row.k))
        for i, k in enumerate(row.k):
            for f, to in ((row.f1[i], k - 1), (row.f2[i], k + 1)):
                if f > chain_factor * mean:
                    out.append((r, int(k), int(to), float(f), float(f / mean)))
    return np.array(out)
