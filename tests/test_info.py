"""`granwarp info` (workflows/info.py, cli/info.py): versions, the devices Warp sees and its kernel cache,
named as Warp itself names them; --clear-cache removes Warp's kernel folders from that cache and
nothing else (no link followed, nothing outside the cache, no folder that is not Warp's own)."""

import json
import os
import subprocess
import sys

import pytest
import warp as wp


def granwarp(*args, cache, **env):
    """`granwarp ARGS` in a fresh process whose Warp keeps its kernels under `cache` (WARP_CACHE_PATH)."""
    return subprocess.run(
        [sys.executable, "-m", "granwarp.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "WARP_CACHE_PATH": str(cache), **env},
    )


def warp_cache(cache) -> str:
    """The kernel cache folder Warp itself resolves for WARP_CACHE_PATH = cache, asked in a fresh process."""
    code = "import warp as wp; wp.config.log_level = wp.LOG_ERROR; wp.init(); print(wp.config.kernel_cache_dir)"
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "WARP_CACHE_PATH": str(cache)},
    )
    return r.stdout.strip().splitlines()[-1]


def fill(folder, files: dict) -> None:
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)


def test_info_names_the_devices_and_warps_own_kernel_cache(tmp_path):
    cache = tmp_path / "cache"
    folder = warp_cache(cache)
    assert folder.startswith(str(cache.resolve()))
    fill(cache / wp.config.version, {"wp_a/a.o": "x" * 1000, "wp_b/b.cpp": "y" * 24})
    r = granwarp("info", cache=cache)
    assert r.returncode == 0, r.stderr
    assert f"kernel cache: {folder}\n  2 kernel folders, 2 files, 1.0 kB" in r.stdout
    assert f"warp     {wp.config.version}" in r.stdout
    for d in wp.get_devices():  # this process's Warp sees the same devices
        assert f"  {d.alias:8s}{d.name}" in r.stdout
    facts = json.loads(granwarp("info", "--json", cache=cache).stdout)
    assert facts["kernel_cache"] == {"path": folder, "modules": 2, "files": 2, "bytes": 1024, "others": []}
    assert [d["alias"] for d in facts["devices"]] == [d.alias for d in wp.get_devices()]
    assert set(facts["versions"]) == {"granwarp", "python", "warp", "numpy", "h5py", "rerun", "xarray"}


def test_clear_cache_empties_the_kernel_cache_and_touches_nothing_outside(tmp_path):
    cache, outside = tmp_path / "cache", tmp_path / "outside"
    versioned = cache / wp.config.version
    fill(versioned, {"wp_a/a.o": "a", "wp_a/sub/a.meta": "m", "wp_b/b.o": "bb", "lto/x.lto": "l", "notes.txt": "n"})
    fill(outside, {"precious.txt": "p", "wp_z/z.o": "z"})
    fill(cache, {"wp_old/old.o": "o"})  # another Warp version's kernels, beside the versioned folder
    (versioned / "wp_link").symlink_to(outside)  # a link named as Warp names its folders
    (versioned / "wp_a" / "to_outside").symlink_to(outside)  # a link inside a kernel folder
    r = granwarp("info", "--clear-cache", cache=cache)
    assert r.returncode == 0, r.stderr
    for name in ("lto", "wp_a", "wp_b"):
        assert f"removed {versioned / name} (" in r.stdout
        assert not (versioned / name).exists()
    assert "removed 3 kernel folders" in r.stdout
    assert "left wp_link (a link: not followed, not removed)" in r.stdout
    assert "left notes.txt (not one of Warp's kernel folders)" in r.stdout
    assert (versioned / "wp_link").is_symlink() and (versioned / "notes.txt").read_text() == "n"
    assert (outside / "precious.txt").read_text() == "p" and (outside / "wp_z" / "z.o").read_text() == "z"
    assert (cache / "wp_old" / "old.o").read_text() == "o"
    assert "0 kernel folders, 0 files, 0 bytes" in r.stdout
    again = granwarp("info", "--clear-cache", cache=cache)
    assert again.returncode == 0 and "no kernel folders to remove" in again.stdout


def test_clear_cache_refuses_a_cache_reached_through_a_link(tmp_path):
    """Warp resolves WARP_CACHE_PATH through links; its versioned folder itself made a link to another
    folder is not Warp's own, and nothing there is removed."""
    cache, elsewhere = tmp_path / "cache", tmp_path / "elsewhere"
    fill(elsewhere, {"wp_keep/k.o": "k"})
    cache.mkdir()
    (cache / wp.config.version).symlink_to(elsewhere)
    r = granwarp("info", "--clear-cache", cache=cache)
    assert r.returncode == 2 and "reached through a link" in r.stderr and "Traceback" not in r.stderr
    assert (elsewhere / "wp_keep" / "k.o").read_text() == "k"


@pytest.mark.parametrize("name", ["kernels", "1.0.0"])
def test_clear_cache_refuses_a_folder_not_named_for_this_warp(tmp_path, monkeypatch, name):
    from granwarp.core.errors import GranwarpError
    from granwarp.workflows import info

    folder = tmp_path / name
    fill(folder, {"wp_keep/k.o": "k"})
    monkeypatch.setattr(info, "_cache_folder", lambda: folder)
    with pytest.raises(GranwarpError, match=f"not a folder Warp names for its kernel cache .*{wp.config.version}"):
        info.clear_kernel_cache()
    assert (folder / "wp_keep" / "k.o").read_text() == "k"


def test_a_gpu_is_named_with_its_architecture_and_memory(monkeypatch):
    """The CUDA line from the attributes warp.Device has (name, arch, sm_count, total_memory), on a
    machine without a GPU: a stand-in device beside the real CPU."""
    from types import SimpleNamespace

    from typer.testing import CliRunner

    from granwarp.cli.main import app
    from granwarp.workflows import info

    gpu = SimpleNamespace(
        alias="cuda:0", is_cuda=True, name="NVIDIA H100 80GB HBM3", arch=90, sm_count=132, total_memory=85_029_158_912
    )
    cpus = [d for d in wp.get_devices() if not d.is_cuda]
    monkeypatch.setattr(wp, "get_devices", lambda: [*cpus, gpu])
    monkeypatch.setattr(info, "kernel_cache", lambda: info.KernelCache(info.Path("/nowhere")))
    assert info.devices()[-1] == {
        "alias": "cuda:0",
        "kind": "cuda",
        "name": "NVIDIA H100 80GB HBM3",
        "arch": "sm_90",
        "multiprocessors": 132,
        "memory_bytes": 85_029_158_912,
    }
    r = CliRunner().invoke(app, ["info"])
    assert r.exit_code == 0, r.output
    assert "  cuda:0  NVIDIA H100 80GB HBM3, sm_90, 132 multiprocessors, 79.2 GiB" in r.output
