"""Peers for the speed benchmark: what a user would otherwise write, on the same work as granwarp.

- `numba_piles`: one pile per call of an @njit function: the SPEC's site-by-site Gauss-Seidel in
  alternating directions, buttresses, the same random field (the hash ported to Numba).
- `numba_gw_piles`: granwarp's own algorithm ported to Numba (the fair peer): Gauss-Seidel over
  contacts, each contact solved exactly (model.contact.contact_pushes), sweep pairs in alternating directions,
  convergence judged on the SPEC's residual (row_solver.py; taken by the backward sweep as it goes, the
  whole row read only at a row's start and after a buttress grows), each site's cos and sin taken once,
  the same formulas and order as the thread strategy, so that a timing against it says how much of
  granwarp's lead is Warp's code and how much the algorithm.
- `numpy_piles`: vectorised across piles, row by row; each half-sweep of the fixpoint is the max-plus
  recurrence R_i = max(0, e_i + R_{i-1}) done as a prefix scan (R = S - min(0, cummin S)).

Both return, per pile, the bottom row's k, V, f1, f2 and the per-row widths, so the benchmark can check
that they give the same forces as granwarp before it times them. Written for benchmarks only.
"""

from __future__ import annotations

import math

import numpy as np

from granwarp.core.random_field import _GOLD, _M, K_OFFSET
from granwarp.model import angles_numpy

# ---- Numba -------------------------------------------------------------------------------------


def _numba_angles(nb):
    """The random field's hash in Numba (model/hash.py), bit for bit: angles(seed, pile, r, k, tmin, span)."""

    @nb.njit(inline="always")
    def mix(h):
        h = np.uint32(((h >> np.uint32(16)) ^ h) * np.uint32(_M))
        h = np.uint32(((h >> np.uint32(16)) ^ h) * np.uint32(_M))
        return np.uint32((h >> np.uint32(16)) ^ h)

    @nb.njit(inline="always")
    def uniform(key, stream):
        a = mix(np.uint32(key + np.uint32(2 * stream + 1) * np.uint32(_GOLD)))
        b = mix(np.uint32(key + np.uint32(2 * stream + 2) * np.uint32(_GOLD)))
        return (float(a >> np.uint32(5)) * 67108864.0 + float(b >> np.uint32(6))) * 1.1102230246251565e-16

    @nb.njit
    def angles(seed, pile, r, k, tmin, span):
        h = mix(np.uint32(seed) ^ np.uint32(_GOLD))
        h = mix(h ^ np.uint32(pile))
        h = mix(h ^ np.uint32(r))
        h = mix(h ^ np.uint32(k + K_OFFSET))
        return tmin + span * uniform(h, 0), tmin + span * uniform(h, 1)

    return angles


