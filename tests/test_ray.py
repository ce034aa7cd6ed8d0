"""Ensembles on Ray: shards match a single-process run, kill-and-resume, sweeps (a local 2-CPU Ray)."""

import builtins

import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp.core.errors import GranwarpError
from granwarp.engine.ray import ray_shards, run_on_ray

from conftest import assert_same_summary

ray = pytest.importorskip("ray")

SCENE = """name = "rayrun"
rows = 50
runs = 9
seed = 21
[observables]
stress = true
window = 5
force_distribution = true
[run]
batch = 3
"""


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield
    ray.shutdown()


assert_same = assert_same_summary


def test_shards_merge_to_the_single_process_result(tmp_path):
    scene = gw.parse_scene(SCENE)
    single = gw.simulate(scene)
    for shards in (None, 2, 9):
        [(label, res, prov, ck)] = run_on_ray([("run", scene)], shards=shards, checkpoint_root=tmp_path / str(shards))
        assert_same(res, single)
        assert len(eval(prov["ray_shards"])) == len(ray_shards(scene, shards))
        assert prov["ray_workers"]
        assert ck.remove() == []
        assert not (tmp_path / str(shards) / "rayrun.shards").exists()


def test_kill_and_resume_gives_the_uninterrupted_result(tmp_path):
    scene = gw.parse_scene(SCENE)
    with pytest.raises(KeyboardInterrupt):
        run_on_ray([("run", scene)], checkpoint_root=tmp_path, stop_after=1)
    saved = list((tmp_path / "rayrun.shards" / "run").glob("shard-*.shard"))
    assert 1 <= len(saved) < 3
    logs = []
    [(label, res, prov, ck)] = run_on_ray([("run", scene)], checkpoint_root=tmp_path, log=logs.append)
    assert any("resuming" in m for m in logs)
    assert_same(res, gw.simulate(scene))
    # a changed scene refuses the old checkpoints
    changed = gw.parse_scene(SCENE.replace("seed = 21", "seed = 22"))
    with pytest.raises(GranwarpError, match="made for a different scene"):
        run_on_ray([("run", changed)], checkpoint_root=tmp_path)


def test_stale_checkpoints_are_refused_before_ray_starts_and_damaged_shards_resolved(tmp_path, monkeypatch):
    import granwarp.engine.ray as dist

    scene = gw.parse_scene(SCENE)
    [(_, first, _, ck)] = run_on_ray([("run", scene)], shards=3, checkpoint_root=tmp_path)
    # the same scene with output.dir spelled otherwise has the same fingerprint
    other_dir = scene.with_overrides(output_dir="./" + scene.output_dir)
    assert dist.fingerprint(other_dir, ray_shards(other_dir, 3)) == ck.key
    # a truncated shard is solved again, not a traceback
    shard = sorted(ck.folder.glob("shard-*.shard"))[0]
    shard.write_bytes(shard.read_bytes()[:20])
    [(_, again, _, _)] = run_on_ray([("run", scene)], shards=3, checkpoint_root=tmp_path)
    assert_same(again, first)
    # another scene's checkpoints: refused before Ray is started
    ray.shutdown()
    monkeypatch.setattr(ray, "init", lambda *a, **k: (_ for _ in ()).throw(AssertionError("Ray started")))
    changed = gw.parse_scene(SCENE.replace("seed = 21", "seed = 22"))
    with pytest.raises(GranwarpError, match="made for a different scene"):
        run_on_ray([("run", changed)], shards=3, checkpoint_root=tmp_path)
    monkeypatch.undo()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)


def test_sweep_on_ray_writes_one_group_per_combination(tmp_path):
    import xarray as xr

    from granwarp.cli.main import app

    scene = tmp_path / "sweep.toml"
    scene.write_text(SCENE + '[sweep]\n"angles.max_deg" = [50.0, 60.0]\nrows = [30, 50]\n')
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path), "--ray", "-q"])
    assert r.exit_code == 0, r.output
    groups = []
    for g in ("sweep_000", "sweep_001", "sweep_002", "sweep_003"):
        ds = xr.open_dataset(tmp_path / "rayrun.h5", engine="h5netcdf", group=g)
        groups.append(
            (ds.attrs["sweep_angles_max_deg"], int(ds.attrs["sweep_rows"]), ds.sizes["row"], float(ds["lambda"]))
        )
        assert ds.attrs["ray_workers"]
        ds.close()
    assert [(a, r) for a, r, *_ in groups] == [(50.0, 30), (50.0, 50), (60.0, 30), (60.0, 50)]
    assert all(r == n for _, r, n, _ in groups)
    # each group is its own run: steeper bonds (a larger theta_mean) give a smaller lambda
    assert groups[2][3] < groups[0][3]
    assert not (tmp_path / "rayrun.shards").exists()


@pytest.mark.parametrize("made_by", ["user", "granwarp"])
def test_a_successful_ray_run_removes_its_shards_and_nothing_else(tmp_path, made_by):
    """The user's file in <scene>.shards/run/ (a folder the user made, or one granwarp made and the user
    wrote into) survives, and the run says it kept the folder; granwarp's own shards are gone."""
    from granwarp.cli.main import app

    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    folder = tmp_path / "rayrun.shards" / "run"
    if made_by == "granwarp":  # an interrupted run made the folder; the user wrote into it since
        with pytest.raises(KeyboardInterrupt):
            run_on_ray([("run", gw.parse_scene(SCENE))], checkpoint_root=tmp_path, stop_after=1)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "notes.txt").write_text("mine")
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path), "--ray", "-q"])
    assert r.exit_code == 0, r.output
    assert (folder / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in folder.iterdir() if p.name != ".granwarp-folder") == ["notes.txt"]
    assert f"kept {folder}: it holds what granwarp did not make (notes.txt)" in r.stderr, r.stderr


def test_without_ray_the_cli_says_how_to_install(tmp_path, monkeypatch):
    from granwarp.cli.main import app

    real = builtins.__import__

    def no_ray(name, *a, **k):
        if name == "ray" or name.startswith("ray."):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(tmp_path), "--ray", "-q"])
    assert r.exit_code == 2 and "pip install 'granwarp[ray]'" in r.stderr
    assert not (tmp_path / "rayrun.h5").exists()


def test_ray_shards_keep_only_the_scenes_network_piles(tmp_path):
    """network_piles = 1 means pile 0's network, once: not the first pile of every shard."""
    scene = gw.parse_scene(
        SCENE + "\n[observables]\nnetwork_piles = 1\n"
        if "[observables]" not in SCENE
        else SCENE.replace("[observables]", "[observables]\nnetwork_piles = 1", 1)
    )
    [(label, res, prov, ck)] = run_on_ray([("run", scene)], shards=3, checkpoint_root=tmp_path)
    assert sorted(res.networks) == [0]
    single = gw.simulate(scene)
    assert sorted(single.networks) == [0]
    for a, b in zip(res.networks[0], single.networks[0]):
        np.testing.assert_array_equal(a.V, b.V)
    assert ck.remove() == []
