"""The `granwarp` command through typer's CliRunner, and the HDF5 summary through xarray."""

import os

import h5py
import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app

SMALL = 'name = "tiny"\nrows = 30\nruns = 4\nseed = 3\n'


@pytest.fixture
def runner():
    return CliRunner()


def write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_simulate_writes_summary_that_xarray_opens(runner, tmp_path):
    scene = write(tmp_path, SMALL)
    out = tmp_path / "out"
    r = runner.invoke(app, ["simulate", str(scene), "--out", str(out), "--runs", "6", "-q"])
    assert r.exit_code == 0, r.output
    assert "lambda =" in r.output and "M sites/s" in r.output
    ds = xr.open_dataset(out / "tiny.h5", engine="h5netcdf")
    assert set(ds.dims) == {"row", "x"}
    assert ds["width_mean"].dims == ("row",) and ds["floor_fy"].dims == ("x",)
    # CF units UDUNITS knows; granwarp's own units (never "W", watts) in granwarp_units, units "1"
    own = {"1", "s", "degree", "grain_weight", "grain_diameter", "grain_weight grain_diameter-1"}
    for name in list(ds.data_vars) + list(ds.coords):
        attrs = ds[name].attrs
        assert "long_name" in attrs and "description" in attrs, name
        assert attrs["units"] in {"1", "s", "degree"} and attrs["granwarp_units"] in own, (name, attrs)
    assert (
        ds["x"].attrs["granwarp_units"] == "grain_diameter" and ds["floor_fy"].attrs["granwarp_units"] == "grain_weight"
    )
    assert ds["x"].attrs["units"] == "1" == ds["floor_fy"].attrs["units"]
    assert "grain_weight = [grain_weight]" in ds.attrs["units_definitions"]
    assert float(ds["lambda"]) == pytest.approx(30 / float(ds["width_mean"][-1]))
    assert "alpha_deg" in ds
    a = ds.attrs
    assert a["piles"] == 6 and a["seed"] == 3 and a["backend"] == "cpu"
    assert a["granwarp_version"] == gw.__version__ and a["warp_version"]
    assert "runs = 6" in a["scene_toml"] and a["scene_source_toml"] == SMALL
    assert "--runs 6" in a["command_line"] and a["wall_time_s"] > 0 and a["device"].startswith("cpu")
    # the file's numbers are the API's numbers
    res = gw.simulate(gw.parse_scene(SMALL), runs=6)
    np.testing.assert_allclose(ds["floor_fy"].values, res.variables()["floor_fy"].data)
    ds.close()


