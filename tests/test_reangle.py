"""Rolled grains re-angled (`rollover.reangle`, docs/model.md section 3): a site that rolls turns its
unbroken bond towards the vertical by epsilon inside the row's fixpoint. Exactness at epsilon = 0, site
balance with the new angles, the independent reference, the two strategies, a case solved by hand, the
rule's angles read back, the diagnostics, and the scene's checks."""

import math

import numpy as np
import pytest
from test_physics import assert_matches_reference

import granwarp as gw
from granwarp.core.errors import GranwarpError, SceneError
from granwarp.core.plan import Launch, Params, Plan
from granwarp.engine.batch import run_batch
from granwarp.scene import result_key, scene_to_toml
from granwarp.workflows.solve import network_rows

from conftest import random_angles
from reference import reference_pile

FIELDS = ("V", "Ax", "f1", "f2", "R", "L")
WIDE = (0.01 * np.pi / 3, 1.49 * np.pi / 3)


def received_x(row):
    """Gx_i = Ax_i + R_{i-1} - L_{i+1}, missing neighbours contributing 0."""
    return row.Ax + np.concatenate([[0.0], row.R[:-1]]) - np.concatenate([row.L[1:], [0.0]])


def turned(theta, eps):
    return theta + eps * (np.pi / 2 - theta)


@pytest.mark.parametrize("eps", [0.15, 0.5])
@pytest.mark.parametrize("lo,hi", [(np.pi / 6, np.pi / 3), WIDE])
def test_kernels_agree_with_the_reference_pile_by_pile(rng, eps, lo, hi):
    for _ in range(2):
        t1, t2 = random_angles(rng, 18, 400, lo, hi)
        ours = gw.solve_pile(t1, t2, reangle=eps)
        ref = reference_pile(t1, t2, reangle=eps)
        assert sum(b["reangled"] for b in ref) > 10  # the rule acts
        assert_matches_reference(ours, ref)
        for a, b in zip(ours, ref):
            np.testing.assert_allclose(a.theta1, b["theta1"], rtol=0, atol=1e-14)
            np.testing.assert_allclose(a.theta2, b["theta2"], rtol=0, atol=1e-14)


def test_every_site_balances_with_the_new_angles(rng):
    eps = 0.3
    t1, t2 = random_angles(rng, 50, 250)
    rows = gw.solve_pile(t1, t2, reangle=eps)
    N = 0
    for r, row in enumerate(rows):
        a1, a2 = row.theta1, row.theta2
        vmax = row.V.max()
        Gx = received_x(row)
        bond_x = -row.f1 * np.cos(a1) + row.f2 * np.cos(a2)
        bond_y = -(row.f1 * np.sin(a1) + row.f2 * np.sin(a2))
        np.testing.assert_allclose(bond_x, Gx - row.R + row.L, rtol=0, atol=1e-12 * vmax, err_msg=f"row {r}")
        np.testing.assert_allclose(bond_y, -row.V, rtol=0, atol=1e-12 * vmax, err_msg=f"row {r}")
        # the rollover equations hold with the new capacities
        R_eq = np.maximum(0.0, Gx - row.V / np.tan(a2))
        L_eq = np.maximum(0.0, -Gx - row.V / np.tan(a1))
        R_eq[-1] = L_eq[0] = 0.0
        np.testing.assert_allclose(row.R, R_eq, rtol=0, atol=1e-12 * vmax, err_msg=f"row {r}")
        np.testing.assert_allclose(row.L, L_eq, rtol=0, atol=1e-12 * vmax, err_msg=f"row {r}")
        assert min(row.f1.min(), row.f2.min()) >= -1e-12 * vmax, f"row {r}: a bond pulls"
        N += len(row.k)
    bottom = rows[-1]
    Fx = (-bottom.f1 * np.cos(bottom.theta1) + bottom.f2 * np.cos(bottom.theta2)).sum()
    Fy = (-(bottom.f1 * np.sin(bottom.theta1) + bottom.f2 * np.sin(bottom.theta2))).sum()
    assert abs(Fx) < 1e-12 * N and abs(Fy + N) < 1e-12 * N


