"""Results as xarray: Result.to_xarray() and open_result agree with the file, CF links and axes, units
that cf_xarray and pint read as granwarp's units, a sweep's file as a tree of its grid."""

import builtins

import numpy as np
import pytest

import granwarp as gw
from granwarp.core.errors import GranwarpError

xr = pytest.importorskip("xarray")

SCENE = """name = "xr"
rows = 40
runs = 4
[observables]
stress = true
window = 5
force_distribution = true
depths = [20, 40]
chains = true
network_piles = 1
"""


@pytest.fixture(scope="module")
def result():
    return gw.simulate(gw.parse_scene(SCENE))


def test_to_xarray_round_trips_through_the_file(result, tmp_path):
    ds = result.to_xarray(command_line="granwarp simulate xr")
    path = gw.write_summary(tmp_path / "xr.h5", result, command_line="granwarp simulate xr")
    back = gw.open_result(path)
    for d in (ds, back):
        d.attrs.pop("created")
    xr.testing.assert_identical(back, ds)
    # the values that belong to a dimension are its coordinate, in the Dataset as in the file
    assert set(ds.dims) <= set(ds.coords)
    np.testing.assert_array_equal(ds["x"], result.stats("floor").x)
    np.testing.assert_array_equal(ds["window"], result.stats("stress").x)
    assert ds["floor_fx"].dims == ("x",) and ds["net_V"].dims == ("site",)
    assert set(result.coords()) == set(ds.dims) - {"site"}


def test_errors_are_linked_and_coordinates_have_axes(result):
    ds = result.to_xarray()
    values = [n for n in ds.data_vars if f"{n}_se" in ds.data_vars]
    assert {"sigma_yy", "floor_fy", "lambda", "tail_slope", "pf_linear"} <= set(values)
    for n in values:
        assert ds[n].attrs["ancillary_variables"] == f"{n}_se"
    import cf_xarray  # noqa: F401

    assert ds.cf.get_associated_variable_names("sigma_yy")["ancillary_variables"] == ["sigma_yy_se"]
    # rows and depths count rows of the lattice: indexes, not a CF vertical coordinate (no axis Z,
    # which CF would want with a standard name of a dimensionless vertical coordinate)
    assert ds.cf.axes == {"X": ["window", "x"]}
    assert not {"axis", "positive"} & set(ds["depth"].attrs) and not {"axis", "positive"} & set(ds["row"].attrs)


def test_an_error_takes_the_standard_error_modifier_of_a_standard_name():
    from granwarp.engine.dataset import link_errors
    from granwarp.stats.variables import Var

    v = link_errors(
        {"t": Var(("x",), np.zeros(2), {"standard_name": "air_temperature"}), "t_se": Var(("x",), np.zeros(2), {})}
    )
    assert v["t_se"].attrs["standard_name"] == "air_temperature standard_error"


def test_lambda_se_beside_lambda(result):
    v = result.variables()
    assert result.lambda_ == float(v["lambda"].data) and result.lambda_se == float(v["lambda_se"].data)
    assert 0 < result.lambda_se < result.lambda_
    assert result.alpha_deg_se == float(v["alpha_deg_se"].data)


def test_units_read_through_cf_xarray_and_pint(result, tmp_path):
    """Forces in grain weights, lengths in grain diameters, stresses in grain weights per diameter: the
    file's granwarp_units parse in cf_xarray's UDUNITS registry once its `units_definitions` are
    defined, and none of them reads as a plain number."""
    from cf_xarray.units import units

    ds = gw.open_result(gw.write_summary(tmp_path / "u.h5", result))
    for line in ds.attrs["units_definitions"].splitlines():
        if line.split("=")[0].strip() not in units:
            units.define(line)
    assert gw.define_units() is units

    def unit(name):
        return units.Quantity(1.0, ds[name].attrs["granwarp_units"])

    weight, diameter = units.Quantity(1.0, "grain_weight"), units.Quantity(1.0, "grain_diameter")
    for name in ("floor_fy", "floor_fx_se", "net_V", "v_mean"):
        assert unit(name).dimensionality == weight.dimensionality, name
    for name in ("x", "window"):
        assert unit(name).dimensionality == diameter.dimensionality, name
    for name in ("sigma_yy", "sigma_xy_se"):
        assert unit(name).dimensionality == (weight / diameter).dimensionality, name
        assert not unit(name).dimensionless
    # a stress over a window of n diameters is a force: sum(sigma_yy) * n in grain weights
    n = float(ds["window"][1] - ds["window"][0])
    total = (units.Quantity(ds["sigma_yy"].values[-1], ds["sigma_yy"].attrs["granwarp_units"]) * n * diameter).to(
        "grain_weight"
    )
    assert total.sum().magnitude == pytest.approx(float(ds["sigma_yy"][-1].sum()) * n)
    assert unit("stress_ratio").dimensionless and unit("lambda").dimensionless
    assert all(ds[n].attrs["granwarp_units"] != "W" for n in ds.variables if "units" in ds[n].attrs)
    # the CF units are ones UDUNITS knows: "1" for the quantities in granwarp's units
    assert ds["floor_fy"].attrs["units"] == "1" and ds["alpha_deg"].attrs["units"] == "degree"


