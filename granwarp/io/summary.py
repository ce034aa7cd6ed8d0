"""The HDF5 summary: netCDF-4 compatible (dimension scales), written atomically.

`xarray.open_dataset(path, engine="h5netcdf")` opens it with named dimensions (`open_result` opens any
file granwarp writes, a sweep's along its `sweep` dimension); what it holds is the run's Table
(engine/dataset.py), the same as `Result.to_xarray()`; the file's attributes hold the provenance of the run.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..core.errors import GranwarpError
from ..core.files import atomic_path, sha256_of
from ..engine.dataset import (
    Table,
    coord_attrs,
    import_xarray,
    network_variables,
    provenance,
    result_coords,
    result_table,
    table,
)
from ..observables import ForceStats
from ..stats.variables import UNITS_DEFINITIONS, Var


@contextmanager
def _h5_in_memory(path: Path):
    """An HDF5 file built in memory, then written to `path` atomically in one plain write. HDF5 writing
    straight to a full disk fails inside h5py's object teardown (a segfault); a plain write fails
    with OSError (ENOSPC), which the CLI reports, and leaves no file behind."""
    import io

    import h5py

    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        yield f
    data = buf.getbuffer()
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as out:
            out.write(data)


def _create(group, name, data):
    """A dataset; large ones gzip-compressed with byte shuffling (h5py, h5netcdf and netCDF-4 read it)."""
    data = np.asarray(data)
    if data.dtype.kind in "OU":
        import h5py

        return group.create_dataset(name, data=data.astype(object), dtype=h5py.string_dtype())
    if data.size >= 4096 and data.dtype.kind in "fiub":
        return group.create_dataset(name, data=data, compression="gzip", compression_opts=4, shuffle=True)
    return group.create_dataset(name, data=data)


def write_table(group, t: Table) -> None:
    """A Table into an open h5py File or Group: coordinates as dimension scales, then the variables."""
    dims = {n: c for n, c in t.coords.items() if c.dims == (n,)}
    for name, c in dims.items():
        ds = _create(group, name, c.data)
        ds.make_scale(name)
        ds.attrs.update(c.attrs)
    others = {n: c for n, c in t.coords.items() if n not in dims}
    for name, var in {**others, **t.variables}.items():
        ds = _create(group, name, var.data)
        for i, d in enumerate(var.dims):
            ds.dims[i].attach_scale(group[d])
        ds.attrs.update(var.attrs)
    group.attrs.update(t.attrs)
    if others:
        # coordinates that are not a dimension's own: netCDF readers (xarray) take them from here
        group.attrs["coordinates"] = " ".join(others)


def write_summary(
    path: str | os.PathLike,
    result,
    command_line: str | None = None,
    *,
    extra: dict[str, Var] | None = None,
    extra_coords: dict[str, np.ndarray] | None = None,
    extra_attrs: dict | None = None,
) -> Path:
    """Write the run's summary to `path` (atomically) and return the path. `extra` variables (with their
    `extra_coords`) are written beside the run's own, as `granwarp compare` does for the q-model and FPA.
    A path that cannot be written (a folder, a folder that takes no files) is an OutputError, one line
    naming it."""
    from ..core.errors import OutputError
    from ..core.files import write_error

    path = Path(path)
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder, not a file path")
    try:
        with _h5_in_memory(path) as f:
            write_table(f, result_table(result, command_line, extra, extra_coords, extra_attrs))
    except OSError as e:
        raise write_error(path, e) from None
    return path


def write_sweep(path: str | os.PathLike, runs: list[tuple[str, object, dict]], command_line: str | None = None) -> Path:
    """A parameter sweep: one group per sub-run (name, result, attributes of its parameter values),
    each a full summary (`xarray.open_dataset(path, engine="h5netcdf", group=name)`), and at the root
    the `sweep` dimension: the groups' names and each swept key's values as its coordinates
    (open_result gives the sub-runs as one Dataset along it)."""
    path = Path(path)
    with _h5_in_memory(path) as f:
        for name, result, attrs in runs:
            write_table(f.create_group(name), result_table(result, command_line, extra_attrs=attrs))
        write_table(f, sweep_table(runs))
    return path


def sweep_table(runs: list[tuple[str, object, dict]]) -> Table:
    """The root of a sweep file: `sweep` (0 .. n - 1), `sweep_group` (each sub-run's group) and one
    coordinate per swept key along it (the attribute sweep_<key> of each group, dots as underscores)."""
    keys = list(runs[0][2]) if runs else []
    coords = {"sweep": Var(("sweep",), np.arange(len(runs)), coord_attrs("sweep"))}
    coords["sweep_group"] = Var(
        ("sweep",), np.array([n for n, _, _ in runs], dtype=object), {"long_name": "the group of the sub-run"}
    )
    for k in keys:
        if k.startswith("sweep_"):
            values = [a[k] for _, _, a in runs]
            arr = np.array(values, dtype=object if isinstance(values[0], str) else None)
            coords[k.replace(".", "_")] = Var(("sweep",), arr, {"long_name": f"swept scene key {k[6:]}"})
    attrs = {
        "granwarp_file": "sweep",
        "sweep_groups": ", ".join(name for name, _, _ in runs),
        "scene_name": runs[0][1].scene.name if runs else "",
        "title": f"granwarp sweep of scene {runs[0][1].scene.name if runs else ''}",
    }
    return Table(coords, {}, {"Conventions": "CF-1.8", "units_definitions": UNITS_DEFINITIONS, **attrs})


def write_datasets(
    path: str | os.PathLike, coords: dict[str, tuple[np.ndarray, str, str]], variables: dict[str, Var], attrs: dict
) -> Path:
    """A small netCDF-4 compatible file: coords name -> (values, units, long_name), atomically."""
    path = Path(path)
    with _h5_in_memory(path) as f:
        write_table(f, datasets_table(coords, variables, attrs))
    return path


def datasets_table(coords: dict[str, tuple[np.ndarray, str, str]], variables: dict[str, Var], attrs: dict) -> Table:
    """The Table write_datasets writes (its `to_xarray()` is the file's Dataset)."""
    t = table({n: c[0] for n, c in coords.items()}, variables, attrs, {n: (c[1], c[2]) for n, c in coords.items()})
    # every coordinate given is written, used or not
    t.coords.update(
        {n: Var((n,), np.asarray(c[0]), coord_attrs(n, c[1], c[2])) for n, c in coords.items() if n not in t.coords}
    )
    return t


def load_summary(path, group: str | None = None) -> dict:
    """Variables and attributes of a granwarp file (or of one group of a sweep), as NumPy arrays (no
    xarray needed)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise GranwarpError(f"{path}: no such summary file")
    try:
        with h5py.File(path, "r") as f:
            g = f[group] if group is not None else f
            data = {name: g[name][()] for name in g.keys() if isinstance(g[name], h5py.Dataset)}
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
    except OSError as e:
        raise GranwarpError(f"{path}: not a granwarp HDF5 summary ({e})") from None
    if "scene_name" not in attrs:
        raise GranwarpError(f"{path}: not a granwarp HDF5 summary (no scene_name attribute)")
    if "v_histogram" in data and legacy_pf(data):
        attrs["pf_recomputed"] = (
            "P(f) recomputed from the raw histogram by overlap (a summary made before "
            "the exact P(f), whose pf_log aliased in narrow bins)"
        )
    return {"vars": data, "attrs": attrs}


def recording_mismatch(path: str | os.PathLike) -> str | None:
    """Why the recording beside the summary at `path` is not the one written with it (None: it is,
    or the summary names none)."""
    import h5py

    path = Path(path)
    with h5py.File(path, "r") as f:
        name, digest = f.attrs.get("recording"), f.attrs.get("recording_sha256")
    if name is None or digest is None:
        return None
    name = name.decode() if isinstance(name, bytes) else str(name)
    digest = digest.decode() if isinstance(digest, bytes) else str(digest)
    rrd = path.parent / name
    if not rrd.is_file():
        return f"{rrd}: the recording written with {path.name} is not beside it"
    if sha256_of(rrd) != digest:
        return f"{rrd} is not the recording written with {path.name} (its sha256 differs: another run's)"
    return None


def legacy_pf(v: dict) -> bool:
    """Summaries made before the exact P(f) (granwarp commit 49f11a7 and earlier) histogram V / v_scale in linear
    bins of 1/256 and assigned them to the output bins by bin centre, which aliases in narrow bins. Their
    raw histogram is kept: recompute pf_linear and pf_log from it by overlap (uniform density within a
    fine bin), as granwarp does now. Returns whether it did."""
    vb = np.asarray(v.get("v_bin", []))
    if len(vb) < 2 or not np.isclose(vb[0], 0.5 / 256):
        return False
    hist = np.asarray(v["v_histogram"], dtype=np.float64)
    nb = hist.shape[1] - 1
    for name, edges in (("pf_linear", ForceStats.LINEAR_EDGES), ("pf_log", ForceStats.LOG_EDGES)):
        P = np.zeros((hist.shape[0], len(edges) - 1))
        for d in range(hist.shape[0]):
            e = np.arange(nb + 1) / 256 * v["v_scale"][d] / v["v_mean"][d]
            cum = np.concatenate([[0.0], np.cumsum(hist[d, :nb])])
            P[d] = np.diff(np.interp(edges, e, cum)) / (hist[d].sum() * np.diff(edges))
        v[name] = P
    return True


def open_result(path: str | os.PathLike):
    """Any file granwarp writes as one xarray Dataset, read into memory (the file is closed again): a
    summary, response, study or comparison as it is; a sweep's sub-runs along its `sweep` dimension
    (joined on their coordinates: values a sub-run does not have are NaN)."""
    xr = import_xarray()
    path = Path(path)
    if not path.is_file():
        raise GranwarpError(f"{path}: no such file")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as root:
            root = root.load()
    except (OSError, ValueError) as e:
        raise GranwarpError(f"{path}: not a granwarp HDF5 file ({e})") from None
    if "sweep_groups" not in root.attrs:
        return root
    parts = []
    for group in str(root.attrs["sweep_groups"]).split(", "):
        with xr.open_dataset(path, engine="h5netcdf", group=group) as ds:
            parts.append(ds.load())
    joined = xr.concat(
        parts,
        dim="sweep",
        join="outer",
        combine_attrs="drop_conflicts",
        data_vars="all",
        coords="minimal",
        compat="override",
    )
    return joined.assign_coords({n: root[n] for n in root.coords}).assign_attrs(root.attrs)


__all__ = [
    "datasets_table",
    "legacy_pf",
    "load_summary",
    "network_variables",
    "open_result",
    "provenance",
    "result_coords",
    "sweep_table",
    "write_datasets",
    "write_summary",
    "write_sweep",
    "write_table",
]