def test_the_angles_are_the_rules(rng):
    """Each site keeps its drawn angles or has exactly one bond turned by the rule: theta2 where it rolled
    right, theta1 where it rolled left; and every site that rolls at the end has been turned (the
    fixpoint stops only when no new site rolls)."""
    eps = 0.4
    t1, t2 = random_angles(rng, 40, 250)
    rows = gw.solve_pile(t1, t2, reangle=eps)
    H = t1.shape[1] // 2
    n_turned = 0
    for r, row in enumerate(rows):
        d1, d2 = t1[r, row.k + H], t2[r, row.k + H]
        ch1, ch2 = row.theta1 != d1, row.theta2 != d2
        np.testing.assert_allclose(row.theta1[ch1], turned(d1[ch1], eps), rtol=0, atol=1e-15)
        np.testing.assert_allclose(row.theta2[ch2], turned(d2[ch2], eps), rtol=0, atol=1e-15)
        assert not np.any(ch1 & ch2), f"row {r}: a site turned both bonds"
        tol = 1e-12 * row.V.max()
        assert np.all(ch2[row.R > tol]), f"row {r}: a site rolls right with its drawn theta2"
        assert np.all(ch1[row.L > tol]), f"row {r}: a site rolls left with its drawn theta1"
        n_turned += ch1.sum() + ch2.sum()
    assert n_turned > 50


