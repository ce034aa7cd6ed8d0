"""benchmarks/caveats.py, the measures and verdicts of docs/caveats.md: the verdict rule on groups made
up for it, pooling that reproduces one summary from copies of it, and the apex dip of the FPA wedge
against its closed form (SPEC section 6)."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def caveats():
    spec = importlib.util.spec_from_file_location("caveats", ROOT / "benchmarks" / "caveats.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["caveats"] = module
    spec.loader.exec_module(module)
    return module


def measured(caveats, name: str, values) -> object:
    c = caveats.BY_NAME[name]
    values = np.asarray(values, dtype=np.float64)
    return caveats.Measured(c, len(values), 32 * len(values), 2000, {"m": values}, {"m": float(values.mean())})


def test_verdict_rule_pairs_the_groups_and_says_not_shown_when_too_noisy(caveats):
    rng = np.random.default_rng(1)
    common = rng.normal(0, 1.0, 8)  # what the groups' shared seeds give both configurations
    base = measured(caveats, "baseline", 5 + common)
    # a shift of 0.05 on top of the common noise: the paired differences see it (the groups' own
    # spreads, 1.0 / sqrt(8) each, would hide it)
    shifted = measured(caveats, "reangle-0.30", 5 + common + 0.05 + rng.normal(0, 0.001, 8))
    d, e, say = caveats.verdict(shifted, base, "m", resolution=0.02)
    assert say.startswith("changes by +0.05") and abs(d - 0.05) < 0.002 and e < 0.001
    same = measured(caveats, "reangle-0.30", 5 + common + rng.normal(0, 0.001, 8))
    assert caveats.verdict(same, base, "m", resolution=0.02)[2] == "survives"
    noisy = measured(caveats, "reangle-0.30", 5 + common + rng.normal(0, 0.05, 8))
    d, e, say = caveats.verdict(noisy, base, "m", resolution=0.02)
    assert abs(d) <= 3 * e and say.startswith("not shown (3 errors")
    few = measured(caveats, "reangle-0.30", [5.0, 5.1])
    assert caveats.verdict(few, base, "m", resolution=0.02)[2].startswith("not shown (fewer than 3")


@pytest.fixture(scope="module")
def groups(caveats, tmp_path_factory):
    root = tmp_path_factory.mktemp("caveats")
    caveats.run(root, [caveats.BY_NAME["baseline"]], groups=2, rows=400, runs=3)
    return root, caveats.measure_config(root, caveats.BY_NAME["baseline"])


def test_groups_have_their_own_seeds_and_a_second_run_skips_them(caveats, groups, capsys):
    root, m = groups
    assert (m.groups, m.piles, m.rows) == (2, 6, 400)
    assert m.per_group["alpha_deg"][0] != m.per_group["alpha_deg"][1]
    caveats.run(root, [caveats.BY_NAME["baseline"]], groups=2, rows=400, runs=3)
    assert capsys.readouterr().out.count("exists, skipped") == 2


def test_pooling_copies_of_one_summary_gives_its_measures(caveats, groups):
    """Averages over equal groups, lambda from the pooled width, the tail slope from pooled samples
    and excess, the chain share from pooled counts: G copies of one group are that group."""
    from granwarp.io.summary import load_summary

    root, _ = groups
    s = load_summary(str(caveats.summary_path(root, caveats.BY_NAME["baseline"], 1)))
    v, rows, theta = s["vars"], int(s["attrs"]["rows"]), float(s["attrs"]["theta_mean_rad"])
    one = caveats.measures(v, rows, theta)
    many = caveats.measures(caveats.pooled([v, v, v]), rows, theta)
    assert one.keys() == many.keys()
    for k in one:
        assert many[k] == pytest.approx(one[k], rel=1e-12, abs=1e-12, nan_ok=True), k


def test_the_wedge_dip_is_the_closed_form_minimum_at_the_apex(caveats, monkeypatch):
    """FPA inner sigma_zz = rho g [(1 - s) H + 2 t s |x|]: lowest at the apex, highest at |x| = k H, so
    in narrow windows the dip against the largest window is 1 - (1 - s) / ((1 - s) + 2 t s k)."""
    from granwarp.workflows.fpa import wedge_for_lattice

    monkeypatch.setattr(caveats, "DIP_WINDOW", 2)
    rows, theta, alpha = 2000, math.pi / 4, math.radians(29.2)
    x = np.arange(-1900.0, 1901.0, 1.0)
    fyy, _, _ = wedge_for_lattice(x, rows, theta, alpha, 1000.0)
    _, by_max = caveats.dips(x, fyy, rows)
    s, t, c = math.sin(alpha), math.tan(alpha), math.cos(alpha)
    closed = 1 - (1 - s) / ((1 - s) + 2 * t * s * (1 - s) / c)
    assert by_max == pytest.approx(closed, abs=2e-3)
    flat = np.where(np.abs(x) < rows / 2, 1.0, 0.0)
    assert caveats.dips(x, flat, rows) == pytest.approx((0.0, 0.0), abs=1e-12)
