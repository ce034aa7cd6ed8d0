"""The fabric tensor (observables/fabric.py): exact on the perfect lattice, F_xx + F_yy = 1, and the
kernel's per-row sums equal to those recomputed site by site from the stored network."""

import math

import numpy as np
import pytest

import granwarp as gw
from granwarp.model import angles_numpy
from granwarp.scene import scene_to_toml

from conftest import assert_same_summary


def scene(extra="", runs=4, rows=80, obs="fabric = true\n"):
    return gw.parse_scene(f'name = "fab"\nrows = {rows}\nruns = {runs}\nseed = 11\n{extra}[observables]\n{obs}')


@pytest.mark.parametrize("deg", [40.0, 45.0, 52.0])
def test_perfect_lattice_fabric_is_the_bond_directions(deg):
    v = gw.simulate(scene(f"[angles]\nmin_deg = {deg}\nmax_deg = {deg}\n", runs=1)).variables()
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    carry = v["carrying_fraction"].data
    assert np.all((carry > 0) & (carry <= 1))
    np.testing.assert_allclose(v["fabric_xx"].data, c * c, rtol=1e-13)
    np.testing.assert_allclose(v["fabric_yy"].data, s * s, rtol=1e-13)


def test_fabric_is_a_unit_trace_tensor_and_the_rollover_unloads_bonds():
    v = gw.simulate(scene()).variables()
    np.testing.assert_allclose(v["fabric_xx"].data + v["fabric_yy"].data, 1.0, atol=1e-14)
    assert np.all(np.abs(v["fabric_xy"].data) <= 0.5)
    carry = v["carrying_fraction"].data
    # the top grain's two bonds both carry; below, the rollover leaves some bonds without load
    assert carry[0] == 1.0 and 0.5 < carry[-20:].mean() < 1.0
    assert np.all(np.isfinite(v["fabric_anisotropy_se"].data[1:]))


def test_fabric_row_sums_are_the_network_recomputed_site_by_site():
    s = scene(runs=1, rows=60)
    res = gw.simulate(s, networks=1)
    rows = res.networks[0]
    p = s.params()
    count = np.zeros(len(rows))
    xx = np.zeros(len(rows))
    xy = np.zeros(len(rows))
    for r, row in enumerate(rows):
        t1, t2 = angles_numpy(s.seed, 0, r, row.k, p.theta_min, p.theta_max)
        tolv = p.tolerance * row.V.max()
        on1, on2 = row.f1 > tolv, row.f2 > tolv
        count[r] = on1.sum() + on2.sum()
        xx[r] = (np.cos(t1[on1]) ** 2).sum() + (np.cos(t2[on2]) ** 2).sum()
        # n1 = (-cos t1, -sin t1) and n2 = (cos t2, -sin t2): n_x n_y is +cos sin for the left bond, - for the right
        xy[r] = (np.cos(t1[on1]) * np.sin(t1[on1])).sum() - (np.cos(t2[on2]) * np.sin(t2[on2])).sum()
    v = res.variables()
    np.testing.assert_allclose(
        v["carrying_fraction"].data, count / (2 * np.array([len(r.k) for r in rows])), rtol=1e-15
    )
    np.testing.assert_allclose(v["fabric_xx"].data, xx / count, rtol=1e-12)
    np.testing.assert_allclose(v["fabric_xy"].data, xy / count, rtol=1e-12, atol=1e-15)
    assert np.abs(xy / count).max() > 0.02  # rows where the two bonds' terms do not cancel


def test_fabric_is_off_by_default_and_validated():
    assert "fabric_xx" not in gw.simulate(scene(obs="", runs=1, rows=20)).variables()
    with pytest.raises(gw.SceneError, match=r"observables.fabric: must be true or false, got 1"):
        scene(obs="fabric = 1\n")
    s = scene()
    assert gw.parse_scene(scene_to_toml(s)).option("fabric") is True


def test_fabric_summary_does_not_depend_on_batches_or_workers():
    a = gw.simulate(scene(runs=6, rows=50).with_overrides(batch=1), workers=1)
    b = gw.simulate(scene(runs=6, rows=50).with_overrides(batch=4), workers=2)
    assert_same_summary(a, b)
