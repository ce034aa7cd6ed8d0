"""Ensemble observables: merging, symmetry, the SPEC's reference lambda, and the layer geometry."""

import math

import numpy as np
import pytest

import granwarp as gw

from conftest import assert_same_summary


def scene(text):
    return gw.parse_scene('name = "t"\n' + text)


def test_batches_merge_to_the_joint_run():
    s = scene(
        "rows = 60\nruns = 10\nseed = 4\n[observables]\nstress = true\nwindow = 5\n"
        "force_distribution = true\ndepths = [30, 60]\nchains = true\n"
    )
    joint = gw.simulate(s)
    a = gw.simulate(s, piles=range(0, 4))
    b = gw.simulate(s, piles=range(4, 10))
    merged = a.merge(b)
    assert_same_summary(merged, joint)


def test_reference_pile_lambda():
    """SPEC section 7: a 300-row reference run gave lambda = 0.57 (alpha = 29.7 deg)."""
    res = gw.simulate("pile-300")
    lam, se = res.stats("widths").lambda_
    assert abs(lam - 0.57) < max(4 * se, 0.01)
    # the SPEC quotes alpha to 0.1 deg: within 4 standard errors plus that rounding
    assert abs(res.alpha_deg - 29.7) < 4 * res.stats("widths").alpha_deg[1] + 0.05
    assert 0 < se < 0.01


@pytest.mark.parametrize("deg", [40.0, 52.0, 60.0])
def test_perfect_lattice_rests_at_its_bond_angle(deg):
    """On the perfect lattice no grain rolls and no buttress grows: w(r) = r + 1, so lambda = 1 and
    tan(alpha) = lambda tan(theta) gives alpha = theta, the slope of the lattice's own bonds (rows
    tan(theta)/2 apart, sites 1/2 apart: SPEC section 1)."""
    res = gw.simulate(scene(f"rows = 70\nruns = 1\n[angles]\nmin_deg = {deg}\nmax_deg = {deg}\n"))
    v = res.variables()
    np.testing.assert_array_equal(v["width_mean"].data, np.arange(1, 71))
    assert float(v["lambda"].data) == 1.0
    assert res.alpha_deg == pytest.approx(deg, rel=1e-14)


def test_ensemble_means_are_mirror_symmetric():
    """The field is not mirror symmetric pile by pile, but the ensemble is: f_x(-x) = -f_x(x) and
    f_y(-x) = f_y(x) within errors (z-scores of the pairs: mean square near 1, none beyond 5)."""
    res = gw.simulate(scene("rows = 100\nruns = 96\nseed = 8\n"))
    v = res.variables()
    x = v["floor_fx"].data * 0 + res.stats("floor").x
    for name, sign in (("floor_fx", -1), ("floor_fy", 1)):
        m, se = v[name].data, v[name + "_se"].data
        pairs = [(i, int(np.flatnonzero(x == -xi)[0])) for i, xi in enumerate(x) if xi > 0 and (-xi in x)]
        z = np.array([(m[i] - sign * m[j]) / math.hypot(se[i], se[j]) for i, j in pairs if se[i] > 0 and se[j] > 0])
        assert len(z) > 50
        assert np.mean(z**2) < 2.0, name
        assert np.max(np.abs(z)) < 5.0, name


def test_floor_profile_sums_to_weight():
    res = gw.simulate(scene("rows = 80\nruns = 8\nseed = 2\n"))
    v = res.variables()
    N_mean = res.sites / res.n_piles
    assert abs(v["floor_fy"].data.sum() - N_mean) < 1e-9 * N_mean
    assert abs(v["floor_fx"].data.sum()) < 1e-9 * N_mean
    assert v["floor_balance_max"].data < 1e-13


def test_layer_with_top_load_balances():
    s = scene(
        'geometry = "layer"\nrows = 50\nruns = 4\n[layer]\nwidth = 16\nload = "point"\n'
        "load_value = 100.0\nload_site = 3\n"
    )
    res = gw.simulate(s)
    v = res.variables()
    assert res.sites == 4 * 50 * 16
    np.testing.assert_allclose(v["floor_fy"].data.sum(), 50 * 16 + 100.0, rtol=1e-12)
    assert abs(v["floor_fx"].data.sum()) < 1e-10
    assert v["floor_occupancy"].data.min() == 1.0


def test_uniform_top_load_without_weight_spreads_evenly_on_perfect_layer():
    s = scene(
        'geometry = "layer"\nrows = 30\nruns = 1\n[angles]\nmin_deg = 45.0\nmax_deg = 45.0\n'
        '[layer]\nwidth = 8\nload = "uniform"\nload_value = 2.0\n[effects]\nweight = false\n'
    )
    v = gw.simulate(s).variables()
    np.testing.assert_allclose(v["floor_fy"].data, 2.0, rtol=1e-12)
    np.testing.assert_allclose(v["floor_fx"].data, 0.0, atol=1e-12)


def test_rolling_and_iterations_are_recorded():
    res = gw.simulate(scene("rows = 100\nruns = 4\n"))
    d = res.stats("diagnostics")
    frac = d.rolled / d.sites
    assert frac[0] == 0.0 and 0.1 < frac[50:].mean() < 0.5
    assert d.iters_max.max() >= 1 and d.residual_max <= 1e-12
    lin = gw.simulate(scene("rows = 100\nruns = 4\n[effects]\nrollover = false\n"))
    assert lin.stats("diagnostics").rolled.sum() == 0 and lin.stats("widths").lambda_[0] == 1.0


def test_float32_run_stays_close_to_float64():
    s = scene("rows = 100\nruns = 4\n")
    a = gw.simulate(s)
    b = gw.simulate(s, precision="float32")
    assert b.scene.solver_tolerance == 1e-5
    assert abs(a.lambda_ - b.lambda_) < 0.01
    assert b.stats("floor").balance_max < 1e-5


def test_periodic_layer_stress_windows_wrap():
    """A perfect layer (every angle 45 deg) is the same at every x: its stress is flat across every
    window, and the windows tile the period, W / window of them, none split at x = 0 and x = W."""
    text = (
        'geometry = "layer"\nrows = 24\nruns = 2\n[angles]\nmin_deg = 45.0\nmax_deg = 45.0\n'
        "[layer]\nwidth = 16\n[observables]\nstress = true\nwindow = 4\ndepths = [12, 24]\n"
    )
    res = gw.simulate(scene(text))
    np.testing.assert_array_equal(res.stats("stress").x, [0.0, 4.0, 8.0, 12.0])
    v = res.variables()
    for name in ("sigma_xx", "sigma_yy"):
        m = v[name].data
        assert m.shape == (2, 4)
        np.testing.assert_allclose(m, m[:, :1] * np.ones((1, 4)), rtol=1e-12, err_msg=name)
    # the weight of the rows above, spread over the period: sigma_yy grows with depth
    assert v["sigma_yy"].data[1, 0] > v["sigma_yy"].data[0, 0] > 0


def test_layer_width_must_be_a_multiple_of_the_window():
    text = 'geometry = "layer"\nrows = 10\n[layer]\nwidth = 18\n[observables]\nstress = true\nwindow = 4\n'
    with pytest.raises(gw.SceneError, match=r"observables\.window.*layer\.width \(18\)"):
        scene(text)


def test_memory_check_closes_proc_meminfo():
    import gc
    import warnings

    from granwarp.engine.ensemble import memory_available

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        memory_available("cpu")
        gc.collect()
    assert [w for w in caught if issubclass(w.category, ResourceWarning)] == []