def _numba_kernel():
    import numba as nb

    angles = _numba_angles(nb)

    @nb.njit
    def pile(seed, p, M, tmin, tmax, W, tol, cap):
        span = tmax - tmin
        V = np.zeros(cap)
        Ax = np.zeros(cap)
        Vn = np.zeros(cap)
        Axn = np.zeros(cap)
        t1 = np.zeros(cap)
        t2 = np.zeros(cap)
        R = np.zeros(cap)
        L = np.zeros(cap)
        hi = np.zeros(cap)  # V cot(theta2), V cot(theta1): the bonds' x capacities
        lo = np.zeros(cap)
        widths = np.zeros(M, np.int64)
        off = cap // 2  # index of k = 0 in a row of even parity; site index i <-> k = 2 i - off (+ par)
        s0, n = off // 2, 1
        V[s0] = W
        f1 = np.zeros(cap)
        f2 = np.zeros(cap)
        for r in range(M):
            par = r % 2
            for i in range(s0, s0 + n):
                t1[i], t2[i] = angles(seed, p, r, 2 * i - off + par, tmin, span)
                hi[i] = V[i] / math.tan(t2[i])
                lo[i] = V[i] / math.tan(t1[i])
                R[i] = 0.0
                L[i] = 0.0
            while True:
                vmax = V[s0 : s0 + n].max()
                for sweep in range(100000):
                    lo_i, hi_i, step = (s0, s0 + n, 1) if sweep % 2 == 0 else (s0 + n - 1, s0 - 1, -1)
                    for i in range(lo_i, hi_i, step):
                        g = Ax[i] + (R[i - 1] if i > s0 else 0.0) - (L[i + 1] if i < s0 + n - 1 else 0.0)
                        R[i] = max(0.0, g - hi[i])
                        L[i] = max(0.0, -g - lo[i])
                    res = 0.0
                    for i in range(s0, s0 + n):
                        g = Ax[i] + (R[i - 1] if i > s0 else 0.0) - (L[i + 1] if i < s0 + n - 1 else 0.0)
                        res = max(res, abs(R[i] - max(0.0, g - hi[i])), abs(L[i] - max(0.0, -g - lo[i])))
                    if res <= tol * vmax:
                        break
                if R[s0 + n - 1] > tol * vmax:
                    b = s0 + n
                elif L[s0] > tol * vmax:
                    b = s0 - 1
                    s0 -= 1
                else:
                    break
                n += 1
                V[b], Ax[b], R[b], L[b] = W, 0.0, 0.0, 0.0
                t1[b], t2[b] = angles(seed, p, r, 2 * b - off + par, tmin, span)
                hi[b] = W / math.tan(t2[b])
                lo[b] = W / math.tan(t1[b])
            R[s0 + n - 1] = 0.0
            L[s0] = 0.0
            widths[r] = n
            s0n = s0 - 1 + par
            for i in range(s0n, s0n + n + 1):
                Vn[i] = W
                Axn[i] = 0.0
            for i in range(s0, s0 + n):
                g = Ax[i] + (R[i - 1] if i > s0 else 0.0) - (L[i + 1] if i < s0 + n - 1 else 0.0) - R[i] + L[i]
                c1, s1, c2, s2 = math.cos(t1[i]), math.sin(t1[i]), math.cos(t2[i]), math.sin(t2[i])
                s12 = s1 * c2 + c1 * s2
                f1[i] = (V[i] * c2 - g * s2) / s12
                f2[i] = (V[i] * c1 + g * s1) / s12
                Vn[i - 1 + par] += f1[i] * s1
                Axn[i - 1 + par] -= f1[i] * c1
                Vn[i + par] += f2[i] * s2
                Axn[i + par] += f2[i] * c2
            if r < M - 1:
                V, Vn = Vn, V
                Ax, Axn = Axn, Ax
                s0, n = s0n, n + 1
        par = (M - 1) % 2
        ks = 2 * np.arange(s0, s0 + n) - off + par
        return ks, V[s0 : s0 + n].copy(), f1[s0 : s0 + n].copy(), f2[s0 : s0 + n].copy(), widths

    return pile


_NUMBA = None


def numba_piles(seed, piles, rows, tmin, tmax, weight=1.0, tol=1e-12):
    global _NUMBA
    if _NUMBA is None:
        _NUMBA = _numba_kernel()
    cap = 4 * rows + 64
    cap += cap % 4
    return [_NUMBA(np.uint32(seed), p, rows, tmin, tmax, weight, tol, cap) for p in piles]


