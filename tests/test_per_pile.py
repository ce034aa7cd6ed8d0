"""Per-pile tables (observables.per_pile) and the resampling over piles (granwarp.stats.resample).

What they guard: each pile's rows are a pure function of (seed, pile) (the same in any batch size,
worker count and in a resumed checkpointed run); the rows sum to the merged accumulators; a jackknife
over them gives the summary's own standard errors, and a bootstrap reproduces the delta method's within
its own error; every statistic of a summary has its `_se` or is documented as exact.
"""

import json

import numpy as np
import pytest

from granwarp import bootstrap, jackknife, open_result
from granwarp.core.errors import SceneError
from granwarp.engine.ensemble import run_checkpointed, run_ensemble, shard_expected
from granwarp.engine.shard_data import ShardError, decode, encode
from granwarp.io.summary import load_summary, write_summary
from granwarp.observables.force_distribution import HIST_BINS
from granwarp.observables.piles import COARSE, SUM_NAMES, adjacent_correlation, mean_v, tail_slope
from granwarp.scene import parse_scene, result_key, scene_from_dict, scene_to_dict
from granwarp.stats.variables import error_note
from granwarp.workflows.report import errors_over_piles, report

RUNS = 64
SCENE = {
    "name": "per-pile",
    "rows": 24,
    "runs": RUNS,
    "seed": 7,
    "observables": {
        "per_pile": True,
        "force_distribution": True,
        "stress": True,
        "chains": True,
        "chain_factor": 2.0,
        "window": 1,
        "depths": [12, 24],
    },
    "run": {"batch": 7, "workers": 1},
}


def _scene(**run):
    d = json.loads(json.dumps(SCENE))
    d["run"].update(run)
    return scene_from_dict(d, source="test")


@pytest.fixture(scope="module")
def result():
    return run_ensemble(_scene())


@pytest.fixture(scope="module")
def table(result):
    return {n: np.asarray(v.data) for n, v in result.variables().items()}


def _pile_rows(res) -> dict:
    t = res.stats("piles")
    return {f: getattr(t, f) for f in t.state_fields}


def _same_rows(a, b):
    assert a.keys() == b.keys()
    for f in a:
        assert np.array_equal(a[f], b[f]), f  # bit for bit


# ---- the scene key -------------------------------------------------------------------------------


def test_per_pile_off_by_default_keeps_the_scene_and_its_key():
    """Mutation caught: per_pile on by default, or written into scene_to_dict at its default (every
    result key and checkpoint fingerprint would change)."""
    d = json.loads(json.dumps(SCENE))
    del d["observables"]["per_pile"]
    plain = scene_from_dict(d, source="test")
    assert "per_pile" not in scene_to_dict(plain)["observables"]
    assert not plain.plan().has("per_pile")
    d["observables"]["per_pile"] = False
    assert result_key(scene_from_dict(d, source="test")) == result_key(plain)
    assert result_key(_scene()) != result_key(plain)  # on: its checkpoints are not another run's


@pytest.mark.parametrize(("value", "shown"), [('"yes"', "'yes'"), ("1", "1"), ("[true]", "[True]")])
def test_per_pile_refused_when_not_a_boolean(value, shown):
    """Mutation caught: the key's type check dropped, or its message not naming it and what is allowed."""
    with pytest.raises(SceneError) as e:
        parse_scene(f'name = "x"\nrows = 4\n[observables]\nper_pile = {value}\n')
    assert f"observables.per_pile: must be true or false, got {shown}" in str(e.value)


# ---- the rows are a pile's own -----------------------------------------------------------------


def test_rows_identical_in_other_batches_and_workers(result):
    """Mutation caught: a pile's rows keyed by its place in the batch rather than its index."""
    other = run_ensemble(_scene(batch=3, workers=2))
    assert np.array_equal(result.stats("piles").ids, np.arange(RUNS))
    _same_rows(_pile_rows(result), _pile_rows(other))


