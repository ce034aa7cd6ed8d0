"""Files any CF tool reads: the CF checker (cfchecks) accepts every kind of file granwarp writes with no
error and no warning; pint reads every variable of every kind in its right unit (a force in grain
weights, a length in grain diameters, a stress in grain weights per diameter); every variable has its
row in the table of granwarp/stats/variables.py; files written before granwarp_units still read."""

import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from every_file import KINDS, write_every_kind

import granwarp as gw
from granwarp.stats.variables import meaning

xr = pytest.importorskip("xarray")
pytest.importorskip("pint_xarray")
h5py = pytest.importorskip("h5py")

# what each variable is, said here apart from the table: a variable not named is a plain number, an
# angle (degree) or a time (s). A NAME_se, NAME_spread, NAME_fit_A or rows_NAME is NAME's unit.
FORCES = {
    "floor_fx", "floor_fy", "floor_v", "v_mean", "v_scale", "force", "response_fy", "response_fx",
    "response_total_fy", "response_total_fx", *(f"net_{n}" for n in ("V", "Ax", "f1", "f2", "R", "L")),
}  # fmt: skip
LENGTHS = {
    "x", "window", "response_centre", "response_width", "response_peak_left", "response_peak_right",
    "response_peak_separation", "response_half_distance",
}  # fmt: skip
STRESSES = {"sigma_xx", "sigma_yy", "sigma_xy", "fpa_sigma_xx", "fpa_sigma_yy", "fpa_sigma_xy"}
ANGLES = {"alpha_deg", "fpa_principal_angle_deg", "principal_angle_deg"}
TIMES = {"seconds", "tolerance_seconds", "rows_seconds_per_pile"}


def _base(name: str) -> str:
    for suffix in ("_se", "_spread", "_fit_A"):
        if name.endswith(suffix):
            return _base(name[: -len(suffix)])
    return name


def expected_dimensionality(name: str, units) -> object:
    base = _base(name)
    if base.startswith("response_") and base.endswith("_spread"):
        base = base[: -len("_spread")]
    if base in FORCES:
        return units.Unit("grain_weight").dimensionality
    if base in LENGTHS:
        return units.Unit("grain_diameter").dimensionality
    if base in STRESSES:
        return (units.Unit("grain_weight") / units.Unit("grain_diameter")).dimensionality
    if base in ANGLES:
        return units.Unit("degree").dimensionality
    if base in TIMES:
        return units.Unit("s").dimensionality
    return units.Unit("1").dimensionality


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return write_every_kind(tmp_path_factory.mktemp("every-kind"))


def _datasets(path):
    """name -> h5py Dataset of every variable in a file (sub-groups included), without the netCDF
    dimensions that are not variables (a text's `_strlen`)."""
    found = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and not str(obj.attrs.get("NAME", b"")).startswith("b'This is a netCDF"):
                found.setdefault(name.rsplit("/", 1)[-1], dict(obj.attrs))

        f.visititems(visit)
    return found


def _cfchecks():
    """The command that runs cfchecks, or a skip saying what is missing."""
    try:
        import cfchecker.cfchecks  # noqa: F401  (loads the UDUNITS-2 library through cfunits)
    except ImportError:
        pytest.skip("cfchecker is not installed (pip install 'granwarp[cf]')")
    except (OSError, FileNotFoundError) as e:
        pytest.skip(f"cfchecker cannot load UDUNITS-2 (apt-get install libudunits2-0 libudunits2-data): {e}")
    return [sys.executable, "-c", "import sys; from cfchecker.cfchecks import main; sys.exit(main())"]


def _tables(folder):
    """Standard name, area type and region tables for cfchecks, which would fetch them from the web:
    empty ones. granwarp's files name no standard_name, area_type or region
    (test_no_standard_names_to_look_up), so an empty table hides nothing; one named would be an error."""
    paths = {}
    for flag, body in (("-s", "last_modified"), ("-a", "date"), ("-r", "date")):
        p = folder / f"table{flag}.xml"
        p.write_text(f'<?xml version="1.0"?>\n<table><version_number>0</version_number><{body}>0</{body}></table>\n')
        paths[flag] = str(p)
    return [a for flag, p in paths.items() for a in (flag, p)]


@pytest.mark.parametrize("kind", KINDS)
def test_cfchecks_accepts_every_kind_of_file(files, kind, tmp_path):
    command = _cfchecks()
    nc = tmp_path / f"{kind}.nc"  # cfchecks wants the .nc suffix
    shutil.copyfile(files[kind], nc)
    out = subprocess.run(
        [*command, "-v", "1.8", *_tables(tmp_path), str(nc)], capture_output=True, text=True, timeout=300
    )
    text = out.stdout + out.stderr
    counts = {k: int(v) for k, v in re.findall(r"^(ERRORS detected|WARNINGS given): (\d+)", text, re.MULTILINE)}
    assert counts == {"ERRORS detected": 0, "WARNINGS given": 0}, text[-4000:]


def test_auxiliary_coordinates_are_named_by_the_variables_not_the_root(files):
    """CF names a label in the `coordinates` attribute of each variable along it; a file-level one is
    not CF's (cfchecks says so only as information)."""
    for kind, path in files.items():
        with h5py.File(path, "r") as f:
            assert "coordinates" not in f.attrs, kind
    with h5py.File(files["compare"], "r") as f:
        assert f["pf_linear"].attrs["coordinates"] == "model_name" and f["model_name"].dtype == np.dtype("S1")


def test_no_standard_names_to_look_up(files):
    for kind, path in files.items():
        for name, attrs in _datasets(path).items():
            assert not {"standard_name", "area_type", "region"} & set(attrs), (kind, name)


