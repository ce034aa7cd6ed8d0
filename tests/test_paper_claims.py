"""The paper's claims on the default 400-row pile, each at a tolerance set by measured standard errors.

The run is pile-400 (piles 0..15). Where a claim is a number, it is compared with a reference measured
on 256 other piles of the same scene (16..271: an independent sample, tests/data/measure_reference.py,
values in tests/data/pile400_reference.json), as a z-score of the difference with both errors.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import granwarp as gw

REF = json.loads((Path(__file__).parent / "data" / "pile400_reference.json").read_text())


@pytest.fixture(scope="module")
def pile400():
    res = gw.simulate("pile-400", networks=0)
    return res, res.variables()


def z(a, a_se, b, b_se):
    return (a - b) / math.hypot(a_se, b_se)


def test_tail_slope_agrees_with_the_reference(pile400):
    _, v = pile400
    s, se = float(v["tail_slope"].data[-1]), float(v["tail_slope_se"].data[-1])
    assert 0 < se < 0.1
    assert abs(z(s, se, REF["tail_slope"], REF["tail_slope_se"])) < 3


def test_angle_of_repose_agrees_with_the_reference(pile400):
    res, v = pile400
    a, se = res.alpha_deg, float(v["alpha_deg_se"].data)
    assert 0 < se < 0.3
    assert abs(z(a, se, REF["alpha_deg"], REF["alpha_deg_se"])) < 3


def test_mohr_coulomb_is_violated_in_the_outer_region(pile400):
    """The outer region's MC ratio (weighted mean over its windows) lies above sin^2(alpha) by more than
    3 standard errors (its own and alpha's), and so does every outer window, within one of its errors."""
    res, v = pile400
    x, M = res.stats("stress").x, res.scene.rows
    mc, se = v["mc_ratio"].data[-1], v["mc_ratio_se"].data[-1]
    a = math.radians(res.alpha_deg)
    s2 = math.sin(a) ** 2
    s2_se = math.sin(2 * a) * math.radians(float(v["alpha_deg_se"].data))
    outer = (np.abs(x) > M / 2 + 20) & np.isfinite(mc) & (se > 0)
    assert outer.sum() >= 8
    w = 1 / se[outer] ** 2
    mean, mean_se = (mc[outer] * w).sum() / w.sum(), 1 / math.sqrt(w.sum())
    assert mean - s2 > 3 * math.hypot(mean_se, s2_se)
    assert np.all(mc[outer] > s2 - se[outer])


def test_arching_a_finite_weight_of_grains_carry_only_themselves(pile400):
    _, v = pile400
    arch, se = float(v["arching_weight"].data[-1]), float(v["arching_weight_se"].data[-1])
    assert arch > 5 * se > 0
    # the density P(f) on the first linear bin, 0 <= f < 0.1 (the fraction of sites there over the bin's
    # width 0.1), agrees with the reference: the arching plateau is a number, not a shape
    p0, p0_se = float(v["pf_linear"].data[-1][0]), float(v["pf_linear_se"].data[-1][0])
    assert abs(z(p0, p0_se, REF["pf_linear_0"], REF["pf_linear_0_se"])) < 3


def test_sigma_yy_is_flat_over_the_central_part_of_the_inner_region(pile400):
    """Over |x| <= 0.8 M/2 at depth 400: within the reference's spread (3.8% on 256 piles) plus three
    window errors of this 16-pile run."""
    res, v = pile400
    x, M = res.stats("stress").x, res.scene.rows
    syy, se = v["sigma_yy"].data[-1], v["sigma_yy_se"].data[-1]
    c = np.abs(x) <= 0.8 * M / 2
    dev = np.abs(syy[c] / syy[c].mean() - 1).max()
    noise = np.median(se[c] / syy[c])
    assert noise < 0.03
    assert dev < REF["sigma_yy_maxdev_q0.8"] + 3 * noise
