"""Physics of a single pile through solve_pile: balance, no tension, agreement with an independent
reference, closed forms, symmetry and scale invariance (SPEC sections 3 and 6)."""

import math

import numpy as np
import pytest

import granwarp as gw

from conftest import random_angles
from reference import reference_pile

FIELDS = ("V", "Ax", "f1", "f2", "R", "L")


def assert_matches_reference(ours, ref, fields=FIELDS):
    """Rows of solve_pile equal tests/reference.py's, site for site, to 1e-9 of each row's largest V."""
    for r, (a, b) in enumerate(zip(ours, ref)):
        assert np.array_equal(a.k, b["k"]), f"row {r}: sites differ"
        scale = b["V"].max()
        for name in fields:
            err = np.abs(getattr(a, name) - b[name]).max() / scale
            assert err < 1e-9, f"row {r} {name}: relative difference {err:.2e}"


def assert_perfect_lattice(rows, theta):
    """SPEC section 6's perfect lattice at angle theta: no buttresses, f1, f2 and V in closed form."""
    s = math.sin(theta)
    for r, row in enumerate(rows):
        j = np.arange(r + 1)
        assert np.array_equal(row.k, 2 * j - r), "the perfect lattice grows no buttresses"
        np.testing.assert_allclose(row.f2, (j + 1) / (2 * s), rtol=1e-12)
        np.testing.assert_allclose(row.f1, (r - j + 1) / (2 * s), rtol=1e-12)
        np.testing.assert_allclose(row.V, (r + 2) / 2, rtol=1e-12)


def site_geometry(rows, theta1, theta2):
    H = theta1.shape[1] // 2
    for r, row in enumerate(rows):
        t1 = theta1[r, row.k + H]
        t2 = theta2[r, row.k + H]
        yield r, row, t1, t2


def received_x(row):
    """Gx_i = Ax_i + R_{i-1} - L_{i+1}, missing neighbours contributing 0."""
    Rl = np.concatenate([[0.0], row.R[:-1]])
    Lr = np.concatenate([row.L[1:], [0.0]])
    return row.Ax + Rl - Lr


@pytest.mark.parametrize("lo,hi", [(np.pi / 6, np.pi / 3), (0.01 * np.pi / 3, 1.49 * np.pi / 3), (0.2, 0.4)])
def test_agrees_with_independent_reference(rng, lo, hi):
    for _ in range(3):
        t1, t2 = random_angles(rng, 20, 400, lo, hi)
        ours = gw.solve_pile(t1, t2)
        ref = reference_pile(t1, t2)
        assert_matches_reference(ours, ref)


def test_linear_model_agrees_with_reference_and_pulls(rng):
    t1, t2 = random_angles(rng, 30, 40)
    ours = gw.solve_pile(t1, t2, rollover=False)
    ref = reference_pile(t1, t2, rollover=False)
    for a, b in zip(ours, ref):
        for name in ("V", "Ax", "f1", "f2"):
            np.testing.assert_allclose(getattr(a, name), b[name], rtol=0, atol=1e-9 * b["V"].max())
    # without rollover the pile does not grow buttresses and some bonds pull
    assert [len(r.k) for r in ours] == list(range(1, 31))
    assert min(min(r.f1.min(), r.f2.min()) for r in ours) < 0


