"""What granwarp runs on (`granwarp info`): the versions of granwarp and the packages it uses, the
Warp backends and devices this process sees, and Warp's kernel cache (where it is, how much it holds),
and clearing that cache, which removes Warp's kernel folders in it and nothing else."""

from __future__ import annotations

import os
import platform
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ..core.errors import GranwarpError
from ..core.runtime import init_warp
from ..core.version import __version__

# (name shown, distribution): the packages a run, its files and its recordings use
PACKAGES = (("numpy", "numpy"), ("h5py", "h5py"), ("rerun", "rerun-sdk"), ("xarray", "xarray"))


def versions() -> dict[str, str | None]:
    """granwarp's, Python's, Warp's (as Warp reports it) and each of PACKAGES' (None: not installed)."""
    from importlib import metadata

    import warp as wp

    out: dict[str, str | None] = {
        "granwarp": __version__,
        "python": platform.python_version(),
        "warp": wp.config.version,
    }
    for name, dist in PACKAGES:
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def backends() -> dict[str, bool]:
    """Whether Warp can run kernels on the CPU and on CUDA here."""
    import warp as wp

    init_warp()
    return {"cpu": bool(wp.is_cpu_available()), "cuda": bool(wp.is_cuda_available())}


def devices() -> list[dict]:
    """The devices Warp sees: alias (a run's run.backend picks by it), name, and for a GPU its
    architecture, multiprocessors and memory."""
    import warp as wp

    init_warp()
    out = []
    for d in wp.get_devices():
        entry = {"alias": d.alias, "kind": "cuda" if d.is_cuda else "cpu", "name": d.name}
        if d.is_cuda:
            entry.update(arch=f"sm_{d.arch}", multiprocessors=int(d.sm_count), memory_bytes=int(d.total_memory))
        else:
            entry["machine"] = platform.machine()
        out.append(entry)
    return out


@dataclass
class KernelCache:
    """Warp's kernel cache folder (its own, for this Warp version) and what it holds: Warp's kernel
    folders (modules: wp_* built kernels, lto), their files and bytes (links counted as themselves)."""

    path: Path
    modules: int = 0
    files: int = 0
    bytes: int = 0
    others: list[str] = field(default_factory=list)  # entries that are not Warp's kernel folders


def kernel_cache() -> KernelCache:
    """Where Warp keeps this process's built kernels (warp.config.kernel_cache_dir once Warp is
    initialised: WARP_CACHE_PATH or warp.config.kernel_cache_dir with Warp's version folder under it,
    else the user's cache folder) and what it holds."""
    path = _cache_folder()
    cache = KernelCache(path)
    if not path.is_dir():
        return cache
    for entry in sorted(os.scandir(path), key=lambda e: e.name):
        if _is_kernel_folder(entry):
            files, size = _tally(entry.path)
            cache.modules += 1
            cache.files += files
            cache.bytes += size
        else:
            cache.others.append(entry.name)
    return cache


def clear_kernel_cache() -> tuple[list[tuple[Path, int, int]], list[str]]:
    """Remove Warp's kernel folders from its kernel cache: (each folder removed with its files and
    bytes, each entry left with why). Only folders Warp names for kernels (wp_*, lto) directly in the
    cache folder are removed; a link is never followed nor removed; a cache folder that is not Warp's
    own (not named for this Warp version, or reached through a link) is refused before anything is."""
    path = _checked_cache_folder()
    removed, left = [], []
    for entry in sorted(os.scandir(path), key=lambda e: e.name):
        if entry.is_symlink():
            left.append(f"{entry.name} (a link: not followed, not removed)")
        elif not _is_kernel_folder(entry):
            left.append(f"{entry.name} (not one of Warp's kernel folders)")
        else:
            files, size = _tally(entry.path)
            shutil.rmtree(entry.path)  # removes the links inside a folder, never what they point to
            removed.append((Path(entry.path), files, size))
    return removed, left


def _cache_folder() -> Path:
    import warp as wp

    init_warp()
    return Path(wp.config.kernel_cache_dir)


def _checked_cache_folder() -> Path:
    """Warp's kernel cache folder, checked to be Warp's own before anything in it is removed."""
    import warp as wp

    path = _cache_folder()
    if path.is_symlink() or os.path.realpath(path) != os.path.abspath(path):
        raise GranwarpError(
            f"{path}: Warp's kernel cache is reached through a link (to {os.path.realpath(path)}); "
            f"granwarp removes nothing through a link"
        )
    if path.name != wp.config.version:
        raise GranwarpError(
            f"{path}: not a folder Warp names for its kernel cache (its last part is Warp's version, "
            f"{wp.config.version}); nothing removed"
        )
    if not path.is_dir():
        raise GranwarpError(f"{path}: Warp's kernel cache folder is not there (or not a folder); nothing removed")
    return path


def _is_kernel_folder(entry: os.DirEntry) -> bool:
    """A folder Warp makes in its kernel cache: a module's built kernels (wp_*) or its LTO cache (lto)."""
    return (entry.name.startswith("wp_") or entry.name == "lto") and entry.is_dir(follow_symlinks=False)


def _tally(folder: str) -> tuple[int, int]:
    """Files and bytes under `folder`, links counted as themselves and never followed."""
    files = size = 0
    for root, dirs, names in os.walk(folder, followlinks=False):
        for name in names + [d for d in dirs if os.path.islink(os.path.join(root, d))]:
            files += 1
            size += os.lstat(os.path.join(root, name)).st_size
    return files, size


def info() -> dict:
    """Everything `granwarp info` says, as plain data (`granwarp info --json` prints it)."""
    cache = kernel_cache()
    return {
        "versions": versions(),
        "backends": backends(),
        "devices": devices(),
        "kernel_cache": {
            "path": str(cache.path),
            "modules": cache.modules,
            "files": cache.files,
            "bytes": cache.bytes,
            "others": cache.others,
        },
    }


__all__ = ["KernelCache", "backends", "clear_kernel_cache", "devices", "info", "kernel_cache", "versions"]
