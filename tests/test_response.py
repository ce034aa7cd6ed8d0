"""The response to a point force (granwarp/observables/response.py, granwarp/workflows/response.py):
exact cases, linearity, the q-model's random walk, balance, agreement between strategies, bad input,
and the command."""

import math

import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp import simulate_response
from granwarp.cli.main import app
from granwarp.core.errors import GranwarpError, SceneError


def layer_scene(
    extra="",
    model="vector",
    width=64,
    rows=24,
    runs=4,
    depths="[5, 11, 24]",
    forces="[0.5, 2.0]",
    x=32.0,
    angle=0.0,
    angles="min_deg = 30.0\nmax_deg = 60.0",
):
    return gw.parse_scene(
        f'name = "resp"\nmodel = "{model}"\ngeometry = "layer"\nrows = {rows}\nruns = {runs}\n'
        f"seed = 3\n[layer]\nwidth = {width}\n[angles]\n{angles}\n[observables]\n"
        f"depths = {depths}\n[response]\nforces = {forces}\nangle_deg = {angle}\n"
        f"depth = 1\nx = {x}\n{extra}"
    )


@pytest.mark.parametrize("theta", [45.0, 40.0])
def test_perfect_lattice_carries_the_force_along_its_two_diagonals(theta):
    """No disorder, no rollover triggered: a vertical dF splits into its two bonds and each half goes
    straight down its diagonal (a site loaded along a bond passes it on along the same direction):
    after t rows, two peaks at x0 +- t/2, each dV = dF/2 and dAx = +- dF / (2 tan theta) (in the order of x0 +- t/2), nothing else."""
    s = layer_scene(angles=f"min_deg = {theta}\nmax_deg = {theta}", runs=2)
    res = simulate_response(s)
    v = res.variables()
    x = res.stats.x
    cot = 1 / math.tan(math.radians(theta))
    for j, F in enumerate(s.option("response.forces")):
        for d, depth in enumerate(s.measured_depths):
            t = depth - 1
            want_v = np.zeros_like(x)
            want_a = np.zeros_like(x)
            for sign in (-1, 1):
                i = int(np.flatnonzero(x == 32.0 + sign * t / 2)[0])
                want_v[i] = F / 2
                want_a[i] = sign * F / 2 * cot
            np.testing.assert_allclose(v["response_fy"].data[j, d], want_v, atol=1e-12 * F * depth)
            np.testing.assert_allclose(v["response_fx"].data[j, d], want_a, atol=1e-12 * F * depth)
            assert v["response_peak_separation"].data[j, d] == t
            assert v["response_width"].data[j, d] == pytest.approx(t / 2, rel=1e-12)
            assert v["response_half_distance"].data[j, d] == pytest.approx(t / 2, rel=1e-12)
            assert v["response_peak_height"].data[j, d] == pytest.approx(0.5, rel=1e-12)
            assert v["response_edge_weight"].data[j, d] == pytest.approx(1.0, rel=1e-12)
    assert v["response_width_exponent"].data == pytest.approx([1.0, 1.0], abs=1e-9)
    assert np.all(v["response_changed_fraction"].data == 0)


def test_perfect_pile_response_from_a_site_inside_the_pile():
    s = gw.parse_scene(
        'name = "p"\nrows = 30\nruns = 1\n[angles]\nmin_deg = 45.0\nmax_deg = 45.0\n'
        "[observables]\ndepths = [26]\n[response]\nforces = [1.0]\ndepth = 6\nx = 0.5\n"
    )
    v = simulate_response(s).variables()
    fy = v["response_fy"].data[0, 0]
    x = simulate_response(s).stats.x
    hit = np.abs(fy) > 1e-12
    assert list(x[hit]) == [0.5 - 10, 0.5 + 10]
    np.testing.assert_allclose(fy[hit], [0.5, 0.5], rtol=1e-12)


def test_linear_vector_model_responds_linearly_and_in_balance():
    s = layer_scene("[effects]\nrollover = false\n", runs=6, forces="[0.01, 1.0, 100.0]")
    v = simulate_response(s).variables()
    assert np.nanmax(v["response_nonlinearity"].data) < 1e-9
    assert float(v["response_balance_max"].data) < 1e-9
    np.testing.assert_allclose(v["response_total_fy"].data, np.array([[0.01], [1.0], [100.0]]) * np.ones(3), rtol=1e-9)


def test_rollover_model_keeps_force_balance_for_a_tilted_force():
    s = layer_scene(runs=6, angle=30.0)
    v = simulate_response(s).variables()
    assert float(v["response_balance_max"].data) < 1e-9
    F = np.array(s.option("response.forces"))[:, None]
    np.testing.assert_allclose(v["response_total_fx"].data, F * 0.5 * np.ones(3), rtol=1e-9)
    np.testing.assert_allclose(v["response_total_fy"].data, F * math.sqrt(3) / 2 * np.ones(3), rtol=1e-9)
    # the rollover makes it nonlinear: a four times larger force is not four times the response
    assert np.nanmax(v["response_nonlinearity"].data) > 1e-3


