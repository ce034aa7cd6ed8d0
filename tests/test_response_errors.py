"""The response's errors over runs and its noise floors (granwarp/observables/response_derived.py): the
bootstrap over groups of piles against the spread of independent ensembles, the runs it says would
resolve a peak, and what `granwarp response` prints as resolved or not.

The synthetic ensembles below are a profile of two peaks at x0 -+ S with per-pile Gaussian noise of
known size, summed by groups of piles as ResponseStats sums them; the number of piles a group holds
and the noise set how well the mean profile pins each number."""

import math

import numpy as np
import pytest

import granwarp as gw
from granwarp import simulate_response
from granwarp.observables import response_derived as rd
from granwarp.workflows.response import peaks_resolved, resolution_lines

X = np.arange(-40.0, 40.5, 0.5)
S, HEIGHT, WIDTH = 20.0, 0.4, 3.0
CTX = rd.Context(X, 0.0, np.array([1.0]), np.array([40.0]))


def true_profile():
    return HEIGHT * (np.exp(-0.5 * ((X - S) / WIDTH) ** 2) + np.exp(-0.5 * ((X + S) / WIDTH) ** 2))


def ensemble(rng, piles: int, noise: float):
    """(full, se, bias) of the derived numbers of `piles` synthetic piles: each pile's dV is the true
    profile plus independent noise of sd `noise` per site, summed by groups (pile p in group p mod GROUPS)."""
    prof = true_profile()
    dv = prof[None, :] + noise * rng.standard_normal((piles, len(X)))
    groups = np.arange(piles) % rd.GROUPS
    gn = np.bincount(groups, minlength=rd.GROUPS)
    fy = np.zeros((rd.GROUPS, 1, 1, len(X)))
    shape = np.zeros((rd.GROUPS, 1, 1, 3))
    half = np.zeros((rd.GROUPS, 1, 1, 6))
    for g in range(rd.GROUPS):
        d = dv[groups == g]
        fy[g, 0, 0] = d.sum(axis=0)
        shape[g, 0, 0] = [(d * X**i).sum() for i in range(3)]
        half[g, 0, 0] = [(d * np.where(side, X, 0) ** i * side).sum() for side in (X < 0, X > 0) for i in range(3)]
    total = [a.sum(axis=0) / piles for a in (fy, shape, half)]
    se_site = np.full((1, 1), noise / math.sqrt(piles))
    weights = {k: se_site for k in ("width", "half_distance", "peak_height")}
    full = rd.derived(*total, CTX, weights)
    se, bias = rd.errors_over_runs(gn, [fy, shape, half], CTX, weights, full)
    return full, se, bias


def test_bootstrap_error_of_the_peak_height_is_the_spread_of_independent_ensembles():
    """Where the peaks are pinned, the peak height is a mean of two sites: the bootstrap's error must be the
    standard deviation of the height over independent ensembles (within 25% here, 40 ensembles)."""
    rng = np.random.default_rng(7)
    piles, noise = 400, 0.5
    heights, errors = [], []
    for _ in range(40):
        full, se, _ = ensemble(rng, piles, noise)
        assert abs(full["peak_right"][0, 0] - S) <= 2.0
        heights.append(full["peak_height"][0, 0])
        errors.append(se["peak_height"][0, 0])
    spread, mean_se = np.std(heights, ddof=1), np.mean(errors)
    assert mean_se == pytest.approx(spread, rel=0.25)
    # the order of the closed form for two sites, noise / sqrt(2 N) (the argmax picks the largest of a few
    # sites near the top, which narrows the spread)
    assert 0.3 < spread / (noise / math.sqrt(2 * piles)) < 1.5


def test_unresolved_peaks_are_said_so_and_the_predicted_runs_resolve_them():
    """At few piles the peaks are the noise's (their positions scatter over the profile): not resolved,
    with about M piles that would resolve them; at 4 M piles they are at x0 -+ S and resolved, and their
    error has fallen about as 1/sqrt(N)."""
    rng = np.random.default_rng(11)
    noise = 6.0
    full, se, _ = ensemble(rng, 40, noise)
    left = rd.resolved(full["peak_left"], se["peak_left"])[0, 0]
    right = rd.resolved(full["peak_right"], se["peak_right"])[0, 0]
    assert not (left and right)
    m = max(rd.runs_to_resolve(full[f"peak_{side}"], se[f"peak_{side}"], 40)[0, 0] for side in ("left", "right"))
    assert 40 < m < 200_000
    full, se, _ = ensemble(rng, int(4 * m), noise)
    for side, x in (("left", -S), ("right", S)):
        assert rd.resolved(full[f"peak_{side}"], se[f"peak_{side}"])[0, 0], side
        assert abs(full[f"peak_{side}"][0, 0] - x) < 3 * WIDTH


def test_rules_of_resolution():
    assert rd.resolved(np.array([3.0, 2.99, -3.0, np.nan]), np.array([1.0, 1.0, 1.0, 1.0])).tolist() == [
        True,
        False,
        True,
        False,
    ]
    # the error falls as 1/sqrt(N): a number 1 error from zero needs MARGIN^2 times the runs
    assert rd.runs_to_resolve(np.array(1.0), np.array(1.0), 100) == pytest.approx(100 * rd.MARGIN**2)
    assert rd.runs_to_resolve(np.array(10.0), np.array(1.0), 100) == 100  # resolved already


def layer(runs, angles="min_deg = 30.0\nmax_deg = 60.0"):
    return gw.parse_scene(
        f'name = "re"\ngeometry = "layer"\nrows = 40\nruns = {runs}\nseed = 5\n[layer]\nwidth = 96\n'
        f"[angles]\n{angles}\n[observables]\ndepths = [9, 40]\n[response]\nforces = [0.01, 1.0]\ndepth = 1\nx = 48.0\n"
    )


def test_the_perfect_lattice_resolves_everything_and_a_few_noisy_piles_do_not():
    """The perfect lattice's response has no noise: both peaks at x0 -+ t/2 with no error, all resolved.
    Four piles of the random field at 39 rows below the force leave the deepest peaks unresolved, and the
    printout says so, with more runs than four that would resolve them."""
    res = simulate_response(layer(3, "min_deg = 45.0\nmax_deg = 45.0"))
    v = res.variables()
    pos, heights = peaks_resolved(v, 0, 48.0)
    assert pos.all() and heights.all()
    np.testing.assert_array_equal(v["response_peak_right"].data[0] - 48.0, [4.0, 19.5])
    lines = resolution_lines(v, [9, 40], [0.01, 1.0], 0, res.n_piles, 48.0, 1)
    assert not any("NOT RESOLVED" in ln for ln in lines), lines
    res = simulate_response(layer(4))
    v = res.variables()
    lines = "\n".join(resolution_lines(v, [9, 40], [0.01, 1.0], 1, 4, 48.0, 1))
    assert "NOT RESOLVED" in lines and "not resolved at 4 runs; about" in lines, lines
    assert int(v["response_bootstrap_groups"].data) == 4