def test_rows_identical_in_a_resumed_checkpointed_run(result, tmp_path):
    """A checkpointed run, one of its shards lost and solved again, the others loaded: the same rows.
    Mutation caught: a field missing from state_fields (lost on resume)."""
    scene = _scene()
    folder = tmp_path / "ck"
    first, ck, loaded = run_checkpointed(scene, folder=folder, shard_piles=24, log=lambda *_: None)
    assert loaded == 0
    ck.path(24, 48).unlink()
    again, _, loaded = run_checkpointed(scene, folder=folder, shard_piles=24, log=lambda *_: None)
    assert loaded == 2
    _same_rows(_pile_rows(result), _pile_rows(first))
    _same_rows(_pile_rows(result), _pile_rows(again))


def test_a_shard_whose_piles_are_not_its_own_is_refused(result):
    """Mutation caught: the check that a shard's pile rows are its piles, each once, dropped."""
    scene = _scene()
    part = run_ensemble(scene, piles=range(0, 8))
    want = shard_expected(scene, scene.plan(), 0, 8)
    assert np.array_equal(decode(encode(part), want).observables["piles"].ids, np.arange(8))
    part.stats("piles").ids[3] = 5
    with pytest.raises(ShardError, match="ids are not the piles 0 .. 7"):
        decode(encode(part), want)


# ---- the rows sum to the merged accumulators -------------------------------------------------------