def test_every_variable_is_in_the_table_with_a_short_name(files):
    for kind, path in files.items():
        for name, attrs in _datasets(path).items():
            m = meaning(name)
            assert m is not None, f"{kind}: {name} has no row in granwarp/stats/variables.py"
            assert attrs["long_name"] == m.long_name and len(m.long_name) <= 40, (kind, name)
            assert "description" in attrs, (kind, name)
            if name.endswith("_bounds") or attrs.get("_Encoding"):
                assert "units" not in attrs, (kind, name)  # CF bounds take their coordinate's; text has none
            assert ("units" in attrs) == (m.units is not None), (kind, name)
            assert attrs.get("units", "1") in ("1", "degree", "s"), (kind, name)  # units UDUNITS parses


def test_pint_reads_every_variable_of_every_kind_in_its_unit(files):
    """Over every variable (coordinates too) of every kind, through the file and gw.quantify: the
    dimension said above, apart from the table."""
    units = gw.define_units()
    seen = set()
    for kind, path in files.items():
        if kind == "sweep_group":
            continue
        q = gw.quantify(gw.open_result(path))
        nodes = [n.to_dataset() for n in q.subtree] if hasattr(q, "subtree") else [q]  # a sweep's DataTree
        for q, name in [(node, name) for node in nodes for name in node.variables]:
            if q[name].dtype.kind in "OUS":
                continue  # text
            unit = q[name].pint.units
            assert unit is not None, (kind, name)
            assert unit.dimensionality == expected_dimensionality(str(name), units), (kind, name, unit)
            seen.add(str(name))
    assert {"floor_fy", "net_V", "sigma_yy", "x", "response_width", "force", "tail_samples"} <= seen


def test_the_study_file_gives_a_stress_and_a_load(files):
    """sigma_yy and v_mean of the accuracy study, their errors and fitted A: a stress and a load; the
    deviations relative numbers."""
    units = gw.define_units()
    q = gw.quantify(gw.open_result(files["study"]))
    for name in ("sigma_yy", "sigma_yy_se", "sigma_yy_fit_A"):
        assert q[name].pint.units == units.grain_weight / units.grain_diameter, name
    for name in ("v_mean", "v_mean_se", "v_mean_fit_A"):
        assert q[name].pint.units == units.grain_weight, name
    assert q["sigma_yy_float32_deviation"].pint.units == units.dimensionless
    assert q["seconds"].pint.units == units.s and q["lambda"].pint.units == units.dimensionless


def test_a_stress_times_a_length_is_a_force(files):
    """pint does arithmetic in granwarp's units: sigma_yy summed over windows of 5 diameters (the
    scene's window) is a force in grain weights, its magnitude 5 sum(sigma_yy)."""
    units = gw.define_units()
    q = gw.quantify(gw.open_result(files["summary"]))
    s = q["sigma_yy"].isel(depth=-1).fillna(0).sum()
    total = (s * (5 * units.grain_diameter)).pint.to("grain_weight")
    assert total.pint.units == units.grain_weight
    assert float(total.pint.magnitude) == pytest.approx(5 * float(s.pint.magnitude)) and float(s.pint.magnitude) > 0


def _as_written_before(path, out):
    """A copy of a file in the attributes granwarp wrote before granwarp_units: `units` the pint unit
    itself ("grain_weight"), no granwarp_units, no description."""
    shutil.copyfile(path, out)
    with h5py.File(out, "r+") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and "granwarp_units" in obj.attrs:
                obj.attrs["units"] = obj.attrs.pop("granwarp_units")
                obj.attrs.pop("description", None)

        f.visititems(visit)
    return out


def test_files_written_before_granwarp_units_read_in_the_same_units(files, tmp_path):
    for kind in ("summary", "response", "study"):
        new = gw.quantify(gw.open_result(files[kind]))
        old = gw.quantify(gw.open_result(_as_written_before(files[kind], tmp_path / f"{kind}.h5")))
        for name in new.variables:
            if new[name].dtype.kind not in "OUS":
                assert old[name].pint.units == new[name].pint.units, (kind, name)
                np.testing.assert_array_equal(old[name].pint.magnitude, new[name].pint.magnitude)


def test_a_study_file_that_called_its_stress_a_number_reads_as_a_stress(files, tmp_path):
    """A study written when sigma_yy and v_mean carried units "1": the table gives their units."""
    old = _as_written_before(files["study"], tmp_path / "study.h5")
    with h5py.File(old, "r+") as f:
        for name in ("sigma_yy", "sigma_yy_se", "v_mean", "v_mean_fit_A"):
            f[name].attrs["units"] = "1"
    q = gw.quantify(gw.open_result(old))
    units = gw.define_units()
    assert q["sigma_yy"].pint.units.dimensionality == (units.grain_weight / units.grain_diameter).dimensionality
    assert q["v_mean_fit_A"].pint.units == units.grain_weight


def test_the_variables_page_describes_every_variable_of_every_kind(files):
    """docs/variables.md is generated from the table: each variable of each kind is there under its
    own name, or under its family's (PART_fit_A), or as NAME_se under NAME."""
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent.parent / "docs" / "_ext"))
    import granwarp_docs

    page = granwarp_docs.variables_md()
    for kind, path in files.items():
        for name in _datasets(path):
            entry = granwarp_docs._base_name(name)
            assert f"| `{entry}` |" in page, (kind, name, entry)
    for name in ("site_balance_max", "tail_samples", "f_linear_bounds", "f_log_bounds"):
        assert f"| `{name}` |" in page