def test_xarray_reads_a_sweep_file_as_a_tree_of_its_grid(tmp_path):
    from granwarp.engine.ray import sweep_scenes
    from granwarp.io.summary import write_sweep

    s = gw.parse_scene('name = "sw"\nrows = 20\nruns = 2\n[sweep]\nrows = [20, 30]\n"angles.max_deg" = [50.0, 60.0]\n')
    runs = [(label, gw.simulate(sub), p) for label, sub, p in sweep_scenes(s)]
    path = write_sweep(tmp_path / "sw.h5", runs)
    tree = xr.open_datatree(path, engine="h5netcdf")
    assert sorted(tree.children) == [label for label, _, _ in runs]
    assert tree.ds["sweep_group"].dims == ("sweep_rows", "sweep_angles_max_deg")
    assert tree.ds["sweep_group"].values.tolist() == [["sweep_000", "sweep_001"], ["sweep_002", "sweep_003"]]
    np.testing.assert_array_equal(tree.ds["sweep_rows"], [20, 30])
    assert float(tree["sweep_002"].ds["lambda"]) == runs[2][1].lambda_
    assert tree["sweep_002"].ds.sizes["row"] == 30 and tree["sweep_002"].ds.attrs["sweep_angles_max_deg"] == 50.0


def test_without_xarray_one_clear_error(result, monkeypatch):
    real = builtins.__import__

    def no_xarray(name, *a, **k):
        if name == "xarray" or name.startswith("xarray."):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_xarray)
    with pytest.raises(GranwarpError, match=r"pip install 'granwarp\[xarray\]'"):
        result.to_xarray()


def test_response_and_comparison_files_open_with_the_same_scheme(tmp_path):
    """The other files granwarp writes: the same units, error links and axes as a summary, and a
    comparison's two models along `model` rather than q_-prefixed copies."""
    from cf_xarray.units import units

    from granwarp.workflows.compare import compare

    gw.define_units(units)
    text = (
        'name = "rs"\nrows = 20\nruns = 2\n[observables]\ndepths = [10, 20]\n'
        "[response]\nforces = [0.5]\nangle_deg = 0.0\ndepth = 3\nx = 0.0\n"
    )
    response = gw.open_result(
        gw.write_response(tmp_path / "rs-response.h5", gw.simulate_response(gw.parse_scene(text)))
    )
    vec, q, extra, coords, attrs = compare(
        gw.parse_scene('name = "c"\nrows = 30\nruns = 3\n[observables]\nwindow = 5\n')
    )
    comparison = gw.open_result(
        gw.write_summary(tmp_path / "c-compare.h5", vec, extra=extra, extra_coords=coords, extra_attrs=attrs)
    )
    allowed = {"dimensionless", "[time]", "[grain_weight]", "[grain_diameter]", "[grain_weight] / [grain_diameter]"}
    for ds in (response, comparison):
        for name in ds.variables:
            if name not in ("model_name",) and not name.endswith("_bounds"):
                assert str(units.Unit(ds[name].attrs["granwarp_units"]).dimensionality) in allowed, name
        for name in ds.data_vars:
            if f"{name}_se" in ds:
                assert ds[name].attrs["ancillary_variables"] == f"{name}_se", name
        assert ds["x"].attrs["axis"] == "X" and "axis" not in ds["depth"].attrs
    assert response["force"].attrs["granwarp_units"] == "grain_weight" and response.attrs["granwarp_file"] == "response"
    assert comparison.attrs["granwarp_file"] == "compare"
    np.testing.assert_array_equal(comparison["pf_linear"].sel(model="q").values, q.variables()["pf_linear"].data)
    np.testing.assert_array_equal(
        comparison["tail_slope"].sel(model="vector").values, vec.variables()["tail_slope"].data
    )
    # each model's floor on the joined x: its own values where its pile has a site
    floor = comparison["floor_fy"].sel(model="q")
    np.testing.assert_array_equal(floor.sel(x=q.stats("floor").x).values, q.variables()["floor_fy"].data)


def test_a_response_to_xarray_is_its_file(tmp_path):
    text = (
        'name = "rs"\nrows = 20\nruns = 2\n[observables]\ndepths = [10, 20]\n'
        "[response]\nforces = [0.5, 1.0]\nangle_deg = 0.0\ndepth = 3\nx = 0.0\n"
    )
    r = gw.simulate_response(gw.parse_scene(text))
    ds = r.to_xarray(command_line="granwarp response rs")
    back = gw.open_result(gw.write_response(tmp_path / "rs-response.h5", r, command_line="granwarp response rs"))
    for d in (ds, back):
        d.attrs.pop("created")
    xr.testing.assert_identical(back, ds)
    assert (
        ds["response_fy"].dims == ("force", "depth", "x")
        and ds["response_fy"].attrs["ancillary_variables"] == "response_fy_se"
    )
