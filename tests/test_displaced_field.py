"""The displaced angle field (docs/model.md, "Angles from displaced grains"): angles from grain positions,
the same on device and host, the perfect lattice at zero displacement, in balance at every site, the same
piles from both strategies, the covariances of bonds that share a grain, and its scene checks."""

import math

import numpy as np
import pytest
import warp as wp
from test_block_strategy import compare_piles
from test_physics import assert_perfect_lattice, received_x, site_geometry
from typer.testing import CliRunner

import granwarp as gw
from granwarp import model
from granwarp.cli.main import app
from granwarp.core.plan import FieldMode, Params
from granwarp.engine.ray import sweep_scenes
from granwarp.scene import scene_to_toml

from reference import displaced_field

SCENE = 'name = "disp"\nrows = {rows}\nruns = {runs}\nseed = 9\n[angles]\nfield = "displaced"\ndisplacement = {a}\n'
FIELD = model.component(model.ComponentKind.FIELD, FieldMode.DISPLACED)


def field(pile, rows, half, a, theta_mean=math.pi / 4, seed=9):
    return model.pile_field(seed, pile, rows, half, theta_mean, theta_mean, "displaced", {"angles.displacement": a})


@pytest.mark.parametrize("periodic", [False, True])
def test_device_angles_are_the_host_twin_bit_for_bit(periodic):
    # catches: a twin and a device that draw from different streams, keys or neighbours, wrap a layer's
    # k differently, or compute the differences in another order (any of them changes the last bits)
    width = 7
    opts = (("angles.displacement", 0.12),)
    params = Params(rows=8, seed=3, theta_min=0.6, theta_max=0.9, layer_width=width if periodic else 0, options=opts)
    Data = FIELD.data_type(wp.float64)
    draw = FIELD.funcs(wp.float64, periodic).draw_angles
    r, k = np.meshgrid(np.arange(8), np.arange(0, 2 * width) if periodic else np.arange(-9, 10), indexing="ij")
    keep = (r + k) % 2 == 0
    r, k = r[keep], k[keep]
    t1, t2 = FIELD.numpy(3, 4, r, k, params)
    out = _device_angles(Data, draw, FIELD.fill(Data(), params, None, "cpu", None), r, k)
    assert np.array_equal(out[:, 0], t1) and np.array_equal(out[:, 1], t2)
    assert t1.std() > 0.05  # a real field, not the lattice


def _device_angles(Data, draw, data, r, k):
    @wp.kernel(module="unique")
    def angles(f: Data, rs: wp.array(dtype=wp.int32), ks: wp.array(dtype=wp.int32), out: wp.array2d(dtype=wp.float64)):
        i = wp.tid()
        a1, a2, ok = draw(f, wp.uint32(3), 4, rs[i], ks[i])
        out[i, 0] = a1
        out[i, 1] = a2

    out = wp.zeros((r.size, 2), dtype=wp.float64, device="cpu")
    rs = wp.array(r.astype(np.int32), dtype=wp.int32, device="cpu")
    ks = wp.array(k.astype(np.int32), dtype=wp.int32, device="cpu")
    wp.launch(angles, dim=r.size, inputs=[data, rs, ks, out], device="cpu")
    return out.numpy()


