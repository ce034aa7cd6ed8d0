"""Accuracy and cost: runs to a target error, and the study command on a tiny scene."""

import math

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app
from granwarp.workflows.study import OBSERVABLES, scalar, target_run

from conftest import assert_same_summary

TINY = """name = "tiny-study"
rows = 40
runs = 8
seed = 3
[observables]
stress = true
window = 5
force_distribution = true
"""


def test_target_run_stops_at_the_first_batch_below_the_target():
    s = gw.parse_scene(TINY)
    tr = target_run(s, 1e-9, "lambda", max_piles=12, batch=4)  # unreachable: spends the budget
    assert not tr.reached and "budget of 12 piles" in tr.reason
    hist = tr.history
    assert [h[0] for h in hist] == [4, 8, 12]
    rel = [abs(h[2] / h[1]) for h in hist]
    # a target between the errors after 8 and after 4 piles stops at exactly 8 (if the error fell)
    if rel[1] < rel[0]:
        target = 0.5 * (rel[0] + rel[1])
        tr2 = target_run(s, target, "lambda", batch=4)
        assert tr2.reached and tr2.result.n_piles == 8
    # and the adaptive result is the fixed-size run of the same piles
    fixed = gw.simulate(s, runs=12, batch=4, workers=1)
    assert_same_summary(tr.result, fixed)


def test_every_scalar_observable_has_a_value_and_error():
    res = gw.simulate(gw.parse_scene(TINY))
    for name in OBSERVABLES:
        v, se = scalar(res, name)
        assert math.isfinite(v) and 0 < se < abs(v), name
    with pytest.raises(gw.GranwarpError, match="--observable: 'nope' is not one of"):
        scalar(res, "nope")


def test_target_error_from_the_cli(tmp_path):
    scene = tmp_path / "t.toml"
    scene.write_text(TINY)
    r = CliRunner().invoke(
        app, ["simulate", str(scene), "--out", str(tmp_path), "--target-error", "0.5", "--observable", "sigma_yy", "-q"]
    )
    assert r.exit_code == 0, r.output
    assert "target: relative error" in r.stdout and (tmp_path / "tiny-study.h5").exists()
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path), "--target-error", "2"])
    assert r.exit_code == 2 and "--target-error: must be between 0 and 1" in r.stderr


def test_study_command_writes_its_files(tmp_path):
    r = CliRunner().invoke(
        app,
        ["study", "accuracy", "--rows", "40", "--sizes", "4,8", "--tolerances", "1e-12,1e-6", "--out", str(tmp_path)],
    )
    assert r.exit_code == 0, r.output
    assert "ensemble size" in r.stdout and "float32 against float64" in r.stdout and "depth" in r.stdout
    ds = xr.open_dataset(tmp_path / "study-quick-accuracy.h5", engine="h5netcdf")
    assert list(ds["piles"].values) == [4, 8] and list(ds["tolerance"].values) == [1e-12, 1e-6]
    assert float(ds["lambda_tolerance_deviation"][0]) == 0.0
    assert np.all(ds["seconds"].values > 0)
    # one naming scheme: a value and its `_se`, linked; `rows` a pile's rows, not a measured depth
    assert ds["lambda"].dims == ("piles",) and ds["lambda"].attrs["ancillary_variables"] == "lambda_se"
    assert "depth" not in ds.dims and ds["rows_lambda"].dims == ("rows",) and "rows_lambda_se" in ds
    assert not [n for n in ds.variables if "_stderr" in n or n.endswith("_value")]
    # each observable in the units the summary gives it: a load in W, a stress in W per grain
    # (CF units "1", the unit in granwarp_units; tests/test_cf.py reads them through pint)
    assert ds["v_mean"].attrs["granwarp_units"] == ds["v_mean_se"].attrs["granwarp_units"] == "grain_weight"
    assert ds["sigma_yy"].attrs["granwarp_units"] == "grain_weight grain_diameter-1"
    assert ds["lambda"].attrs["granwarp_units"] == ds["mc_outer"].attrs["granwarp_units"] == "1"
    assert ds["v_mean_float32_deviation"].attrs["granwarp_units"] == "1" == ds["sigma_yy"].attrs["units"]
    ds.close()
    assert (tmp_path / "study-quick-accuracy-report" / "accuracy.png").exists()
    r = CliRunner().invoke(app, ["study", "accuracy", "--sizes", "1,x"])
    assert r.exit_code == 2 and "--sizes" in r.stderr
