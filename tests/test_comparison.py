"""Comparison models (SPEC section 6): the q-model in the same engine, and the FPA wedge in closed form."""

import math

import numpy as np
import pytest

import granwarp as gw
import granwarp.observables
from granwarp.workflows.fpa import fit_bcc, fit_osl, wedge_for_lattice, wedge_mc, wedge_stress

Q_LAYER = """name = "q"
model = "q"
geometry = "layer"
rows = 1000
runs = 200
seed = 7
[layer]
width = 32
[observables]
force_distribution = true
depths = [30, 100, 300, 1000]
"""


def ks_to_mean_field(forces, d):
    """Kolmogorov-Smirnov distance of the histogram of v = w/<w> at depth index d to 4 v exp(-2 v),
    on the fine bins' edges."""
    edge = forces.fine_edges_f()[d][1:-1]
    cdf = forces.counts_below(edge)[d] / forces.total()[d]
    return np.abs(cdf - (1 - (1 + 2 * edge) * np.exp(-2 * edge))).max(), int(forces.total()[d])


@pytest.fixture(scope="module")
def q_layer():
    return gw.simulate(gw.parse_scene(Q_LAYER))


def test_q_model_deep_layer_tends_to_mean_field(q_layer):
    """At depth 1000 in a layer 32 wide (200 layers, 6400 sites) P(v) is within KS distance 0.025 of
    4 v exp(-2 v) (the 1% critical value for 6400 independent samples is 0.020; the few-percent
    anticorrelation of neighbours at this depth loosens it), and it gets closer with depth."""
    ks = [ks_to_mean_field(q_layer.stats("forces"), d)[0] for d in range(4)]
    assert ks[-1] < 0.025
    assert ks[0] > ks[1] > ks[2] > ks[-1]
    # the mean field's first moments: <v> = 1, var(v) = 1/2 (approached from below)
    mean, _ = q_layer.stats("forces").mean_v()
    m = q_layer.stats("forces").sums.mean()[-1]
    var = m[2] / m[0] / mean[-1] ** 2 - 1
    assert 0.44 < var < 0.52


def test_q_model_adjacent_loads_decorrelate_with_depth(q_layer):
    """Neighbours share an ancestor; in the deep (mean-field) state their covariance vanishes. From a
    uniform top it decays slowly (about r^-0.4): -0.25 at depth 30, a few percent at 1000."""
    corr, se = q_layer.stats("forces").correlation()
    assert np.all(np.diff(np.abs(corr)) < 0)
    assert abs(corr[-1]) < 0.06 and abs(corr[0]) > 0.15


def test_q_model_balances_the_weight_exactly(q_layer):
    assert q_layer.stats("floor").balance_max < 1e-13
    v = q_layer.variables()
    np.testing.assert_allclose(v["floor_fx"].data, 0.0)
    pile = gw.simulate(gw.parse_scene('name = "qp"\nmodel = "q"\nrows = 200\nruns = 4\n'))
    assert pile.lambda_ == 1.0  # no rollover: no buttresses
    assert pile.stats("floor").balance_max < 1e-13


def test_q_model_has_no_arching_peak_and_vector_model_has():
    q = gw.simulate(
        gw.parse_scene(
            Q_LAYER.replace("rows = 1000", "rows = 300").replace("depths = [30, 100, 300, 1000]", "depths = [300]")
        )
    )
    vec = gw.simulate(
        gw.parse_scene(
            Q_LAYER.replace('model = "q"', 'model = "vector"')
            .replace("rows = 1000", "rows = 300")
            .replace("depths = [30, 100, 300, 1000]", "depths = [300]")
        )
    )
    # grains that carry only their own weight (V = W): none in the q-model, a finite weight in the vector model
    assert q.variables()["arching_weight"].data[0] == 0.0
    arch, arch_se = vec.variables()["arching_weight"].data[0], vec.variables()["arching_weight_se"].data[0]
    assert arch > 5 * arch_se > 0
    # in the smallest logarithmic bins the q-model follows 4 f exp(-2 f) -> 0, the vector model stays above it
    f = q.variables()["pf_log"].data[0][:4] * 0 + np.sqrt(
        gw.observables.ForceStats.LOG_EDGES[1:5] * gw.observables.ForceStats.LOG_EDGES[:4]
    )
    mf = 4 * f * np.exp(-2 * f)
    pq, pq_se = q.variables()["pf_log"].data[0][:4], q.variables()["pf_log_se"].data[0][:4]
    pv = vec.variables()["pf_log"].data[0][:4]
    assert np.all(np.abs(pq - mf) < 4 * pq_se + 0.1 * mf)
    assert pv.sum() > 1.3 * mf.sum()
    # P(f < 0.1): the vector model's arching plateau above the q-model's on the same lattice, by many errors
    vq = q.variables()
    vv = vec.variables()
    p_v, p_v_se = vv["pf_linear"].data[0][0], vv["pf_linear_se"].data[0][0]
    p_q, p_q_se = vq["pf_linear"].data[0][0], vq["pf_linear_se"].data[0][0]
    assert p_v - p_q > 5 * np.hypot(p_v_se, p_q_se)