def test_hand_solved_pile():
    """Two rows, every angle 45 degrees but theta2 = 74 degrees at (1, +1); W = 1, epsilon = 0.5.

    Row 0: one site, V = 1, Ax = 0: f1 = f2 = cos 45 / sin 90 = 1/sqrt 2.
    Row 1 receives: site -1: V = 1 + f1 sin 45 = 1.5, Ax = -f1 cos 45 = -0.5; site +1: V = 1.5, Ax = +0.5.
    Site +1's right capacity 1.5 cot 74 = 0.430 < 0.5: it rolls right, and a buttress site +3 (V = 1,
    Ax = 0, capacities cot 45 = 1) grows beside it. Re-angled: theta2' = 74 + 0.5 (90 - 74) = 82 degrees,
    R' = 0.5 - 1.5 cot 82 = 0.289 (the buttress carries it: R' < 1, so it does not roll, nor does
    site -1: its left capacity 1.5 > 0.5). Nothing else rolls, so the row is solved:
    site -1: gx = -0.5, f1 = (1.5 cos 45 + 0.5 sin 45) / sin 90 = sqrt 2, f2 = (1.5 - 0.5) / sqrt 2;
    site +1: f1 = 0, f2 = V / sin theta2' = 1.5 / sin 82;
    site +3: gx = R', f1 = (1 - R') / sqrt 2, f2 = (1 + R') / sqrt 2.
    The floor carries the 4 grains: the f sin theta sum to 4.
    """
    deg = math.radians
    t1 = np.full((2, 9), deg(45))
    t2 = np.full((2, 9), deg(45))
    t2[1, 1 + 4] = deg(74)
    for strategy in ("thread", "block"):
        rows, _ = _solve(t1, t2, 0.5, strategy)
        row = rows[1]
        assert list(row.k) == [-1, 1, 3]
        Rp = 0.5 - 1.5 / math.tan(deg(82))
        s2 = math.sqrt(2)
        np.testing.assert_allclose(row.theta2, [deg(45), deg(82), deg(45)], rtol=0, atol=1e-15)
        np.testing.assert_allclose(row.theta1, [deg(45)] * 3, rtol=0, atol=1e-15)
        np.testing.assert_allclose(row.V, [1.5, 1.5, 1.0], rtol=0, atol=1e-15)
        np.testing.assert_allclose(row.R, [0, Rp, 0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(row.L, [0, 0, 0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(row.f1, [s2, 0, (1 - Rp) / s2], rtol=0, atol=1e-14)
        np.testing.assert_allclose(row.f2, [1 / s2, 1.5 / math.sin(deg(82)), (1 + Rp) / s2], rtol=0, atol=1e-14)
        fy = row.f1 * np.sin(row.theta1) + row.f2 * np.sin(row.theta2)
        assert abs(fy.sum() - 4.0) < 1e-14
    # without the rule the same site rolls with its drawn angle
    plain = gw.solve_pile(t1, t2)[1]
    np.testing.assert_allclose(plain.R, [0, 0.5 - 1.5 / math.tan(deg(74)), 0], rtol=0, atol=1e-14)


def _plan(rule):
    return Plan(field_mode="array", rollover_rule=rule, observables={"widths", "diagnostics"}, network=True)


def _solve(t1, t2, eps, strategy, block_dim=4):
    plan = _plan("reangle" if eps > 0 else "standard")
    params = Params(rows=t1.shape[0], options=(("rollover.reangle", eps),))
    out = run_batch(
        plan, params, np.array([0]), capacity=t1.shape[1] + 1, angles=(t1, t2), launch=Launch(strategy, block_dim)
    )
    return network_rows(out), out


def test_the_diagnostics_count_the_turned_sites(rng):
    eps = 0.3
    t1, t2 = random_angles(rng, 30, 150)
    H = t1.shape[1] // 2
    rows, out = _solve(t1, t2, eps, "thread")
    ref = reference_pile(t1, t2, reangle=eps)
    diag = out.data["diagnostics"]
    changed = [
        int((row.theta1 != t1[r, row.k + H]).sum() + (row.theta2 != t2[r, row.k + H]).sum())
        for r, row in enumerate(rows)
    ]
    assert diag["reangled"][0].tolist() == changed == [b["reangled"] for b in ref]
    assert diag["reangle_passes"][0].tolist() == [b["passes"] for b in ref]
    assert max(changed) > 0


@pytest.mark.parametrize("block_dim", [4, 16])
@pytest.mark.parametrize("eps", [0.15, 0.5])
def test_block_strategy_gives_the_thread_strategys_piles(eps, block_dim):
    text = (
        f'name = "ra"\nrows = 70\nruns = 4\nseed = 3\n[rollover]\nreangle = {eps}\n'
        "[observables]\nstress = true\nwindow = 7\nforce_distribution = true\ndepths = [35, 70]\nchains = true\n"
        "fabric = true\n"
    )
    a = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "thread"\n'), networks=4)
    b = gw.simulate(gw.parse_scene(text + f'[run]\nstrategy = "block"\nblock_dim = {block_dim}\n'), networks=4)
    _same_piles(a, b)
    va, vb = a.variables(), b.variables()
    assert va["reangled_fraction"].data.max() > 0
    for name in ("reangled_fraction", "reangle_passes_mean", "rolling_fraction", "width_mean", "sigma_yy"):
        np.testing.assert_allclose(vb[name].data, va[name].data, rtol=1e-9, atol=1e-12, err_msg=name)


def _same_piles(a, b):
    for pid in a.networks:
        for x, y in zip(a.networks[pid], b.networks[pid]):
            assert np.array_equal(x.k, y.k), f"pile {pid}: rows differ"
            for f in FIELDS:
                assert np.abs(getattr(x, f) - getattr(y, f)).max() <= 1e-9 * x.V.max(), (pid, f)
            assert np.array_equal(x.theta1, y.theta1) and np.array_equal(x.theta2, y.theta2), pid


def test_block_strategy_on_a_layer():
    text = 'name = "l"\ngeometry = "layer"\nrows = 60\nruns = 3\n[layer]\nwidth = 20\n[rollover]\nreangle = 0.3\n'
    a = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "thread"\n'), networks=3)
    b = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "block"\nblock_dim = 8\n'), networks=3)
    _same_piles(a, b)
    assert a.variables()["reangled_fraction"].data.max() > 0


@pytest.mark.parametrize("strategy", ["thread", "block"])
def test_the_rules_code_at_epsilon_zero_changes_no_bit(rng, strategy):
    """The rule built in (Plan.rollover_rule = "reangle") but run at epsilon = 0 turns no angle: every pile is bitwise the one of
    the plan without the rule (today's code path), which is what a scene at epsilon = 0 runs."""
    t1, t2 = random_angles(rng, 30, 400, 0.25, 1.35)  # wide: many rolling sites, with angles on both sides of pi/4
    off, _ = _solve(t1, t2, 0.0, strategy)
    params = Params(rows=30, options=(("rollover.reangle", 0.0),))
    out = run_batch(_plan("reangle"), params, np.array([0]), capacity=802, angles=(t1, t2), launch=Launch(strategy, 4))
    on = network_rows(out)
    assert out.data["diagnostics"]["reangled"].sum() > 0  # the rule ran: it re-solved rows
    for a, b in zip(off, on):
        for f in ("k", *FIELDS):
            assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_a_scene_at_epsilon_zero_is_todays_scene():
    base = 'name = "z"\nrows = 30\nruns = 2\n'
    plain, zero = gw.parse_scene(base), gw.parse_scene(base + "[rollover]\nreangle = 0.0\n")
    assert result_key(plain) == result_key(zero) and "rollover]" not in scene_to_toml(zero)
    assert zero.plan().rollover_rule == "standard" and zero.plan() == plain.plan()
    on = gw.parse_scene(base + "[rollover]\nreangle = 0.25\n")
    assert on.plan().rollover_rule == "reangle" and result_key(on) != result_key(plain)
    assert on.params().option("rollover.reangle") == 0.25
    assert gw.parse_scene(scene_to_toml(on)).component("rollover.reangle") == 0.25


def test_reangle_is_sweepable():
    s = gw.parse_scene('name = "sw"\nrows = 20\nruns = 2\n[sweep]\n"rollover.reangle" = [0.0, 0.3]\n')
    from granwarp.engine.ray import sweep_scenes

    subs = [sub for _, sub, _ in sweep_scenes(s)]
    assert [sub.component("rollover.reangle") for sub in subs] == [0.0, 0.3]
    assert [sub.plan().rollover_rule for sub in subs] == ["standard", "reangle"]


@pytest.mark.parametrize(
    "extra,needle",
    [
        ("[rollover]\nreangle = 1.0\n", "rollover.reangle: must be a fraction in [0, 1)"),
        ("[rollover]\nreangle = -0.1\n", "rollover.reangle: must be a fraction in [0, 1)"),
        ('[rollover]\nreangle = "a"\n', "rollover.reangle: must be a fraction in [0, 1)"),
        ("[rollover]\nreangle = 0.2\n[effects]\nrollover = false\n", "needs effects.rollover = true"),
        (
            'model = "q"\n[rollover]\nreangle = 0.2\n',
            "rollover.reangle: re-angling rolled grains needs model = 'vector'",
        ),
        ("[rollover]\nreangl = 0.2\n", "rollover.reangl: unknown key (did you mean 'reangle'?"),
    ],
)
def test_bad_reangle_is_refused(extra, needle):
    with pytest.raises(SceneError) as e:
        gw.parse_scene('name = "b"\nrows = 10\n' + extra)
    assert needle in str(e.value)


def test_solve_pile_refuses_bad_reangle(rng):
    t1, t2 = random_angles(rng, 3, 5)
    for bad in (1.0, -0.5, float("nan")):
        with pytest.raises(GranwarpError, match="reangle must be a fraction in"):
            gw.solve_pile(t1, t2, reangle=bad)
    with pytest.raises(GranwarpError, match="needs rollover = True"):
        gw.solve_pile(t1, t2, reangle=0.2, rollover=False)