def test_every_site_balances_and_no_bond_pulls(rng):
    t1, t2 = random_angles(rng, 60, 150)
    rows = gw.solve_pile(t1, t2)
    for r, row, a1, a2 in site_geometry(rows, t1, t2):
        vmax = row.V.max()
        Gx = received_x(row)
        # forces on the grain: its load, the pushes it receives and the reactions to its own pushes
        # are carried by its two bonds
        bond_x = -row.f1 * np.cos(a1) + row.f2 * np.cos(a2)
        bond_y = -(row.f1 * np.sin(a1) + row.f2 * np.sin(a2))
        np.testing.assert_allclose(bond_x, Gx - row.R + row.L, rtol=0, atol=1e-12 * vmax)
        np.testing.assert_allclose(bond_y, -row.V, rtol=0, atol=1e-12 * vmax)
        # the rollover equations hold at the fixpoint
        zero = np.zeros_like(Gx)
        cot1, cot2 = 1 / np.tan(a1), 1 / np.tan(a2)
        R_eq = np.maximum(zero, Gx - row.V * cot2)
        L_eq = np.maximum(zero, -Gx - row.V * cot1)
        R_eq[-1] = L_eq[0] = 0.0  # ends push outward only below tolerance (else a buttress grows)
        np.testing.assert_allclose(row.R, R_eq, rtol=0, atol=1e-12 * vmax)
        np.testing.assert_allclose(row.L, L_eq, rtol=0, atol=1e-12 * vmax)
        assert not np.any((row.R > 0) & (row.L > 0)), f"row {r}: a site rolls both ways"
        assert min(row.f1.min(), row.f2.min()) >= -1e-12 * vmax, f"row {r}: a bond pulls"
        assert np.all(row.V >= 1.0 - 1e-12 * vmax)


def test_floor_carries_the_whole_weight(rng):
    t1, t2 = random_angles(rng, 80, 200)
    for W in (1.0, 2.5):
        rows = gw.solve_pile(t1, t2, weight=W)
        N = sum(len(r.k) for r in rows)
        r, bottom, a1, a2 = list(site_geometry(rows, t1, t2))[-1]
        Fx = (-bottom.f1 * np.cos(a1) + bottom.f2 * np.cos(a2)).sum()
        Fy = (-(bottom.f1 * np.sin(a1) + bottom.f2 * np.sin(a2))).sum()
        assert abs(Fx) < 1e-12 * N * W
        assert abs(Fy + N * W) < 1e-12 * N * W
        assert N > 80 * 81 // 2  # buttresses grew


@pytest.mark.parametrize("theta", [math.pi / 3, math.pi / 4])
def test_perfect_lattice_closed_form(theta):
    M = 120
    t = np.full((M, 2 * M + 1), theta)
    rows = gw.solve_pile(t, t)
    assert_perfect_lattice(rows, theta)
    for row in rows:
        assert not row.R.any() and not row.L.any()


def test_mirror_image_gives_mirrored_forces(rng):
    t1, t2 = random_angles(rng, 50, 120)
    a = gw.solve_pile(t1, t2)
    # mirror x -> -x: the left bond of site k becomes the right bond of site -k
    b = gw.solve_pile(t2[:, ::-1], t1[:, ::-1])
    for ra, rb in zip(a, b):
        assert np.array_equal(rb.k, -ra.k[::-1])
        scale = ra.V.max()
        for same, other, sign in (("V", "V", 1), ("Ax", "Ax", -1), ("f1", "f2", 1), ("R", "L", 1)):
            np.testing.assert_allclose(getattr(rb, same), sign * getattr(ra, other)[::-1], rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("W", [1e-6, 1e6])
def test_forces_scale_with_weight(rng, W):
    t1, t2 = random_angles(rng, 40, 100)
    a = gw.solve_pile(t1, t2)
    b = gw.solve_pile(t1, t2, weight=W)
    for ra, rb in zip(a, b):
        assert np.array_equal(ra.k, rb.k)
        for name in FIELDS:
            np.testing.assert_allclose(getattr(rb, name) / W, getattr(ra, name), rtol=0, atol=1e-12 * ra.V.max())


def test_float32_matches_float64_to_single_precision(rng):
    t1, t2 = random_angles(rng, 40, 100)
    a = gw.solve_pile(t1, t2)
    b = gw.solve_pile(t1, t2, precision="float32")
    for ra, rb in zip(a, b):
        assert np.array_equal(ra.k, rb.k)
        for name in ("V", "f1", "f2"):
            err = np.abs(getattr(rb, name) - getattr(ra, name)).max() / ra.V.max()
            assert err < 2e-5, f"{name}: float32 off by {err:.2e}"