def test_rows_sum_to_the_merged_accumulators(result, table):
    """To round-off (1e-12 relative). Mutation caught: a pile's floor or stress windows shifted by one,
    f_x and f_y swapped, a per-pile sum named for another column, the coarse bin of the histogram
    mapped wrong (its counts are compared exactly)."""
    c = result.coords()
    assert np.array_equal(table["pile_width"].mean(axis=0), table["width_mean"])
    # window = 1: each floor window holds one bottom-row site, window w the site at x in [w - 1/2, w + 1/2)
    w = np.floor(c["x"] + 0.5).astype(int)
    idx = w - int(c["pile_window"][0])
    for name in ("floor_fx", "floor_fy"):
        np.testing.assert_allclose(table["pile_" + name].mean(axis=0)[idx], table[name], rtol=1e-12, atol=1e-13)
    # stress windows: the same windows as the stress's own, by their centres
    at = np.searchsorted(c["pile_window"], c["window"])
    for comp in ("xx", "yy", "xy"):
        mean = table[f"pile_sigma_{comp}"].mean(axis=0)[:, at]
        np.testing.assert_allclose(mean, table[f"sigma_{comp}"], rtol=1e-12, atol=1e-13)
    # each named sum against the force distribution's own column (force_distribution.FORCE_SUMS)
    merged = result.stats("forces").sums.S1.value()
    for i, name in enumerate(("inner_sites", "v_sum", "v2_sum", "vv_sum", "pairs", "arching_sites")):
        np.testing.assert_allclose(table[f"pile_{name}"].sum(axis=0), merged[:, i], rtol=1e-13)
    sums = np.stack([table[f"pile_{n}"] for n in SUM_NAMES], axis=-1)
    np.testing.assert_allclose(mean_v(sums), table["v_mean"], rtol=1e-13)
    np.testing.assert_allclose(adjacent_correlation(sums), table["adjacent_correlation"], rtol=1e-10)
    np.testing.assert_allclose(
        table["pile_rolled"].sum(axis=0) / table["pile_width"].sum(axis=0), table["rolling_fraction"], rtol=1e-14
    )
    np.testing.assert_allclose(table["pile_chain_bonds"].mean(axis=0), table["chain_bonds"], rtol=1e-14)
    np.testing.assert_allclose(table["pile_chain_bonds_inner"].mean(axis=0), table["chain_bonds_inner"], rtol=1e-14)
    fine = table["v_histogram"]
    coarse = np.concatenate(
        [fine[:, :1], fine[:, 1:-1].reshape(len(fine), HIST_BINS // COARSE, COARSE).sum(axis=-1), fine[:, -1:]], axis=1
    )
    assert np.array_equal(table["pile_v_histogram"].sum(axis=0), coarse)


def test_tail_slope_from_the_coarse_counts_is_the_files(result, table):
    """The tail refit from the per-pile counts (16 bins per octave) agrees with the file's fine-binned
    fit within what the coarse bins lose: where in its bin each tail site lies. That moves the mean
    excess by about (bin width / sqrt(12)) / sqrt(n) for n tail sites, a bin being 2^(1/16) - 1 = 4.4%
    of f near f0 + 1 / s: allowed three times that, relative to 1 / s. Mutation caught: the bin edges
    off by a slot. (At these sizes the point mass W / <V> lies below f0 and the overflow slot is
    empty, so leaving either out of the refit changes nothing here.)"""
    sums = np.stack([table[f"pile_{n}"] for n in SUM_NAMES], axis=-1)
    f0 = result.scene.option("tail_from")
    got = tail_slope(table["pile_v_histogram"], sums, table["v_scale"], 1.0, f0)
    s, n = table["tail_slope"], table["tail_samples"]
    width = (2 ** (1 / 16) - 1) * (f0 + 1 / s)
    allowed = 3 * s * width / np.sqrt(12 * n)
    assert np.all(np.abs(got / s - 1) <= allowed), (got, s, allowed)


# ---- resampling over piles -----------------------------------------------------------------------


def test_jackknife_of_a_mean_is_the_files_standard_error(result, table):
    """The leave-one-out jackknife of a mean over piles is sqrt(var / (n - 1)) exactly, as the summary's
    Moments.stderr, and the floor occupancy's binomial error: equal to round-off (1e-10). Mutation
    caught: the jackknife's (g - 1) / g factor, the summary's n - 1 changed to n, the occupancy's
    p (1 - p) / (n - 1) changed."""
    jk = jackknife(lambda w: w.mean(axis=0), table["pile_width"])
    np.testing.assert_allclose(jk.se, table["width_mean_se"], rtol=1e-10, atol=1e-14)
    jk = jackknife(lambda f: f.mean(axis=0), table["pile_floor_fy"])
    np.testing.assert_allclose(jk.value, table["pile_floor_fy"].mean(axis=0))
    present = (table["pile_floor_fy"] > 0).astype(float)  # window = 1: a site's f_y is its V >= W
    occ = jackknife(lambda p: p.mean(axis=0), present)
    idx = np.floor(result.coords()["x"] + 0.5).astype(int) - int(result.coords()["pile_window"][0])
    np.testing.assert_allclose(occ.value[idx], table["floor_occupancy"], rtol=1e-14)
    np.testing.assert_allclose(occ.se[idx], table["floor_occupancy_se"], rtol=1e-10, atol=1e-14)
    lam = jackknife(lambda w: 24 / w.mean(), table["pile_width_bottom"])
    np.testing.assert_allclose(lam.value, table["lambda"], rtol=1e-14)


def _delta_cases(result, table):
    """(name, file value, its se, statistic, per-pile arrays) of the delta-method errors a bootstrap checks:
    the stress ratio and the MC ratio at every window of the bottom row."""
    sums = np.stack([table[f"pile_{n}"] for n in SUM_NAMES], axis=-1)
    c = result.coords()
    at = np.searchsorted(c["pile_window"], c["window"])
    sig = np.stack([table[f"pile_sigma_{k}"][:, -1, at] for k in ("xx", "yy", "xy")], axis=-1)
    widths, rolled = table["pile_width"], table["pile_rolled"]
    inner = np.minimum(np.arange(1, 25), widths)
    chains = np.stack([table["pile_chain_bonds"].sum(axis=1), table["pile_chain_bonds_inner"].sum(axis=1)], axis=-1)
    return [
        ("rolling_fraction", table["rolling_fraction"], table["rolling_fraction_se"], _fraction, (rolled, widths)),
        ("chain_inner_fraction", table["chain_inner_fraction"], table["chain_inner_fraction_se"], _chains, (chains,)),
        ("inner_site_fraction", table["inner_site_fraction"], table["inner_site_fraction_se"], _inner, (inner, widths)),
        ("lambda", table["lambda"], table["lambda_se"], lambda w: 24 / w.mean(), table["pile_width_bottom"]),
        ("v_mean", table["v_mean"], table["v_mean_se"], mean_v, sums),
        (
            "adjacent_correlation",
            table["adjacent_correlation"],
            table["adjacent_correlation_se"],
            adjacent_correlation,
            sums,
        ),
        (
            "stress_ratio",
            table["stress_ratio"][-1],
            table["stress_ratio_se"][-1],
            lambda s: _ratio(s.mean(axis=0)),
            sig,
        ),
        ("mc_ratio", table["mc_ratio"][-1], table["mc_ratio_se"][-1], lambda s: _mc(s.mean(axis=0)), sig),
    ]


def _fraction(a, b):
    return a.sum(axis=0) / b.sum(axis=0)


def _chains(c):
    return c[:, 1].sum() / c[:, 0].sum()


def _inner(inner, widths):
    return inner.sum() / widths.sum()


def _ratio(m):
    return m[..., 0] / m[..., 1]


def _mc(m):
    return ((m[..., 0] - m[..., 1]) ** 2 + 4 * m[..., 2] ** 2) / (m[..., 0] + m[..., 1]) ** 2


def test_bootstrap_reproduces_the_delta_method_errors(result, table):
    """A bootstrap over the per-pile rows (2000 resamples of 64 piles) gives the file's delta-method
    standard errors of lambda, <V>, the adjacent correlation, the chain and inner-site fractions, and
    the rolling fraction of each row, sigma_xx/sigma_yy and the MC ratio of each window where they
    stand 5 errors above zero, within their own error: three times the
    bootstrap's Monte Carlo error, sd * sqrt((kurtosis - 1) / (4 B)) from its replicates (about 1.6%),
    plus what the delta method, linear in the means, leaves out: 1 / n for the resampled estimate, and
    2 (se / value)^2 for the curvature of a ratio (at most 8% at 5 errors). Where the MC ratio is within
    a few errors of its minimum 0 (the axis) the linear method fails: the bootstrap's error is up to 9
    times the file's there (docs/outputs.md, benchmarks/mc_error_axis.py). Mutation caught: a delta-method gradient or covariance
    wrong by 15% or more (the covariance scaled by 0.8 for the MC ratio, 0.75 for the force
    distribution's ratios), the inner-site fraction's error taken of its inverse, a per-pile column that is not what the
    merged statistic sums. (Dropping the covariance of a fraction's numerator and denominator is not
    caught: rows' widths vary too little from pile to pile for it to matter here.)"""
    with np.errstate(divide="ignore", invalid="ignore"):
        for name, value, file_se, stat, rows in _delta_cases(result, table):
            bs = bootstrap(stat, *(rows if isinstance(rows, tuple) else (rows,)), resamples=2000, seed=1)
            reps = bs.replicates - bs.replicates.mean(axis=0)
            kurt = np.mean(reps**4, axis=0) / np.mean(reps**2, axis=0) ** 2
            tol = 3 * np.sqrt((kurt - 1) / (4 * len(reps))) + 1 / RUNS + 2 * (file_se / value) ** 2
            rel = np.abs(bs.se / file_se - 1)
            check = np.abs(value) > 5 * file_se
            assert check.sum() >= min(np.size(check), 5), name
            assert np.all(rel[check] <= tol[check]), f"{name}: bootstrap/file - 1 = {rel[check]}, allowed {tol[check]}"


def test_resampling_refuses_arrays_of_other_piles():
    """Mutation caught: arrays of different pile counts zipped silently."""
    with pytest.raises(ValueError, match="one common first axis"):
        jackknife(lambda a, b: a.mean() + b.mean(), np.ones(4), np.ones(5))
    with pytest.raises(ValueError, match="groups must be between 2"):
        jackknife(np.mean, np.ones(4), groups=9)


# ---- the file, open_result and the report -----------------------------------------------------------


def test_file_has_a_pile_dimension_and_the_report_uses_it(result, tmp_path):
    """open_result gives the per-pile tables along `pile`; the report's tail-slope error is the jackknife
    over them (not s / sqrt(n)), its MC ratio's error the bootstrap, and it draws with them. Mutation
    caught: errors_over_piles keeping the file's error."""
    path = write_summary(tmp_path / "p.h5", result)
    ds = open_result(path)
    assert ds["pile_lambda"].dims == ("pile",)
    assert ds["pile_v_histogram"].dims == ("pile", "depth", "v_coarse")
    assert np.array_equal(ds["pile"].values, np.arange(RUNS))
    s = load_summary(path)
    v = errors_over_piles(s["vars"], s["attrs"])
    sums = np.stack([s["vars"][f"pile_{n}"] for n in SUM_NAMES], axis=-1)
    f0 = result.scene.option("tail_from")
    jk = jackknife(lambda h, m: tail_slope(h, m, s["vars"]["v_scale"], 1.0, f0), s["vars"]["pile_v_histogram"], sums)
    np.testing.assert_allclose(v["tail_slope_se"], jk.se, rtol=1e-12)
    assert not np.allclose(v["tail_slope_se"], s["vars"]["tail_slope_se"], rtol=0.01)
    # the MC ratio's error: a bootstrap of the MC ratio of the mean stresses, where the file has one
    vv = s["vars"]
    at = np.searchsorted(vv["pile_window"], vv["window"])
    sig = np.stack([vv[f"pile_sigma_{k}"][..., at] for k in ("xx", "yy", "xy")], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        bs = bootstrap(lambda x: _mc(x.mean(axis=0)), sig, resamples=500, seed=0)
    ok = np.isfinite(vv["mc_ratio_se"])
    np.testing.assert_allclose(v["mc_ratio_se"][ok], bs.se[ok], rtol=1e-12)
    assert np.isnan(v["mc_ratio_se"][~ok]).all()
    plain = {k: x for k, x in s["vars"].items() if not k.startswith("pile")}
    assert errors_over_piles(plain, s["attrs"]) is plain
    written, _ = report(path, tmp_path / "figures")
    assert {"fig4_pf.png", "fig6_mohr_coulomb.png"} <= {p.name for p in written}


def test_every_statistic_has_its_error_or_is_exact(table):
    """Every variable of a run with every observable on has `<name>_se` or a row of stats.variables.EXACT,
    and docs/outputs.md lists those rows. Mutation caught: a new statistic without its error or note, a
    row of the table the docs do not list."""
    from pathlib import Path

    from granwarp.stats.variables import EXACT

    missing = [n for n in table if not n.endswith("_se") and n + "_se" not in table and error_note(n) is None]
    assert not missing
    docs = (Path(__file__).parent.parent / "docs" / "outputs.md").read_text()
    assert all(f"`{name}`" in docs for name in EXACT)


def test_a_layers_windows_tile_its_period():
    """In a periodic layer the windows tile the width (the one at x = W holds x near 0, as the stress's):
    each pile's floor windows carry its whole weight, rows x width x W, to round-off, and its stress
    windows average to the file's. Mutation caught: the window at x = W not wrapped to x = 0."""
    d = {
        "name": "layer",
        "geometry": "layer",
        "rows": 16,
        "runs": 10,
        "layer": {"width": 12},
        "observables": {"per_pile": True, "stress": True, "window": 3},
        "run": {"batch": 4, "workers": 1},
    }
    res = run_ensemble(scene_from_dict(d, source="test"))
    v = {n: np.asarray(x.data) for n, x in res.variables().items()}
    c = res.coords()
    assert np.array_equal(c["pile_window"], c["window"])
    np.testing.assert_allclose(v["pile_floor_fy"].sum(axis=1) * 3, 16 * 12, rtol=1e-13)
    np.testing.assert_allclose(v["pile_floor_fx"].sum(axis=1), 0, atol=1e-12)
    # window w holds x in [(w - 1/2) 3, (w + 1/2) 3), modulo the width 12: the file's floor bins so grouped
    w = np.floor((c["x"] + 1.5) / 3).astype(int) % 4
    expected = np.array([v["floor_fy"][w == i].sum() / 3 for i in range(4)])
    np.testing.assert_allclose(v["pile_floor_fy"].mean(axis=0), expected, rtol=1e-12)
    np.testing.assert_allclose(v["pile_sigma_yy"].mean(axis=0), v["sigma_yy"], rtol=1e-12)
