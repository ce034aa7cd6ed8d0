"""Observables of SPEC section 5: kernel results against NumPy from the same pile's network, the
statistics against known answers, and the delta method."""

import math

import numpy as np
import pytest

import granwarp as gw
from granwarp.model import pile_field
from granwarp.observables import ForceStats, mean_field_tail_slope, mohr_coulomb, stress_ratio
from granwarp.observables.force_distribution import HIST_SLOTS, hist_bins_numpy
from granwarp.stats.moments import VectorMoments, delta_method

SCENE = """name = "obs"
rows = 120
runs = 6
seed = 31
[observables]
stress = true
window = 7
force_distribution = true
depths = [60, 120]
chains = true
chain_factor = 2.5
"""


def pile_arrays(scene, pile, res):
    rows = res.networks[pile]
    H = 3 * scene.rows
    t1, t2 = pile_field(scene.seed, pile, scene.rows, H, scene.theta_min, scene.theta_max)
    return rows, t1, t2, H


@pytest.fixture(scope="module")
def single():
    scene = gw.parse_scene(SCENE)
    return scene, gw.simulate(scene, piles=[4], networks=1)


def test_stress_windows_match_numpy_on_the_same_pile(single):
    scene, res = single
    rows, t1, t2, H = pile_arrays(scene, 4, res)
    n = scene.option("window")
    mean = res.stats("stress").m.mean()
    for d, depth in enumerate(scene.measured_depths):
        row = rows[depth - 1]
        a1, a2 = t1[depth - 1, row.k + H], t2[depth - 1, row.k + H]
        c1, s1, c2, s2 = np.cos(a1), np.sin(a1), np.cos(a2), np.sin(a2)
        terms = (
            np.stack(
                [
                    row.f1 * c1**2 + row.f2 * c2**2 + row.R + row.L,
                    row.f1 * s1**2 + row.f2 * s2**2,
                    row.f1 * c1 * s1 - row.f2 * c2 * s2,
                ],
                -1,
            )
            / n
        )
        w = np.floor((row.k + n) / (2 * n)).astype(int)
        for wi in np.unique(w):
            j = int(np.flatnonzero(res.stats("stress").x == wi * n)[0])
            np.testing.assert_allclose(mean[d, j], terms[w == wi].sum(axis=0), rtol=1e-12, atol=1e-12)
        # windows hold n sites each, except at the pile's edges
        counts = np.bincount(w - w.min())
        assert counts.max() == n


def test_force_sums_and_chains_match_numpy_on_the_same_pile(single):
    scene, res = single
    rows, *_ = pile_arrays(scene, 4, res)
    m = res.stats("forces").sums.mean()
    for d, depth in enumerate(scene.measured_depths):
        r = depth - 1
        row = rows[r]
        inner = np.abs(row.k) <= r
        V = row.V[inner]
        assert np.count_nonzero(inner) == r + 1
        expect = [
            len(V),
            V.sum(),
            (V * V).sum(),
            (V[1:] * V[:-1]).sum(),
            len(V) - 1,
            np.count_nonzero(V - 1.0 <= 1e-12 * row.V.max()),
        ]
        np.testing.assert_allclose(m[d], expect, rtol=1e-12)
        # the histogram holds the other sites, bin for bin as the host mirror of the kernel's bins
        carried = V[V - 1.0 > 1e-12 * row.V.max()]
        want = np.bincount(hist_bins_numpy(carried, res.stats("forces").v_scale[d]), minlength=HIST_SLOTS)
        np.testing.assert_array_equal(res.stats("forces").hist[d], want)
        assert res.stats("forces").arch[d] == len(V) - len(carried)
    chains = res.stats("chains").m.mean()
    for r, row in enumerate(rows):
        f = np.concatenate([row.f1, row.f2])
        thr = scene.option("chain_factor") * f.mean()
        strong = (row.f1 > thr).astype(int) + (row.f2 > thr)
        assert chains[r, 0] == strong.sum()
        assert chains[r, 1] == strong[np.abs(row.k) <= r].sum()


def test_one_bond_direction_saturates_mohr_coulomb():
    for theta in (0.1, 0.7, 1.2):
        for f in (0.3, 5.0):
            n = np.array([math.cos(theta), -math.sin(theta)])
            s = f * np.outer(n, n)
            assert mohr_coulomb(np.array([s[0, 0], s[1, 1], s[0, 1]])) == pytest.approx(1.0, abs=1e-14)
    # an isotropic stress has MC = 0
    assert mohr_coulomb(np.array([2.0, 2.0, 0.0])) == 0.0