def _numba_gw_kernel():
    import numba as nb

    angles = _numba_angles(nb)

    @nb.njit
    def residual(Ax, R, L, hi, lo, s0, n):
        res = 0.0
        for j in range(n):
            i = s0 + j
            g = Ax[i] + (R[i - 1] if j > 0 else 0.0) - (L[i + 1] if j < n - 1 else 0.0)
            res = max(res, abs(R[i] - max(0.0, g - hi[i])), abs(L[i] - max(0.0, -g - lo[i])))
        return res

    @nb.njit(inline="always")
    def contact(t, Ax, R, L, hi, lo, s0, n):
        # contact t joins local sites t and t + 1; t = -1 and t = n - 1 are the open ends
        a, b = t, t + 1
        u = 0.0
        v = 0.0
        if a >= 0:
            u = Ax[s0 + a] + (R[s0 + a - 1] if a - 1 >= 0 else 0.0) - hi[s0 + a]
        if b < n:
            v = -Ax[s0 + b] + (L[s0 + b + 1] if b + 1 < n else 0.0) - lo[s0 + b]
        if a >= 0 and b < n:
            if u >= v:
                R[s0 + a] = max(0.0, u)
                L[s0 + b] = 0.0
            else:
                R[s0 + a] = 0.0
                L[s0 + b] = max(0.0, v)
        elif a >= 0:
            R[s0 + a] = max(0.0, u)
        else:
            L[s0 + b] = max(0.0, v)

    @nb.njit
    def pile(seed, p, M, tmin, tmax, W, tol, cap, max_iter):
        span = tmax - tmin
        V = np.zeros(cap)
        Ax = np.zeros(cap)
        Vn = np.zeros(cap)
        Axn = np.zeros(cap)
        c1a = np.zeros(cap)
        s1a = np.zeros(cap)
        c2a = np.zeros(cap)
        s2a = np.zeros(cap)
        R = np.zeros(cap)
        L = np.zeros(cap)
        hi = np.zeros(cap)
        lo = np.zeros(cap)
        f1 = np.zeros(cap)
        f2 = np.zeros(cap)
        widths = np.zeros(M, np.int64)
        s0, n = cap // 2, 1  # granwarp's slots: k = 2 s - cap + par
        V[s0] = W
        for r in range(M):
            par = r % 2
            vmax = 0.0
            for i in range(s0, s0 + n):
                t1, t2 = angles(seed, p, r, 2 * i - cap + par, tmin, span)
                c1a[i], s1a[i], c2a[i], s2a[i] = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
                hi[i] = V[i] * c2a[i] / s2a[i]
                lo[i] = V[i] * c1a[i] / s1a[i]
                R[i] = 0.0
                L[i] = 0.0
                vmax = max(vmax, V[i])
            tolv = tol * vmax
            iters = 0
            full = True
            res = 0.0
            while True:
                if full:
                    res = residual(Ax, R, L, hi, lo, s0, n)
                if res <= tolv:
                    if R[s0 + n - 1] > tolv:
                        b = s0 + n
                    elif L[s0] > tolv:
                        b = s0 - 1
                        s0 -= 1
                    else:
                        break
                    if b < 1 or b >= cap - 1:
                        raise RuntimeError("row wider than the row buffer")
                    n += 1
                    V[b], Ax[b] = W, 0.0
                    t1, t2 = angles(seed, p, r, 2 * b - cap + par, tmin, span)
                    c1a[b], s1a[b], c2a[b], s2a[b] = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
                    hi[b] = W * c2a[b] / s2a[b]
                    lo[b] = W * c1a[b] / s1a[b]
                    R[b] = 0.0
                    L[b] = 0.0
                    full = True
                    continue
                if iters >= max_iter:
                    raise RuntimeError("row did not converge")
                for t in range(-1, n):
                    contact(t, Ax, R, L, hi, lo, s0, n)
                # the backward sweep takes the residual of each site it leaves final (site t + 1
                # after contact t), so the row is read whole only at its start and after a buttress
                res = 0.0
                for t in range(n - 1, -2, -1):
                    contact(t, Ax, R, L, hi, lo, s0, n)
                    if t <= n - 2:
                        j = t + 1
                        i = s0 + j
                        g = Ax[i] + (R[i - 1] if j > 0 else 0.0) - (L[i + 1] if j < n - 1 else 0.0)
                        res = max(res, abs(R[i] - max(0.0, g - hi[i])), abs(L[i] - max(0.0, -g - lo[i])))
                full = False
                iters += 1
            R[s0 + n - 1] = 0.0
            L[s0] = 0.0
            widths[r] = n
            last = r + 1 >= M
            s0n = s0 - 1 + par
            if not last:
                for i in range(s0n, s0n + n + 1):
                    Vn[i] = W
                    Axn[i] = 0.0
            for j in range(n):
                i = s0 + j
                g = Ax[i] + (R[i - 1] if j > 0 else 0.0) - (L[i + 1] if j < n - 1 else 0.0) - R[i] + L[i]
                c1, s1, c2, s2 = c1a[i], s1a[i], c2a[i], s2a[i]
                s12 = s1 * c2 + c1 * s2
                f1[i] = (V[i] * c2 - g * s2) / s12
                f2[i] = (V[i] * c1 + g * s1) / s12
                if not last:
                    Vn[i - 1 + par] += f1[i] * s1
                    Axn[i - 1 + par] -= f1[i] * c1
                    Vn[i + par] += f2[i] * s2
                    Axn[i + par] += f2[i] * c2
            if not last:
                V, Vn = Vn, V
                Ax, Axn = Axn, Ax
                s0, n = s0n, n + 1
        par = (M - 1) % 2
        ks = 2 * np.arange(s0, s0 + n) - cap + par
        return ks, V[s0 : s0 + n].copy(), f1[s0 : s0 + n].copy(), f2[s0 : s0 + n].copy(), widths

    return pile


