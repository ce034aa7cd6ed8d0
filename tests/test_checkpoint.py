"""A plain run with --checkpoint: shards saved as they finish, resumed after an interrupt, extended
with more piles, and refused (with the folder named) when the checkpoints are another scene's."""

import pytest

import granwarp as gw
import granwarp.engine.checkpoints as checkpoints
import granwarp.engine.ensemble as dist
from granwarp.core.errors import GranwarpError

from conftest import assert_same_summary

SCENE = 'name = "ck"\nrows = 40\nruns = 6\nseed = 3\n[observables]\nforce_distribution = true\ndepths = [20, 40]\n'


def test_checkpointed_run_equals_the_plain_run_and_resumes(tmp_path, monkeypatch):
    s = gw.parse_scene(SCENE)
    folder = tmp_path / "ck"
    plain = gw.simulate(s)
    res, ck, loaded = dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    assert loaded == 0 and len(ck.finished()) == 3
    assert_same_summary(res, plain)

    # an interrupt after the first new shard: the same call resumes from what was saved
    s10 = s.with_overrides(runs=10)
    real = dist.run_ensemble
    calls = []

    def flaky(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(dist, "run_ensemble", flaky)
    with pytest.raises(KeyboardInterrupt):
        dist.run_checkpointed(s10, folder=folder, shard_piles=2, log=lambda m: None)
    monkeypatch.setattr(dist, "run_ensemble", real)
    assert len(ck.finished()) == 4  # 3 old shards + 1 new one
    res10, _, loaded = dist.run_checkpointed(s10, folder=folder, shard_piles=2, log=lambda m: None)
    assert loaded == 4 and res10.n_piles == 10
    assert_same_summary(res10, gw.simulate(s10))


def test_checkpoints_of_another_scene_or_damaged_are_refused(tmp_path):
    s = gw.parse_scene(SCENE)
    folder = tmp_path / "ck"
    dist.run_checkpointed(s.with_overrides(runs=2), folder=folder, shard_piles=2, log=lambda m: None)
    with pytest.raises(GranwarpError, match="different scene"):
        dist.run_checkpointed(s.with_overrides(seed=4), folder=folder, shard_piles=2, log=lambda m: None)
    with pytest.raises(GranwarpError, match="different scene"):
        dist.run_checkpointed(s, folder=folder, shard_piles=3, log=lambda m: None)
    (folder / "fingerprint.json").write_text("")
    with pytest.raises(GranwarpError, match="damaged"):
        dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)


def test_checkpoints_of_an_older_accumulator_format_are_refused(tmp_path, monkeypatch):
    s = gw.parse_scene(SCENE)
    folder = tmp_path / "old"
    monkeypatch.setattr(checkpoints, "ACCUMULATOR_FORMAT", checkpoints.ACCUMULATOR_FORMAT - 1)
    dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    monkeypatch.undo()
    with pytest.raises(GranwarpError, match="older granwarp"):
        dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)


class _Planted:
    """What a crafted pickle would hold: unpickling it calls os.system (here: it writes a marker file)."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.marker}",)


def _pickled_shard(path, payload, key, shard):
    """A shard as granwarp wrote them before shards were data: a first line (fingerprint, piles, length,
    sha256) and a pickle."""
    import hashlib
    import json
    import pickle

    data = pickle.dumps(payload)
    meta = {"fingerprint": key, "shard": shard, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    path.write_bytes(b"granwarp-shard " + json.dumps(meta).encode() + b"\n" + data)


@pytest.mark.parametrize("cli", [False, True])
@pytest.mark.parametrize("name", ["piles-00000002-00000004.shard", "piles-00000002-00000004.pkl"])
def test_a_pickle_is_never_loaded_as_a_checkpoint(tmp_path, cli, name):
    import subprocess
    import sys

    s = gw.parse_scene(SCENE).with_overrides(runs=4)
    folder = tmp_path / "recordings" / "ck.shards" / "local"
    _, ck, _ = dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    shard = folder / "piles-00000002-00000004.shard"
    assert shard.exists()
    shard.unlink()
    marker = tmp_path / "ran"
    # a crafted pickle with a first line that holds (the folder's fingerprint is no secret)
    _pickled_shard(folder / name, _Planted(marker), ck.key, [2, 4])
    assert not marker.exists()
    if cli:
        scene_file = tmp_path / "ck.toml"
        scene_file.write_text(SCENE.replace("runs = 6", "runs = 4"))
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "granwarp.cli.main",
                "simulate",
                str(scene_file),
                "--out",
                str(tmp_path / "recordings"),
                "--checkpoint",
                "--shard-piles",
                "2",
                "-q",
            ],
            capture_output=True,
            text=True,
        )
        assert p.returncode == 2, p.stderr
        assert f"{name}: a pickled shard of an older granwarp, not read" in p.stderr, p.stderr
        assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert not (tmp_path / "recordings" / "ck.h5").exists()
    else:
        with pytest.raises(GranwarpError, match=name.replace(".", r"\.") + ": a pickled shard of an older granwarp"):
            dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    assert not marker.exists(), "loading the checkpoint ran the code it names"


def _checkpointed(tmp_path, **over):
    s = gw.parse_scene(SCENE).with_overrides(runs=4, **over)
    folder = tmp_path / "ck"
    res, _, _ = dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    return s, folder, res


def test_a_shard_flipped_or_of_another_run_is_refused_by_name_and_a_truncated_one_solved_again(tmp_path):
    s, folder, first = _checkpointed(tmp_path)
    shard = folder / "piles-00000002-00000004.shard"
    good = shard.read_bytes()
    # one flipped bit in the pickled result
    flipped = bytearray(good)
    flipped[-40] ^= 0x04
    shard.write_bytes(bytes(flipped))
    with pytest.raises(GranwarpError, match=r"piles-00000002-00000004.shard: its contents do not match the checksum"):
        dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    # the same piles' shard of another seed's run, copied in
    other = tmp_path / "other"
    _, ofolder, _ = _checkpointed(other, seed=99)
    shard.write_bytes((ofolder / "piles-00000002-00000004.shard").read_bytes())
    with pytest.raises(GranwarpError, match=r"piles-00000002-00000004.shard: a shard of another run"):
        dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    # this run's shard of piles 0..1 put in the place of piles 2..3
    shard.write_bytes((folder / "piles-00000000-00000002.shard").read_bytes())
    with pytest.raises(GranwarpError, match=r"a shard of another run .*shard \[0, 2\]"):
        dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    # truncated (a run killed while the file system had only part of it): solved again, the same result
    shard.write_bytes(good[: len(good) // 2])
    again, _, loaded = dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    assert loaded == 1
    assert_same_summary(again, first)