def test_perfect_lattice_reaches_mohr_coulomb_one_at_the_corners():
    """SPEC section 6: at theta = pi/3 the MC ratio tends to 1 at the corners (Hong's perfect heap).
    With one-site windows, site j of the bottom row r = M - 1 has f1 = (r - j + 1) W/(2 sin),
    f2 = (j + 1) W/(2 sin), so MC = 1 - 4 f1 f2 sin^2(2 theta) / (f1 + f2)^2 = 1 - 3 (r-j+1)(j+1)/(r+2)^2:
    1 - 3 M / (M + 1)^2 at the corners, 1/4 at the centre."""
    for M in (50, 400):
        s = gw.parse_scene(
            f'name = "p"\nrows = {M}\nruns = 1\n[angles]\nmin_deg = 60.0\nmax_deg = 60.0\n'
            "[observables]\nstress = true\nwindow = 1\n"
        )
        v = gw.simulate(s).variables()
        occupied = v["sigma_yy"].data[0] > 0
        mc = v["mc_ratio"].data[0][occupied]
        r = M - 1
        j = np.arange(r + 1)
        np.testing.assert_allclose(mc, 1 - 3 * (r - j + 1) * (j + 1) / (r + 2) ** 2, rtol=1e-12)
        assert mc[[0, -1]].min() > 1 - 3.0 / M


def test_delta_method_is_exact_for_linear_functions_and_close_to_jackknife_for_ratios(rng):
    x = rng.normal([3.0, 5.0, 1.0], [0.5, 0.7, 0.2], size=(400, 3))
    vm = VectorMoments.zeros((), 3)
    vm.add(x)
    g = lambda m: m[..., 0] + 2 * m[..., 1]  # noqa: E731
    val, se = delta_method(g, vm.mean(), vm.cov_of_mean())
    direct = x[:, 0] + 2 * x[:, 1]
    assert val == pytest.approx(direct.mean(), rel=1e-12)
    assert se == pytest.approx(direct.std() / math.sqrt(len(x) - 1), rel=1e-6)
    val, se = delta_method(stress_ratio, vm.mean(), vm.cov_of_mean())
    n = len(x)
    jack = np.array([np.delete(x[:, 0], i).mean() / np.delete(x[:, 1], i).mean() for i in range(n)])
    se_jack = math.sqrt((n - 1) / n * ((jack - jack.mean()) ** 2).sum())
    assert se == pytest.approx(se_jack, rel=0.05)


def test_vector_moments_merge_like_one_batch(rng):
    x = rng.normal(size=(30, 4, 3))
    a, b, c = VectorMoments.zeros((4,), 3), VectorMoments.zeros((4,), 3), VectorMoments.zeros((4,), 3)
    a.add(x[:11])
    b.add(x[11:])
    c.add(x)
    m = a.merged(b)
    np.testing.assert_allclose(m.mean(), c.mean(), rtol=1e-12)
    np.testing.assert_allclose(m.cov_of_mean(), c.cov_of_mean(), rtol=1e-10, atol=1e-15)


def synthetic_forces(samples, v_scale=10.0, tail_from=1.5, weight=0.0):
    """A ForceStats filled as the kernels would from inner-site loads `samples` (one pile)."""
    fs = ForceStats([1], [v_scale], tail_from, weight)
    arch = samples - weight <= 0.0
    fs.hist[0] = np.bincount(hist_bins_numpy(samples[~arch], v_scale), minlength=HIST_SLOTS)
    fs.arch[0] = np.count_nonzero(arch)
    s = np.array(
        [
            [
                len(samples),
                samples.sum(),
                (samples**2).sum(),
                (samples[1:] * samples[:-1]).sum(),
                len(samples) - 1,
                float(fs.arch[0]),
            ]
        ]
    )
    fs.sums.add(s[None])
    return fs


def test_pf_is_normalised_and_the_tail_slope_is_recovered(rng):
    """V = 10 (1 + E) with E exponential of rate 1: f = V/<V> has P(f) ~ exp(-2 f) beyond f = 1/2."""
    V = 10.0 * (1.0 + rng.exponential(1.0, 200_000))
    fs = synthetic_forces(V)
    mean, _ = fs.mean_v()
    assert mean[0] == pytest.approx(V.mean(), rel=1e-12)
    P, _ = fs.density(fs.LINEAR_EDGES)
    assert (P[0] * np.diff(fs.LINEAR_EDGES)).sum() == pytest.approx(1.0, abs=2e-3)
    slope, se, n = fs.tail_slope()
    true = 2.0 * V.mean() / 20.0  # rate in f units: <V> / 10
    assert abs(slope[0] - true) < 4 * se[0] + 0.01 * true
    assert se[0] == pytest.approx(slope[0] / math.sqrt(n[0]))


