"""The random field (SPEC section 2): a pure function of (seed, pile, r, k), the same on host and device,
and a pile that is the same whatever batch or subset it runs in."""

import math

import numpy as np
import pytest

import granwarp as gw
from granwarp.core.random_field import site_key_numpy, site_uniform_numpy
from granwarp.model import angles_numpy, pile_field

SCENE = """
name = "small"
rows = 40
runs = 12
seed = 99
"""


def test_uniforms_are_uniform_and_independent():
    r, k = np.meshgrid(np.arange(200), np.arange(-200, 201), indexing="ij")
    key = site_key_numpy(7, 3, r, k)
    u1, u2 = site_uniform_numpy(key, 0), site_uniform_numpy(key, 1)
    n = u1.size
    for u in (u1, u2):
        assert u.min() >= 0 and u.max() < 1
        # Kolmogorov-Smirnov against U(0, 1): the 0.1% critical value is 1.95 / sqrt(n)
        x = np.sort(u.ravel())
        d = np.max(np.abs(x - np.arange(1, n + 1) / n))
        assert d < 1.95 / math.sqrt(n)
    # streams and neighbouring sites are uncorrelated (|rho| < 4 / sqrt(n), about 4 sigma)
    assert abs(np.corrcoef(u1.ravel(), u2.ravel())[0, 1]) < 4 / math.sqrt(n)
    assert abs(np.corrcoef(u1[:, :-1].ravel(), u1[:, 1:].ravel())[0, 1]) < 4 / math.sqrt(n)
    assert abs(np.corrcoef(u1[:-1].ravel(), u1[1:].ravel())[0, 1]) < 4 / math.sqrt(n)


def test_field_depends_on_every_part_of_the_key():
    base = angles_numpy(1, 2, 3, 4, 0.5, 1.0)[0]
    for args in [(2, 2, 3, 4), (1, 3, 3, 4), (1, 2, 4, 4), (1, 2, 3, 6), (1, 2, 3, -4)]:
        assert angles_numpy(*args, 0.5, 1.0)[0] != base


def test_simulated_pile_is_the_host_field_solved():
    """The kernel's hash and the host twin draw the same angles: simulate's pile 5 equals solve_pile
    on the field built on the host."""
    scene = gw.parse_scene(SCENE)
    res = gw.simulate(scene, piles=[5], networks=1)
    t1, t2 = pile_field(scene.seed, 5, scene.rows, 3 * scene.rows, scene.theta_min, scene.theta_max)
    rows = gw.solve_pile(t1, t2)
    for a, b in zip(res.networks[5], rows):
        assert np.array_equal(a.k, b.k)
        for name in ("V", "Ax", "f1", "f2", "R", "L"):
            assert np.array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.parametrize("batch", [1, 5, 12])
def test_pile_does_not_depend_on_batch_or_subset(batch):
    scene = gw.parse_scene(SCENE + f"\n[run]\nbatch = {batch}\n")
    alone = gw.simulate(gw.parse_scene(SCENE), piles=[7], networks=1).networks[7]
    together = gw.simulate(scene, piles=[11, 7, 0, 3], networks=[7]).networks[7]
    for a, b in zip(alone, together):
        for name in ("k", "V", "f1", "f2", "R", "L"):
            assert np.array_equal(getattr(a, name), getattr(b, name))


def test_different_piles_differ():
    res = gw.simulate(gw.parse_scene(SCENE), piles=[0, 1], networks=2)
    assert not np.array_equal(res.networks[0][-1].V[:10], res.networks[1][-1].V[:10])