def test_q_model_rejects_stress():
    with pytest.raises(gw.SceneError, match="observables.stress: the q-model is scalar"):
        gw.parse_scene('name = "q"\nmodel = "q"\nrows = 10\n[observables]\nstress = true\n')


# ---- FPA ----------------------------------------------------------------------------------------

PHI = math.radians(29.7)


def test_fpa_force_balance_by_finite_differences():
    x = np.linspace(-150, 150, 601)
    z, dz, dx = 100.0, 1e-3, x[1] - x[0]
    szz, sxx, sxz = wedge_stress(x, z, PHI)
    szz_p, sxx_p, sxz_p = wedge_stress(x, z + dz, PHI)
    szz_m, sxx_m, sxz_m = wedge_stress(x, z - dz, PHI)
    inside = np.abs(x) < z / math.tan(PHI) - 2 * dx
    kz = (1 - math.sin(PHI)) / math.cos(PHI) * z
    smooth = inside & (np.abs(np.abs(x) - kz) > 2 * dx) & (np.abs(x) > 2 * dx)
    div_x = np.gradient(sxx, dx) + (sxz_p - sxz_m) / (2 * dz)
    div_z = np.gradient(sxz, dx) + (szz_p - szz_m) / (2 * dz)
    np.testing.assert_allclose(div_x[smooth], 0.0, atol=1e-8)
    np.testing.assert_allclose(div_z[smooth], 1.0, atol=1e-8)  # rho g = 1


def test_fpa_integral_surface_continuity_and_mc():
    z = 80.0
    t, s = math.tan(PHI), math.sin(PHI)
    R = z / t
    x = np.linspace(-R, R, 200_001)
    szz, sxx, sxz = wedge_stress(x, z, PHI)
    assert np.trapezoid(szz, x) == pytest.approx(z * z / t, rel=1e-8)
    # traction-free free surface: every component vanishes at |x| = z / tan(phi)
    edge = wedge_stress(np.array([-R, R]), z, PHI)
    for comp in edge:
        np.testing.assert_allclose(comp, 0.0, atol=1e-12)
    # continuity at |x| = k z
    kz = (1 - s) / math.cos(PHI) * z
    for comp in wedge_stress(np.array([kz - 1e-9, kz + 1e-9, -kz + 1e-9, -kz - 1e-9]), z, PHI):
        assert abs(comp[0] - comp[1]) < 1e-6 and abs(comp[2] - comp[3]) < 1e-6
    # MC = sin^2(phi) in the whole outer region; below it inside, [t|x| / ((1-s)z + t s |x|)]^2
    outer = np.linspace(kz + 0.1, R - 0.1, 50)
    np.testing.assert_allclose(wedge_mc(outer, z, PHI), s * s, rtol=1e-12)
    inner = np.linspace(0, kz - 0.1, 50)
    np.testing.assert_allclose(wedge_mc(inner, z, PHI), (t * inner / ((1 - s) * z + t * s * inner)) ** 2, rtol=1e-12)
    assert np.all(wedge_mc(inner, z, PHI) <= s * s + 1e-12)