def test_adjacent_correlation_of_independent_and_correlated_loads(rng):
    V = 5 + rng.exponential(1.0, 100_000)
    corr, se = synthetic_forces(V).correlation()
    assert abs(corr[0]) < 4 / math.sqrt(len(V))
    # moving average of two: correlation 1/2
    e = rng.normal(size=100_001)
    W = 20 + e[1:] + e[:-1]
    corr, _ = synthetic_forces(W).correlation()
    assert corr[0] == pytest.approx(0.5, abs=0.02)


@pytest.mark.parametrize("name", ["exponential", "mean field 4f exp(-2f)"])
def test_tail_slope_estimator_on_known_densities(rng, name):
    """The estimator over f > 1.5, on loads drawn from a known density: an exponential (f = V/<V> of
    rate 1: slope 1, memoryless) and the q-model's mean field 4 f e^{-2f} (a gamma of shape 2: slope
    (1 + 2 f0)/(1 + f0) = 1.6). Within 4 standard errors."""
    n = 400_000
    if name == "exponential":
        V, want = 10.0 * rng.exponential(1.0, n), 1.0
    else:
        V, want = 10.0 * rng.gamma(2.0, 0.5, n), mean_field_tail_slope(1.5)
    assert mean_field_tail_slope(1.5) == pytest.approx(1.6)
    fs = synthetic_forces(V)
    slope, se, _ = fs.tail_slope()
    # the estimator uses f = V / <V> with the sample's mean; the density's rate scales with it
    want *= V.mean() / 10.0
    assert abs(slope[0] - want) < 4 * se[0]
    assert se[0] < 0.01 * want


def test_fabric_xy_vanishes_on_the_perfect_lattice_and_by_mirror_symmetry():
    """F_xy = <n_x n_y>: n1 = (-cos, -sin) adds +cos sin, n2 = (cos, -sin) adds -cos sin. On the perfect
    lattice both bonds of every site carry at one angle, so each row's sum cancels exactly; on the random
    field the ensemble is mirror symmetric (theta1, theta2 exchange under x -> -x), so F_xy is 0 within
    its errors at every row while |F_xy| of one bond alone is ~ sin(2 theta)/2 ~ 0.5."""
    perfect = gw.parse_scene(
        'name = "fxy"\nrows = 40\nruns = 1\n[angles]\nmin_deg = 50.0\nmax_deg = 50.0\n[observables]\nfabric = true\n'
    )
    np.testing.assert_allclose(gw.simulate(perfect).variables()["fabric_xy"].data, 0.0, atol=1e-15)
    v = gw.simulate(gw.parse_scene('name = "fxy"\nrows = 60\nruns = 24\nseed = 5\n[observables]\nfabric = true\n'))
    xy, se = v.variables()["fabric_xy"].data[1:], v.variables()["fabric_xy_se"].data[1:]
    assert np.all(se > 0) and se.max() < 0.05
    z = xy / se
    assert np.mean(z**2) < 2.0 and np.abs(z).max() < 5.0


def test_angle_of_repose_is_the_specs_function_of_lambda():
    """SPEC section 5: tan(alpha) = lambda(M-1) tan(theta_mean), checked on a field whose mean angle is not
    pi/4 (where tan(theta_mean) = 1 would hide a missing factor), with lambda from the same file, and the
    standard error by the delta method, d alpha = tan(theta_mean) d lambda / (1 + tan^2 alpha)."""
    s = gw.parse_scene('name = "rep"\nrows = 80\nruns = 8\nseed = 3\n[angles]\nmin_deg = 20.0\nmax_deg = 50.0\n')
    v = gw.simulate(s).variables()
    lam, lam_se = float(v["lambda"].data), float(v["lambda_se"].data)
    t = math.tan(math.radians(35.0))
    assert 0.3 < lam < 0.95  # buttresses widened the pile: lambda = 1 would hide a wrong function too
    alpha = math.atan(lam * t)
    assert float(v["alpha_deg"].data) == pytest.approx(math.degrees(alpha), rel=1e-13)
    se = math.degrees(t * lam_se / (1 + math.tan(alpha) ** 2))
    assert float(v["alpha_deg_se"].data) == pytest.approx(se, rel=1e-12)