def test_q_model_mean_response_is_the_binomial_random_walk():
    """q uniform, E q = 1/2, independent of the loads above: the mean response after t rows is
    dF C(t, (t + m)/2) / 2^t at x0 + m/2, exactly in expectation; checked to 5 standard errors and by chi2."""
    s = layer_scene(model="q", runs=600, depths="[5, 9]", forces="[1.0]")
    res = simulate_response(s)
    v = res.variables()
    x = res.stats.x
    chi2, dof = 0.0, 0
    for d, depth in enumerate(s.measured_depths):
        t = depth - 1
        mean, se = v["response_fy"].data[0, d], v["response_fy_se"].data[0, d]
        for m in range(-t, t + 1, 2):
            i = int(np.flatnonzero(x == 32.0 + m / 2)[0])
            want = math.comb(t, (t + m) // 2) / 2**t
            assert abs(mean[i] - want) < 5 * se[i], (depth, m, mean[i], want, se[i])
            chi2 += ((mean[i] - want) / se[i]) ** 2
            dof += 1
    assert chi2 / dof < 2.0
    assert float(v["response_balance_max"].data) < 1e-12
    assert np.all(v["response_fx"].data == 0)


def test_response_is_the_same_for_any_batch_and_in_both_strategies():
    s = layer_scene(runs=5)
    ref = simulate_response(s.with_overrides(batch=5), workers=1).variables()
    other = simulate_response(s.with_overrides(batch=2), workers=2).variables()
    for name in ref:
        np.testing.assert_array_equal(other[name].data, ref[name].data, err_msg=name)
    block = simulate_response(s.with_overrides(strategy="block", block_dim=8)).variables()
    for name in ("response_fy", "response_fx", "response_total_fy"):
        np.testing.assert_allclose(block[name].data, ref[name].data, atol=1e-12, err_msg=name)


@pytest.mark.parametrize(
    "section,message",
    [
        ("forces = [0.0]", "response.forces: must be a list of 1 to 8 finite numbers > 0"),
        ("forces = [1.0]\nx = 32.5", "response.x: row 1 has sites at x = integers"),
        ("forces = [1.0]\nx = 70.0", "response.x: must be in 0 .. 63.5"),
        ("forces = [1.0]\ndepth = 5\nx = 32.0", "observables.depths: the response is measured below its force"),
        (
            "forces = [1.0]\nangle_deg = 90.0",
            "response.angle_deg: must be a number of degrees strictly between -90 and 90",
        ),
        ("x = 32.0", "response.forces: missing"),
        ("forces = [1.0]\nwhere = 3", "response.where: unknown key"),
    ],
)
def test_bad_response_sections_are_refused_with_the_key(section, message):
    text = (
        'name = "r"\ngeometry = "layer"\nrows = 24\n[layer]\nwidth = 64\n[observables]\ndepths = [5, 24]\n'
        f"[response]\n{section}\n"
    )
    with pytest.raises(SceneError, match=None) as e:
        gw.parse_scene(text)
    assert message in str(e.value)


def test_q_model_takes_only_a_vertical_force():
    with pytest.raises(SceneError) as e:
        layer_scene(model="q", angle=10.0)
    assert "response.angle_deg: the q-model is scalar" in str(e.value)


def test_response_command_writes_the_file_and_the_figure(tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("matplotlib")
    r = CliRunner().invoke(app, ["response", "response-q", "--runs", "8", "--out", str(tmp_path), "-q"])
    assert r.exit_code == 0, r.output
    assert "width ~ t^" in r.output and "outer band carries" in r.output
    # each force's numbers at the deepest depth, with their errors over runs and whether they are resolved
    assert r.output.count("(errors over runs, bootstrap over 8 groups of piles):") == 5
    assert "resolved: separation" in r.output or "NOT RESOLVED: separation" in r.output
    ds = xr.open_dataset(tmp_path / "response-q-response.h5", engine="h5netcdf")
    assert ds["response_fy"].dims == ("force", "depth", "x") and ds.sizes["force"] == 5
    assert {
        "response_width",
        "response_width_exponent",
        "response_changed_fraction",
        "response_peak_separation",
    } <= set(ds.data_vars)
    # the row totals are dF, to the round-off of loads of up to ~160 W
    np.testing.assert_allclose(
        ds["response_fy"].sum("x").values, ds["force"].values[:, None] * np.ones(ds.sizes["depth"]), rtol=0, atol=1e-11
    )
    ds.close()
    assert (tmp_path / "response-q-response-report" / "response.png").stat().st_size > 10_000
    r = CliRunner().invoke(app, ["response", "pile-300", "--out", str(tmp_path), "-q"])
    assert r.exit_code == 2 and "has no [response] section" in r.stderr


def test_simulate_response_refuses_a_scene_without_a_response():
    with pytest.raises(GranwarpError, match="no \\[response\\] section"):
        simulate_response("pile-300")
