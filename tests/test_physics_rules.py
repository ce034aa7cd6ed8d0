"""Physics checks that single out one rule each: the chain threshold and the
two bonds' rollover capacities. Each compares granwarp with an answer it did not compute: a closed form
or the SPEC's own equations and the independent NumPy reference (tests/reference.py).

Mutation checks (granwarp at dd16c64, this file run alone): the chain threshold doubled
(observables/chains.py: 2 x factor x the row's mean) fails the three closed-form cases ("row 1: 0.0 chain
bonds at c = 1.3, closed form 2"); the two capacities exchanged (row_setup.setup_site: hi = V cot theta1,
lo = V cot theta2, both trig branches) fails both capacity cases on the SPEC's equations ("row 2: L
against max(0, -Gx - V cot theta1)", a difference of 0.19 W), with every row converged: a physics
comparison, not a solver error.
"""

import math

import numpy as np
import pytest

import granwarp as gw

from reference import reference_pile

ROWS = 60


def perfect_chain_count(r: int, c: float) -> int | None:
    """Chain bonds of row r of the perfect lattice at threshold c, in closed form (SPEC section 6):
    site j = 0..r of row r has f2 = (j+1) W/(2 sin theta), f1 = (r-j+1) W/(2 sin theta), so the row's
    mean bond force is (r+2) W/(4 sin theta) and a bond is a chain bond when its j+1 (or r-j+1)
    exceeds c (r+2)/2; the two bonds give the same count. None where a bond sits within 1e-6 of the
    threshold (round-off would decide)."""
    thr = c * (r + 2) / 2
    n = np.arange(1, r + 2)
    if np.any(np.abs(n - thr) < 1e-6):
        return None
    return 2 * int(np.sum(n > thr))


@pytest.mark.parametrize("c", [1.3, 1.55, 1.8])
def test_perfect_lattice_chains_follow_the_closed_form(c):
    """The threshold is c x the row's mean bond force: on the perfect lattice the count per row is known
    exactly (it is 0 for c >= 2, so thresholds below 2 are the ones that see a wrong factor)."""
    s = gw.parse_scene(
        f'name = "chains"\nrows = {ROWS}\nruns = 1\n[angles]\nmin_deg = 50.0\nmax_deg = 50.0\n'
        f"[observables]\nchains = true\nchain_factor = {c}\n"
    )
    v = gw.simulate(s).variables()
    got, inner = v["chain_bonds"].data, v["chain_bonds_inner"].data
    checked = 0
    for r in range(ROWS):
        want = perfect_chain_count(r, c)
        if want is None:
            continue
        checked += 1
        assert got[r] == want, f"row {r}: {got[r]} chain bonds at c = {c}, closed form {want}"
        assert inner[r] == want  # no buttresses on the perfect lattice: every site is inner
    assert checked > ROWS // 2
    assert sum(perfect_chain_count(r, c) or 0 for r in range(ROWS)) > 100  # the case has chains to count


def skewed_angles(rng, rows, width, lo1, hi1, lo2, hi2):
    """theta1 and theta2 from different ranges, so that the left bond's capacity V cot theta1 and the right
    bond's V cot theta2 differ at every site (by a factor of 2 to 4 here)."""
    t1 = rng.uniform(math.radians(lo1), math.radians(hi1), (rows, width))
    t2 = rng.uniform(math.radians(lo2), math.radians(hi2), (rows, width))
    return t1, t2


@pytest.mark.parametrize("flip", [False, True])
def test_each_push_is_limited_by_its_own_bonds_capacity(flip):
    """SPEC section 3: R_i = max(0, Gx_i - V_i cot theta2_i) and L_i = max(0, -Gx_i - V_i cot theta1_i):
    a site rolls right when the x-load exceeds what its right-down bond can hold (cot theta2), left when
    it exceeds its left-down bond's (cot theta1). Checked on granwarp's solved rows against those equations
    with the angles given, and against the independent reference, on piles whose two bond angles come from
    different ranges (and mirrored), where exchanging the capacities changes which sites roll."""
    rng = np.random.default_rng(29 + flip)
    rows, H = 30, 240
    a, b = skewed_angles(rng, rows, 2 * H + 1, 20.0, 35.0, 50.0, 70.0)
    t1, t2 = (b, a) if flip else (a, b)
    ours = gw.solve_pile(t1, t2)
    ref = reference_pile(t1, t2)
    rolled_r = rolled_l = 0
    for r, (row, rr) in enumerate(zip(ours, ref)):
        a1, a2 = t1[r, row.k + H], t2[r, row.k + H]
        Gx = row.Ax + np.concatenate([[0.0], row.R[:-1]]) - np.concatenate([row.L[1:], [0.0]])
        tol = 1e-10 * row.V.max()
        want_R = np.maximum(0.0, Gx - row.V / np.tan(a2))
        want_L = np.maximum(0.0, -Gx - row.V / np.tan(a1))
        assert np.abs(row.R - want_R).max() < tol, f"row {r}: R against max(0, Gx - V cot theta2)"
        assert np.abs(row.L - want_L).max() < tol, f"row {r}: L against max(0, -Gx - V cot theta1)"
        rolled_r += int((row.R > tol).sum())
        rolled_l += int((row.L > tol).sum())
        assert np.array_equal(row.k, rr["k"]), f"row {r}: the pile's width differs from the reference"
        scale = rr["V"].max()
        for name in ("V", "Ax", "f1", "f2", "R", "L"):
            err = np.abs(getattr(row, name) - rr[name]).max() / scale
            assert err < 1e-9, f"row {r} {name}: relative difference {err:.2e} from the reference"
    # many sites roll towards the steep bond's side (right unflipped, left flipped): with both cases each
    # capacity decides the rolling of dozens of sites
    assert max(rolled_r, rolled_l) > 40 and min(rolled_r, rolled_l) >= 1, (rolled_r, rolled_l)
    assert (rolled_l > rolled_r) == flip