def test_fpa_scaled_to_a_lattice_carries_its_weight():
    x = np.linspace(-400, 400, 4001)
    syy, sxx, sxy = wedge_for_lattice(x, 300, math.pi / 4, PHI, integral_yy=12345.0)
    assert np.trapezoid(syy, x) == pytest.approx(12345.0, rel=1e-6)
    assert np.all(sxy[x > 1] <= 0)  # y up: sigma_xy < 0 on the right half


def test_closure_fits_recover_their_constants_and_report_misfit():
    rng = np.random.default_rng(3)
    syy = rng.uniform(10, 20, 100)
    sxy = rng.uniform(-5, 5, 100)
    bcc = fit_bcc(0.7 * syy, syy)
    assert bcc.constants["c0_squared"] == pytest.approx(0.7) and bcc.rms_residual < 1e-12
    osl = fit_osl(0.6 * syy + 0.9 * np.abs(sxy), syy, sxy)
    assert osl.constants["k1"] == pytest.approx(0.6) and osl.constants["k2"] == pytest.approx(0.9)
    # a profile that is not of the closure's form leaves a residual
    bad = fit_bcc(syy + 0.05 * syy**2, syy)
    assert bad.rms_residual > 0.01


def test_compare_command_writes_three_models_in_one_file(tmp_path):
    import xarray as xr
    from typer.testing import CliRunner

    from granwarp.cli.main import app

    r = CliRunner().invoke(app, ["compare", "--rows", "120", "--runs", "8", "--out", str(tmp_path), "-q"])
    assert r.exit_code == 0, r.output
    raw = xr.open_dataset(tmp_path / "compare-quick-compare.h5", engine="h5netcdf")
    # in the file, `model` is an index and `model_name` its label (CF's text); open_result indexes by the names
    assert list(raw["model"].values) == [0, 1] and list(raw["model_name"].values) == ["vector", "q"]
    assert raw["pf_linear"].encoding["coordinates"] == "model_name" and "model_name" in raw.coords
    raw.close()
    ds = gw.open_result(tmp_path / "compare-quick-compare.h5")
    for name in (
        "sigma_yy",
        "mc_ratio",
        "pf_linear",
        "floor_fy",
        "fpa_sigma_yy",
        "fpa_mc_ratio",
        "bcc_c0_squared",
        "osl_k1",
        "osl_k2",
        "bcc_rms_residual",
        "principal_angle_deg",
    ):
        assert name in ds, name
    assert not [n for n in ds.variables if n.startswith("q_")]
    # what both models have lies along `model`; the q-model's floor on the x of both piles
    assert list(ds["model"].values) == ["vector", "q"] and ds["pf_linear"].dims == ("model", "depth", "f_linear")
    assert ds["floor_fy"].dims == ("model", "x") and ds["fpa_sigma_yy"].dims == ("window",)
    assert ds["sigma_yy"].dims == ("depth", "window")
    # x is both piles' bottom rows: a pile has NaN only where it has no site at all
    for m in ("vector", "q"):
        present = np.isfinite(ds["floor_fy"].sel(model=m).values)
        np.testing.assert_array_equal(present, np.isfinite(ds["floor_occupancy"].sel(model=m).values))
        assert present.sum() > 0
    assert np.isfinite(ds["floor_fy"].values).any(axis=0).all()
    # the FPA profile carries the lattice pile's weight (its exact integral does; sampled at the window
    # centres, the wedge's corners make a few percent), and saturates MC outside its inner region
    assert float(ds["fpa_sigma_yy"].sum()) == pytest.approx(float(ds["sigma_yy"][-1].sum()), rel=0.05)
    s2 = math.sin(math.radians(float(ds.attrs["fpa_phi_deg"]))) ** 2
    mc = ds["fpa_mc_ratio"].values
    assert np.nanmax(mc) == pytest.approx(s2, rel=1e-9)
    # the q-model balances the same weight on a pile without buttresses
    assert float(ds["floor_balance_max"].sel(model="q")) < 1e-13
    for f in ("compare_stress.png", "compare_mc.png", "compare_pf.png"):
        assert (tmp_path / "compare-quick-compare-report" / f).exists()