_NUMBA_GW = None


def numba_gw_piles(seed, piles, rows, tmin, tmax, weight=1.0, tol=1e-12, max_iter=10000):
    global _NUMBA_GW
    if _NUMBA_GW is None:
        _NUMBA_GW = _numba_gw_kernel()
    cap = 8 * rows + 64  # room for wide-angle buttresses (granwarp grows its buffers instead)
    return [_NUMBA_GW(np.uint32(seed), p, rows, tmin, tmax, weight, tol, cap, max_iter) for p in piles]


# ---- NumPy ---------------------------------------------------------------------------------------


def _scan_right(e, live):
    """R_i = max(0, e_i + R_{i-1}) along axis 1, restarting at 0; entries outside `live` stay 0."""
    S = np.cumsum(np.where(live, e, 0.0), axis=1)
    R = S - np.minimum(np.minimum.accumulate(S, axis=1), 0.0)
    return np.where(live, R, 0.0)


def numpy_piles(seed, piles, rows, tmin, tmax, weight=1.0, tol=1e-12, max_sweeps=100000):
    piles = np.asarray(piles)
    P = len(piles)
    cap = 4 * rows + 64
    off = cap // 2
    V = np.zeros((P, cap))
    Ax = np.zeros((P, cap))
    V[:, off // 2] = weight
    s0 = np.full(P, off // 2)
    n = np.ones(P, dtype=int)
    idx = np.arange(cap)[None, :]
    widths = np.zeros((P, rows), dtype=int)
    rows_i = np.arange(P)
    for r in range(rows):
        par = r % 2
        k = 2 * idx - off + par
        t1, t2 = angles_numpy(seed, piles[:, None], r, k, tmin, tmax)
        hi, lo = V / np.tan(t2), V / np.tan(t1)
        R = np.zeros((P, cap))
        L = np.zeros((P, cap))
        while True:
            live = (idx >= s0[:, None]) & (idx < (s0 + n)[:, None])
            vmax = np.where(live, V, 0).max(axis=1)
            for _ in range(max_sweeps):
                Lr = np.concatenate([L[:, 1:], np.zeros((P, 1))], axis=1)
                R = _scan_right(Ax - Lr - hi, live)
                Rl = np.concatenate([np.zeros((P, 1)), R[:, :-1]], axis=1)
                L = _scan_right((-Ax - Rl - lo)[:, ::-1], live[:, ::-1])[:, ::-1]
                # contacts whose two sides both push: solve each pair exactly, even contacts then odd
                # (plain sweeps crawl there when the two pushes nearly cancel)
                for color in (0, 1):
                    both = live & np.concatenate([live[:, 1:], np.zeros((P, 1), bool)], axis=1)
                    both &= idx % 2 == color
                    if not both.any():
                        continue
                    Rl = np.concatenate([np.zeros((P, 1)), R[:, :-1]], axis=1)
                    L2 = np.concatenate([L[:, 2:], np.zeros((P, 2))], axis=1)
                    Axr = np.concatenate([Ax[:, 1:], np.zeros((P, 1))], axis=1)
                    lor = np.concatenate([lo[:, 1:], np.zeros((P, 1))], axis=1)
                    u = Ax + Rl - hi
                    v = -Axr + L2 - lor
                    keep_r = u >= v
                    newR = np.where(both, np.where(keep_r, np.maximum(u, 0.0), 0.0), R)
                    newLr = np.where(both, np.where(keep_r, 0.0, np.maximum(v, 0.0)), 0.0)
                    R = newR
                    Lshift = np.concatenate([np.zeros((P, 1)), newLr[:, :-1]], axis=1)
                    mask = np.concatenate([np.zeros((P, 1), bool), both[:, :-1]], axis=1)
                    L = np.where(mask, Lshift, L)
                Lr = np.concatenate([L[:, 1:], np.zeros((P, 1))], axis=1)
                G = Ax + Rl - Lr
                res = np.where(
                    live, np.maximum(np.abs(R - np.maximum(0, G - hi)), np.abs(L - np.maximum(0, -G - lo))), 0
                )
                if np.all(res.max(axis=1) <= tol * vmax):
                    break
            last, first = s0 + n - 1, s0
            grow_r = R[rows_i, last] > tol * vmax
            grow_l = ~grow_r & (L[rows_i, first] > tol * vmax)
            if not (grow_r.any() or grow_l.any()):
                break
            for p in np.flatnonzero(grow_r | grow_l):
                b = s0[p] + n[p] if grow_r[p] else s0[p] - 1
                V[p, b], Ax[p, b] = weight, 0.0
                hi[p, b], lo[p, b] = weight / np.tan(t2[p, b]), weight / np.tan(t1[p, b])
                if grow_l[p]:
                    s0[p] -= 1
                n[p] += 1
        R[rows_i, s0 + n - 1] = 0.0
        L[rows_i, s0] = 0.0
        live = (idx >= s0[:, None]) & (idx < (s0 + n)[:, None])
        widths[:, r] = n
        Rl = np.concatenate([np.zeros((P, 1)), R[:, :-1]], axis=1)
        Lr = np.concatenate([L[:, 1:], np.zeros((P, 1))], axis=1)
        g = Ax + Rl - Lr - R + L
        c1, s1, c2, s2 = np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2)
        s12 = s1 * c2 + c1 * s2
        f1 = np.where(live, (V * c2 - g * s2) / s12, 0.0)
        f2 = np.where(live, (V * c1 + g * s1) / s12, 0.0)
        if r == rows - 1:
            break
        Vn = np.where((idx >= (s0 - 1 + par)[:, None]) & (idx < (s0 + n + par)[:, None]), weight, 0.0)
        Axn = np.zeros((P, cap))
        sh = -1 + par  # left descendant index = i - 1 + par, right = i + par
        Vn += np.roll(f1 * s1, sh, axis=1) + np.roll(f2 * s2, par, axis=1)
        Axn += -np.roll(f1 * c1, sh, axis=1) + np.roll(f2 * c2, par, axis=1)
        V, Ax = Vn, Axn
        s0, n = s0 - 1 + par, n + 1
    out = []
    par = (rows - 1) % 2
    for p in range(P):
        sl = slice(s0[p], s0[p] + n[p])
        out.append(
            (
                2 * np.arange(s0[p], s0[p] + n[p]) - off + par,
                V[p, sl].copy(),
                f1[p, sl].copy(),
                f2[p, sl].copy(),
                widths[p],
            )
        )
    return out
