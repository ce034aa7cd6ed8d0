"""A sweep's file as a grid (granwarp/io/sweep_grid.py): one dimension per swept key, spelled one way
everywhere; open_result gives a DataTree whose root holds the shared variables over the grid, equal to
the single runs' files, and one node per sub-run, never padded with NaN; files of the flat layout that
granwarp 9e1b67d writes read the same way."""

import gzip
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

import granwarp as gw
from granwarp.core.errors import GranwarpError, SceneError
from granwarp.engine.ray import sweep_scenes
from granwarp.io.summary import write_sweep
from granwarp.scene import sweep_name

xr = pytest.importorskip("xarray")

BASE = 'name = "{name}"\nrows = 12\nruns = 2\n[observables]\nforce_distribution = true\n[sweep]\n'
FLAT = Path(__file__).parent / "data" / "flat-sweep.h5.gz"


def swept(tmp_path, name: str, sweep: str):
    """The sub-runs of a sweep (label, result, params) and its file."""
    s = gw.parse_scene(BASE.format(name=name) + sweep)
    runs = [(label, gw.simulate(sub, workers=1), p) for label, sub, p in sweep_scenes(s)]
    return runs, write_sweep(tmp_path / f"{name}.h5", runs)


def test_a_product_sweep_opens_as_a_grid_equal_to_the_single_runs_files(tmp_path):
    runs, path = swept(
        tmp_path, "grid", 'seed = [1, 2, 3]\nweight = [1.0, 2.0]\n"run.precision" = ["float64", "float32"]\n'
    )
    tree = gw.open_result(path)
    grid = tree.to_dataset()
    assert grid["sweep_group"].dims == ("sweep_seed", "sweep_weight", "sweep_run_precision")
    assert dict(grid["sweep_group"].sizes) == {"sweep_seed": 3, "sweep_weight": 2, "sweep_run_precision": 2}
    np.testing.assert_array_equal(grid["sweep_seed"], [1, 2, 3])
    np.testing.assert_array_equal(grid["sweep_weight"], [1.0, 2.0])
    assert list(grid["sweep_run_precision"].values) == ["float64", "float32"]
    assert grid["lambda"].dims == grid["sweep_group"].dims and grid["v_histogram"].dims[:3] == grid["sweep_group"].dims
    assert grid["v_histogram"].dtype.kind == "i"  # counts stay integers
    assert sorted(tree.children) == [label for label, _, _ in runs]
    for label, result, params in runs:
        single = gw.open_result(gw.write_summary(tmp_path / f"{label}.h5", result))
        at = grid.sel(params)
        assert at["sweep_group"].item() == label
        for v in grid.data_vars:
            np.testing.assert_array_equal(at[v].values, single[v].values, err_msg=f"{label} {v}")
        node = tree[label].to_dataset()
        assert set(node.data_vars) == set(single.data_vars)
        for v in single.data_vars:
            assert node[v].dtype == single[v].dtype, (label, v)
            np.testing.assert_array_equal(node[v].values, single[v].values, err_msg=f"{label} {v}")
        assert {k: node[k].item() for k in params} == params
    # every variable over coordinates that agree is on the grid: the floor's x (the positions the
    # bottom row's grains reach) differs from pile to pile, so floor_fy is per sub-run only
    assert {"lambda", "alpha_deg", "width_mean", "v_histogram", "pf_log"} <= set(grid.data_vars)


def test_a_rows_sweep_opens_without_nan_padding(tmp_path):
    runs, path = swept(tmp_path, "rows", 'rows = [10, 14]\n"angles.max_deg" = [50.0, 60.0]\n')
    tree = gw.open_result(path)
    grid = tree.to_dataset()
    assert grid["sweep_group"].dims == ("sweep_rows", "sweep_angles_max_deg")
    # lambda and alpha on the grid; the profiles over rows differ in length, each in its node
    lam = np.array([[r.lambda_ for _, r, _ in runs[:2]], [r.lambda_ for _, r, _ in runs[2:]]])
    np.testing.assert_array_equal(grid["lambda"], lam)
    assert "row" not in grid.dims and "width_mean" not in grid
    for label, result, params in runs:
        node = tree[label].to_dataset()
        assert node.sizes["row"] == params["sweep_rows"] and node.sizes["depth"] == 1
        assert not np.isnan(node["width_mean"]).any() and not np.isnan(node["floor_fy"]).any()
        assert node["v_histogram"].dtype.kind == "i"
        np.testing.assert_array_equal(node["width_mean"], result.variables()["width_mean"].data)