def test_default_scene_from_cli(runner, tmp_path):
    r = runner.invoke(app, ["simulate", "--out", str(tmp_path), "--runs", "2", "--rows", "40", "-q"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "pile-400.h5").exists()


def test_progress_goes_to_stderr(runner, tmp_path):
    r = runner.invoke(app, ["simulate", str(write(tmp_path, SMALL)), "--out", str(tmp_path)])
    assert r.exit_code == 0
    assert "simulating: 100%" in r.stderr and "simulating" not in r.stdout


def test_scenes_lists_builtins(runner):
    r = runner.invoke(app, ["scenes"])
    assert r.exit_code == 0
    assert "pile-400 (default)" in r.output and "layer-64" in r.output
    r = runner.invoke(app, ["scenes", "--show", "pile-300"])
    assert 'name = "pile-300"' in r.output


@pytest.mark.parametrize(
    "args,message",
    [
        (["--runs", "0"], "runs: must be an integer >= 1 and at most 2**31 - 1 (pile indices), got 0"),
        (["--rows", "-3"], "rows: must be an integer >= 1 and at most 2**28, got -3"),
        (["--precision", "float16"], "run.precision: must be 'float64' or 'float32'"),
        (["--backend", "gpu"], "run.backend: must be 'cpu' or 'cuda'"),
        (["--seed", "-1"], "seed: must be an integer in 0 .. 4294967295"),
    ],
)
def test_bad_options_exit_2_with_one_line_and_no_file(runner, tmp_path, args, message):
    scene = write(tmp_path, SMALL)
    out = tmp_path / "out"
    r = runner.invoke(app, ["simulate", str(scene), "--out", str(out), *args])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert "Traceback" not in r.output
    assert not out.exists() or not any(out.iterdir())


def test_bad_scene_file_and_unknown_scene(runner, tmp_path):
    bad = write(tmp_path, SMALL + "colour = 3\n")
    r = runner.invoke(app, ["simulate", str(bad), "--out", str(tmp_path)])
    assert r.exit_code == 2 and "colour: unknown key" in r.stderr
    r = runner.invoke(app, ["simulate", "nonexistent", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "built-in scenes" in r.stderr
    assert list(tmp_path.glob("*.h5")) == []


def test_cuda_backend_runs_or_is_a_clear_error(runner, tmp_path):
    import warp as wp

    r = runner.invoke(app, ["simulate", str(write(tmp_path, SMALL)), "--out", str(tmp_path), "--backend", "cuda", "-q"])
    if wp.is_cuda_available():
        assert r.exit_code == 0 and (tmp_path / "tiny.h5").exists()
    else:
        assert r.exit_code == 2 and "no CUDA device" in r.stderr
        assert list(tmp_path.glob("*.h5")) == []


def test_solver_failure_exits_2_naming_pile_and_row(runner, tmp_path):
    scene = write(tmp_path, SMALL + "[solver]\nmax_iterations = 1\n")
    r = runner.invoke(app, ["simulate", str(scene), "--out", str(tmp_path), "-q"])
    assert r.exit_code == 2
    assert "pile " in r.stderr and "row " in r.stderr and "did not converge" in r.stderr
    assert list(tmp_path.glob("*.h5")) == []


def test_outputs_get_the_usual_file_mode(tmp_path):
    # the temporary file of an atomic write is private (mkstemp); the finished file is not
    old = os.umask(0o022)
    try:
        target = gw.write_summary(tmp_path / "s.h5", gw.simulate(gw.parse_scene(SMALL)))
    finally:
        os.umask(old)
    assert (target.stat().st_mode & 0o777) == 0o644


def test_summary_is_written_atomically(tmp_path, monkeypatch):
    res = gw.simulate(gw.parse_scene(SMALL))
    target = tmp_path / "s.h5"
    gw.write_summary(target, res)
    before = target.read_bytes()

    real = h5py.File.create_dataset

    def failing(self, name, *a, **k):
        if name == "floor_fy":
            raise KeyboardInterrupt
        return real(self, name, *a, **k)

    monkeypatch.setattr(h5py.File, "create_dataset", failing, raising=False)
    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(KeyboardInterrupt):
        gw.write_summary(target, res)
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["s.h5"]


def test_a_different_run_does_not_replace_a_result_without_overwrite(tmp_path):
    from typer.testing import CliRunner

    from granwarp.cli.main import app

    out = str(tmp_path)
    base = ["simulate", "pile-300", "--runs", "2", "--rows", "20", "--no-record", "-q", "--out", out]
    r = CliRunner().invoke(app, base)
    assert r.exit_code == 0
    before = (tmp_path / "pile-300.h5").read_bytes()
    # the same run again (another spelling of --out, recording off or on) may replace its own file
    r = CliRunner().invoke(app, base[:-1] + [out + "/."])
    assert r.exit_code == 0
    # other rows: refused before any pile runs, the old file intact
    r = CliRunner().invoke(
        app, ["simulate", "pile-300", "--runs", "2", "--rows", "30", "--no-record", "-q", "--out", out]
    )
    assert r.exit_code == 2 and "--overwrite" in r.stderr and "pile-300.h5" in r.stderr
    assert "Traceback" not in r.output
    assert len((tmp_path / "pile-300.h5").read_bytes()) == len(before)
    r = CliRunner().invoke(
        app, ["simulate", "pile-300", "--runs", "2", "--rows", "30", "--no-record", "-q", "--out", out, "--overwrite"]
    )
    assert r.exit_code == 0


def test_progress_counts_each_row_once_when_buffers_grow():
    """A wide-angle pile outgrows its row buffers and its batch is rerun: progress still ends at
    exactly 100% and never goes back or past it."""
    s = gw.parse_scene(
        'name = "w"\nrows = 120\nruns = 3\nseed = 2\n[angles]\nmin_deg = 1\nmax_deg = 89\n[run]\ncapacity = 0\n'
    )
    seen = []
    res = gw.simulate(s, progress=lambda done, total: seen.append((done, total)))
    assert res.n_piles == 3
    done = [d for d, _ in seen]
    assert done == sorted(done) and done[-1] == seen[-1][1] == 3 * 120


def test_large_datasets_are_compressed(tmp_path):
    import h5py

    s = gw.parse_scene('name = "z"\nrows = 80\nruns = 2\n[observables]\nnetwork_piles = 1\n')
    path = gw.write_summary(tmp_path / "z.h5", gw.simulate(s))
    with h5py.File(path) as f:
        assert f["net_V"].compression == "gzip"
        assert f["lambda"].compression is None  # small ones stay plain


def test_full_disk_is_one_line_and_leaves_the_old_file(tmp_path, monkeypatch):
    """A summary that cannot be written for lack of space: exit 2, "no space left on <dir>", the old
    file intact, no temporary file (the writer is patched to fail as a full disk does)."""
    import errno

    from typer.testing import CliRunner

    import granwarp.io.summary as gio
    from granwarp.cli.main import app

    (tmp_path / "pile-300.h5").write_text("old")

    class Full:
        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(gio, "open", Full, raising=False)
    r = CliRunner().invoke(
        app,
        [
            "simulate",
            "pile-300",
            "--runs",
            "2",
            "--rows",
            "20",
            "--no-record",
            "-q",
            "--out",
            str(tmp_path),
            "--overwrite",
        ],
    )
    assert r.exit_code == 2, r.output
    assert "no space left on" in r.stderr and "Traceback" not in r.output
    assert (tmp_path / "pile-300.h5").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pile-300.h5"]


def test_temporary_files_of_dead_runs_are_removed(tmp_path):
    import os

    from granwarp.core.files import remove_stale_temps

    target = tmp_path / "pile-300.h5"
    dead = tmp_path / ".pile-300.h5.999999.abcdefgh.tmp"  # no such process (temp_beside's pattern)
    alive = tmp_path / f".pile-300.h5.{os.getpid()}.abcdefgh.tmp"
    rrd_dead = tmp_path / ".pile-300.rrd.999999.a1b2c3d4.tmp"
    for p in (dead, alive, rrd_dead):
        p.write_text("x")
    assert remove_stale_temps(target) == [dead]
    assert remove_stale_temps(tmp_path / "pile-300.rrd") == [rrd_dead]
    assert alive.exists()


def test_an_output_folder_under_a_file_is_refused_before_the_run(tmp_path):
    from typer.testing import CliRunner

    from granwarp.cli.main import app

    f = tmp_path / "a-file"
    f.write_text("x")
    for cmd in (["simulate", "pile-300", "--rows", "10", "--runs", "1"], ["compare", "--rows", "10", "--runs", "1"]):
        r = CliRunner().invoke(app, cmd + ["--out", str(f / "sub"), "-q"])
        assert r.exit_code == 2 and "is a file, not a folder" in r.stderr, r.output
        assert "Traceback" not in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_help_lists_the_choices_of_choice_options():
    import os

    from typer.testing import CliRunner

    from granwarp.cli.main import app

    r = CliRunner().invoke(app, ["simulate", "--help"], env={**os.environ, "COLUMNS": "200"})
    for choices in ("[cpu|cuda]", "[float64|float32]", "[lambda|sigma_yy|mc_outer|tail_slope|v_mean]"):
        assert choices in r.output
    r = CliRunner().invoke(app, ["bench", "--help"], env={**os.environ, "COLUMNS": "200"})
    assert "[numba|numba-gw|numpy]" in r.output and "[float64|float32]" in r.output


def test_summary_passes_cf_xarray_units_and_bounds(runner, tmp_path):
    """A CF check that installs with pip: every units attribute parses in cf_xarray's UDUNITS registry
    (pint), every granwarp_units too, with the file's own units defined, as a number, a time, a grain
    weight, a grain diameter or a stress (never watts), and the P(f) bins' bounds resolve (bounds carry
    no units)."""
    cfx = pytest.importorskip("cf_xarray")
    from cf_xarray.units import units as ureg

    scene = write(
        tmp_path,
        SMALL + "[observables]\nstress = true\nwindow = 5\nforce_distribution = true\n"
        "depths = [15, 30]\nchains = true\n",
    )
    r = runner.invoke(app, ["simulate", str(scene), "--out", str(tmp_path), "--runs", "4", "-q"])
    assert r.exit_code == 0, r.output
    ds = xr.open_dataset(tmp_path / "tiny.h5", engine="h5netcdf")
    assert cfx and ds.attrs["Conventions"].startswith("CF-")
    gw.define_units(ureg)
    allowed = {"dimensionless", "[time]", "[grain_weight]", "[grain_diameter]", "[grain_weight] / [grain_diameter]"}
    for name in list(ds.data_vars) + list(ds.coords):
        if name.endswith("_bounds"):
            assert "units" not in ds[name].attrs, name
            continue
        assert ureg.Unit(ds[name].attrs["units"]).dimensionless, name
        u = ureg.Unit(ds[name].attrs["granwarp_units"])
        assert str(u.dimensionality) in allowed, (name, ds[name].attrs["granwarp_units"], u.dimensionality)
    for coord in ("f_linear", "f_log"):
        b = ds.cf.get_bounds(coord)
        assert b.shape == (ds.sizes[coord], 2)
        np.testing.assert_array_less(b[:, 0].values, b[:, 1].values)
    ds.close()


def test_interrupted_sweep_without_ray_says_nothing_is_kept(runner, tmp_path, monkeypatch):
    from granwarp.workflows import run as granwarp  # the sweep's sub-runs are solved there

    scene = write(tmp_path, SMALL + "[sweep]\nrows = [10, 20]\n")
    calls = []

    def interrupted(*a, **k):
        calls.append(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(granwarp, "simulate", interrupted)
    r = runner.invoke(app, ["simulate", str(scene), "--out", str(tmp_path / "o"), "-q"])
    assert calls and r.exit_code == 130
    assert "interrupted: nothing written (a sweep without --ray keeps no finished sub-runs" in r.stderr
    assert "resume" not in r.stderr and not (tmp_path / "o" / "tiny.h5").exists()


def test_interrupted_run_writes_nothing_and_removes_its_recording(runner, tmp_path, monkeypatch):
    import granwarp

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(granwarp, "simulate", interrupted)
    out = tmp_path / "o"
    r = runner.invoke(app, ["simulate", str(write(tmp_path, SMALL)), "--record", "--out", str(out)])
    assert r.exit_code == 130 and "interrupted: nothing written" in r.stderr
    assert not list(out.glob("*")), sorted(p.name for p in out.glob("*"))