def test_simulated_pile_is_the_twins_field_solved_and_the_references_field():
    # catches: a scene key that does not reach the batch (Model.field), buttresses drawn elsewhere, and
    # (the reference: positions and atan2 of their segments, its own hash) a wrong rule in both twins
    scene = gw.parse_scene(SCENE.format(rows=30, runs=3, a=0.15))
    res = gw.simulate(scene, piles=[2], networks=1)
    t1, t2 = field(2, scene.rows, 2 * scene.rows, 0.15)
    for a, b in zip(res.networks[2], gw.solve_pile(t1, t2)):
        for name in ("k", "V", "f1", "f2", "R", "L"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert max(len(row.k) for row in res.networks[2]) > scene.rows  # buttresses grew
    r1, r2 = displaced_field(9, 2, 12, 14, math.pi / 4, 0.15)
    a1, a2 = field(2, 12, 14, 0.15)
    np.testing.assert_allclose(a1, r1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a2, r2, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mean_deg", [45.0, 33.0])
def test_zero_displacement_is_the_perfect_lattice(mean_deg):
    # catches a wrong row spacing h (the mean angle would move) or a lattice part that is not 1/2
    M = 40
    text = SCENE.format(rows=M, runs=1, a=0.0)
    if mean_deg != 45.0:
        text += f"min_deg = {mean_deg}\nmax_deg = {mean_deg}\n"
    scene = gw.parse_scene(text)
    theta = math.radians(mean_deg)
    t1, t2 = field(0, M, M, 0.0, theta)
    np.testing.assert_allclose(t1, theta, rtol=0, atol=4e-16)
    np.testing.assert_allclose(t2, theta, rtol=0, atol=4e-16)
    rows = gw.simulate(scene, piles=[0], networks=1).networks[0]
    assert_perfect_lattice(rows, theta)


def test_every_site_balances_with_strong_displacement():
    # catches bond forces that do not use the angles the field gave (balance fails at round-off scale)
    t1, t2 = field(5, 40, 240, 0.24)
    rows = gw.solve_pile(t1, t2)
    rolled = 0
    for _r, row, a1, a2 in site_geometry(rows, t1, t2):
        vmax = row.V.max()
        bond_x = -row.f1 * np.cos(a1) + row.f2 * np.cos(a2)
        bond_y = -(row.f1 * np.sin(a1) + row.f2 * np.sin(a2))
        np.testing.assert_allclose(bond_x, received_x(row) - row.R + row.L, rtol=0, atol=1e-12 * vmax)
        np.testing.assert_allclose(bond_y, -row.V, rtol=0, atol=1e-12 * vmax)
        assert min(row.f1.min(), row.f2.min()) >= -1e-12 * vmax
        rolled += int((row.R > 0).sum() + (row.L > 0).sum())
    assert rolled > 0


@pytest.mark.parametrize("geometry", ["pile", "layer"])
def test_thread_and_block_strategies_give_the_same_piles(geometry):
    text = SCENE.format(rows=60, runs=3, a=0.2)
    if geometry == "layer":
        text = text.replace("seed = 9\n", 'seed = 9\ngeometry = "layer"\n') + "[layer]\nwidth = 16\n"
    thread = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "thread"\n'), networks=3)
    block = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "block"\nblock_dim = 4\n'), networks=3)
    compare_piles(thread, block, 1e-12)


def _cov(x, y):
    """Covariance over sites, and its standard error from its spread over independent piles (axis 0)."""
    per_pile = ((x - x.mean()) * (y - y.mean())).reshape(x.shape[0], -1).mean(axis=1)
    return per_pile.mean(), per_pile.std(ddof=1) / math.sqrt(len(per_pile))


def test_bonds_that_share_a_grain_are_correlated_as_the_small_displacement_closed_form():
    # catches a field whose bonds each draw their own displacement (the correlations would vanish) or
    # share the wrong grain; at 30 degrees the shared-grain covariance is far from zero
    a, theta = 0.03, math.radians(30.0)
    h = math.tan(theta) / 2
    D = 0.25 + h * h
    t1, t2 = (np.stack(x) for x in zip(*(field(p, 40, 60, a, theta) for p in range(48))))
    var = 2 / 3 * a * a / D
    shared = a * a * (0.25 - h * h) / (3 * D * D)
    chain = -a * a / (3 * D)
    cases = [
        ("theta1(r, k), theta2(r, k-2): the grain they meet at", t1[:, :, 2:], t2[:, :, :-2], shared),
        ("theta1(r, k), theta2(r, k): the grain they leave", t1, t2, shared),
        ("theta1(r, k), theta1(r+1, k-1): into and out of a grain", t1[:, :-1, 1:], t1[:, 1:, :-1], chain),
        ("theta1(r, k), theta1(r, k+2): no grain shared", t1[:, :, :-2], t1[:, :, 2:], 0.0),
        ("theta1(r, k), theta2(r+2, k): no grain shared", t1[:, :-2], t2[:, 2:], 0.0),
    ]
    np.testing.assert_allclose(t1.var(), var, rtol=0.02)
    for what, x, y, expected in cases:
        c, se = _cov(x, y)
        # 5 standard errors, and the next order of the expansion (relative a^2 / D, here 0.3%)
        assert abs(c - expected) < 5 * se + 0.01 * var, (what, c, expected, se)
    assert shared > 20 * _cov(t1[:, :, 2:], t2[:, :, :-2])[1]  # the test can tell the shared grain


def _cli_refuses(tmp_path, text, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["simulate", str(path), "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert message in r.stderr and "Traceback" not in r.output, r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_a_displacement_at_the_bound_is_refused(tmp_path):
    # catches a bound that lets a bond reach the horizontal (h at 45 degrees is 1/2: the bound is 1/4)
    bound = model.displacement_bound(math.pi / 4)
    assert bound == pytest.approx(0.25, abs=1e-15)
    gw.parse_scene(SCENE.format(rows=5, runs=1, a=0.2499))
    _cli_refuses(
        tmp_path, SCENE.format(rows=5, runs=1, a=0.25), "angles.displacement: must be below min(1/2, h)/2 = 0.25"
    )
    flat = SCENE.format(rows=5, runs=1, a=0.1) + "min_deg = 20.0\nmax_deg = 20.0\n"
    with pytest.raises(gw.SceneError, match=r"angles\.displacement: must be below min\(1/2, h\)/2 = 0\.0909"):
        gw.parse_scene(flat)


def test_the_displaced_field_refuses_what_it_does_not_use(tmp_path):
    _cli_refuses(
        tmp_path,
        SCENE.format(rows=5, runs=1, a=0.1) + "min_deg = 35.0\n",
        "with angles.field = 'displaced' the angles come from grain positions and only their mean sets the lattice",
    )
    q = 'model = "q"\n[effects]\nrollover = false\n'
    with pytest.raises(
        gw.SceneError, match=r"angles\.field: the displaced field gives bond angles, not the q-model's q"
    ):
        gw.parse_scene(SCENE.format(rows=5, runs=1, a=0.1).replace("[angles]", q + "[angles]"))
    with pytest.raises(gw.SceneError, match=r"angles\.displacement: belongs to the field 'displaced'"):
        gw.parse_scene('name = "x"\nrows = 5\n[angles]\ndisplacement = 0.1\n')
    # the same mean from min_deg = max_deg is fine, and so are the defaults
    assert gw.parse_scene(
        SCENE.format(rows=5, runs=1, a=0.1) + "min_deg = 40.0\nmax_deg = 40.0\n"
    ).theta_mean == pytest.approx(math.radians(40))


def test_displacement_is_kept_by_the_scene_and_sweepable():
    scene = gw.parse_scene(SCENE.format(rows=5, runs=1, a=0.1) + '[sweep]\n"angles.displacement" = [0.0, 0.1]\n')
    again = gw.parse_scene(scene_to_toml(scene))
    assert again.component("angles.displacement") == 0.1 and again.plan().field_mode == FieldMode.DISPLACED
    assert scene.with_overrides(rows=7).component("angles.field") == "displaced"
    subs = [sub for _, sub, _ in sweep_scenes(scene)]
    assert [sub.component("angles.displacement") for sub in subs] == [0.0, 0.1]
    assert subs[0].params().option("angles.displacement") == 0.0
    with pytest.raises(gw.SceneError, match=r"sweep .*angles\.displacement: must be below"):
        gw.parse_scene(SCENE.format(rows=5, runs=1, a=0.1) + '[sweep]\n"angles.displacement" = [0.1, 0.3]\n')