def test_swept_keys_are_spelled_one_way_in_the_file_and_the_api(tmp_path):
    runs, path = swept(tmp_path, "spelled", '"angles.max_deg" = [50.0, 60.0]\n"solver.tolerance" = [1e-12]\n')
    names = [sweep_name("angles.max_deg"), sweep_name("solver.tolerance")]
    assert names == ["sweep_angles_max_deg", "sweep_solver_tolerance"]
    assert all(list(p) == names for _, _, p in runs)
    with h5py.File(path, "r") as f:
        # the group names are fixed-length text: their last dimension is the characters'
        dims = [d.label or d[0].name.rsplit("/", 1)[-1] for d in f["sweep_group"].dims]
        assert dims == [*names, "sweep_group_strlen"]
        for label, _, _ in runs:
            assert [k for k in f[label].attrs if k.startswith("sweep_")] == names
        everything = []
        f.visititems(lambda name, obj: everything.extend([name, *obj.attrs]))
        assert not [n for n in everything + list(f.attrs) if n.startswith("sweep") and "." in n]
    tree = gw.open_result(path)
    assert set(names) <= set(tree.to_dataset().coords)


def test_the_flat_layout_of_9e1b67d_opens_as_the_same_grid(tmp_path):
    path = tmp_path / "flat.h5"
    with gzip.open(FLAT, "rb") as src, open(path, "wb") as out:
        shutil.copyfileobj(src, out)
    with h5py.File(path, "r") as f:
        assert f["sweep_group"].shape == (6,) and "sweep_angles.max_deg" in f["sweep_000"].attrs  # the flat layout
    tree = gw.open_result(path)
    grid = tree.to_dataset()
    assert grid["sweep_group"].dims == ("sweep_seed", "sweep_angles_max_deg")
    np.testing.assert_array_equal(grid["sweep_seed"], [1, 2, 3])
    np.testing.assert_array_equal(grid["sweep_angles_max_deg"], [50.0, 60.0])
    for label in tree.children:
        stored = xr.open_dataset(path, engine="h5netcdf", group=label).load()
        node = tree[label].to_dataset()
        point = {"sweep_seed": stored.attrs["sweep_seed"], "sweep_angles_max_deg": stored.attrs["sweep_angles.max_deg"]}
        assert grid.sel(point)["sweep_group"].item() == label
        assert float(grid["lambda"].sel(point)) == float(stored["lambda"])
        for v in stored.data_vars:
            np.testing.assert_array_equal(node[v].values, stored[v].values)
        assert (
            "sweep_angles.max_deg" not in node.attrs
            and node.attrs["sweep_angles_max_deg"] == point["sweep_angles_max_deg"]
        )


@pytest.mark.parametrize(
    "sweep, want",
    [("seed = [1, 2, 1]", "sweep.seed: the value 1 is given more than once"), ("weight = [1, 1.0]", "sweep.weight")],
)
def test_a_value_swept_twice_is_refused(sweep, want):
    with pytest.raises(SceneError, match="more than once") as e:
        gw.parse_scene(BASE.format(name="twice") + sweep + "\n")
    assert want in str(e.value)


def test_sub_runs_that_do_not_fill_the_grid_are_not_written(tmp_path):
    s = gw.parse_scene(BASE.format(name="part") + "seed = [1, 2]\nweight = [1.0, 2.0]\n")
    runs = [(label, gw.simulate(sub, workers=1), p) for label, sub, p in sweep_scenes(s)]
    with pytest.raises(GranwarpError, match=r"3 sub-runs are not every combination .*2 x 2 = 4"):
        write_sweep(tmp_path / "part.h5", runs[:3])
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "grid, want",
    [
        (["sweep_000", "sweep_000"], "sweep_group names 'sweep_000' twice"),
        (["sweep_000", "other"], "sweep_group names 'other' where its sweep_groups attribute does not"),
    ],
)
def test_a_grid_that_does_not_name_each_group_once_is_one_line(tmp_path, grid, want):
    _, path = swept(tmp_path, "crafted", "seed = [1, 2]\n")
    with h5py.File(path, "r+") as f:
        chars = np.zeros(f["sweep_group"].shape, dtype="S1")  # fixed-length text, one character a cell
        for i, name in enumerate(grid):
            chars[i, : len(name)] = list(name)
        f["sweep_group"][...] = chars
    with pytest.raises(GranwarpError, match=want) as e:
        gw.open_result(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)