def perfect_pile_stress(rows: int, depth: int, n: int, theta: float):
    """Closed-form stress windows of the perfect pile (SPEC sections 5 and 6) at a 1-based depth: site j of
    row r = depth - 1 sits at x = j - r/2 with f1 = (r-j+1) W/(2 sin), f2 = (j+1) W/(2 sin), so it adds
    sigma_xx = (r+2) cos^2/(2 sin), sigma_yy = (r+2) sin/2, sigma_xy = -x cos (y up) to the window
    of n sites that holds x in [(w - 1/2) n, (w + 1/2) n), each divided by n. Returns {x of window: sums}."""
    r = depth - 1
    c, s = math.cos(theta), math.sin(theta)
    out = {}
    for j in range(r + 1):
        x = j - r / 2
        w = math.floor(x / n + 0.5)
        acc = out.setdefault(w * n, np.zeros(3))
        acc += np.array([(r + 2) * c * c / (2 * s), (r + 2) * s / 2, -x * c]) / n
    return out


@pytest.mark.parametrize("n", [4, 5])
def test_perfect_pile_stress_windows_follow_the_closed_form(n):
    """Which sites a stress window holds (x in [(w - 1/2) n, (w + 1/2) n)) and what each site adds:
    on the perfect lattice every bond force is known, so each window's sigma is a closed-form sum."""
    rows, deg = 40, 50.0
    s = gw.parse_scene(
        f'name = "win"\nrows = {rows}\nruns = 1\n[angles]\nmin_deg = {deg}\nmax_deg = {deg}\n'
        f"[observables]\nstress = true\nwindow = {n}\ndepths = [17, {rows}]\n"
    )
    res = gw.simulate(s)
    v, x = res.variables(), res.stats("stress").x
    for d, depth in enumerate((17, rows)):
        want = perfect_pile_stress(rows, depth, n, math.radians(deg))
        for i, name in enumerate(("sigma_xx", "sigma_yy", "sigma_xy")):
            expect = np.array([want.get(xw, np.zeros(3))[i] for xw in x])
            np.testing.assert_allclose(v[name].data[d], expect, rtol=1e-12, atol=1e-12, err_msg=f"{name} {depth}")
        assert set(want) <= set(x)


def test_perfect_layer_stress_is_the_weight_above_in_every_window():
    """A perfect layer at theta carries V = d W at depth d (1-based) on every site, split evenly between its
    two bonds (f = V / (2 sin)), so every window, the one at x = 0 that wraps around the period included,
    holds sigma_yy = d sin(theta), sigma_xx = d cos^2(theta) / sin(theta) and sigma_xy = 0."""
    deg, width, n = 55.0, 18, 6
    s = gw.parse_scene(
        f'name = "lay"\ngeometry = "layer"\nrows = 30\nruns = 1\n[angles]\nmin_deg = {deg}\nmax_deg = {deg}\n'
        f"[layer]\nwidth = {width}\n[observables]\nstress = true\nwindow = {n}\ndepths = [7, 30]\n"
    )
    res = gw.simulate(s)
    v = res.variables()
    np.testing.assert_array_equal(res.stats("stress").x, np.arange(0, width, n))
    c, sn = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    for d, depth in enumerate((7, 30)):
        np.testing.assert_allclose(v["sigma_yy"].data[d], depth * sn, rtol=1e-12)
        np.testing.assert_allclose(v["sigma_xx"].data[d], depth * c * c / sn, rtol=1e-12)
        np.testing.assert_allclose(v["sigma_xy"].data[d], 0.0, atol=1e-12 * depth)
