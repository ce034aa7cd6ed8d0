"""The HDF5 summary: netCDF-4 compatible (dimension scales), written atomically.

`xarray.open_dataset(path, engine="h5netcdf")` opens it with named dimensions (`open_result` opens any
file granwarp writes, a sweep's as a grid of its swept keys: io/sweep_grid.py); what it holds is the run's Table
(engine/dataset.py), the same as `Result.to_xarray()`; the file's attributes hold the provenance of the run.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..core.errors import GranwarpError
from ..core.files import atomic_path
from ..core.text import KEPT, cut, line, shown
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
from ..scene import MAX_SWEEP_RUNS, swept_key
from ..stats.variables import UNITS_DEFINITIONS, Var, attributes, define_units, pint_units
from .sweep_grid import coordinate, grid_points, group_grid, sweep_result, swept_names, text_array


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


NOT_A_VARIABLE = "This is a netCDF dimension but not a netCDF variable."


def _create(group, name, data):
    """A dataset; large ones gzip-compressed with byte shuffling (h5py, h5netcdf and netCDF-4 read it).
    Text is a fixed-length character array (CF strings), its last dimension `<name>_strlen`."""
    data = np.asarray(data)
    if data.dtype.kind in "OUS":
        return _create_chars(group, name, data)
    if data.size >= 4096 and data.dtype.kind in "fiub":
        return group.create_dataset(name, data=data, compression="gzip", compression_opts=4, shuffle=True)
    return group.create_dataset(name, data=data)


def _create_chars(group, name, data: np.ndarray):
    """Text as netCDF characters: (..., n) single bytes of UTF-8, padded with NUL, along a dimension of
    its own that is a netCDF dimension and not a variable."""
    encoded = [v if isinstance(v, bytes) else str(v).encode("utf-8") for v in data.ravel()]
    n = max([1, *map(len, encoded)])
    chars = np.array(encoded, dtype=f"S{n}").reshape(data.shape).view("S1").reshape(*data.shape, n)
    dim = f"{name}_strlen"
    scale = group.create_dataset(dim, shape=(n,), dtype=">f4")
    scale.make_scale(f"{NOT_A_VARIABLE}{n:10}")
    ds = group.create_dataset(name, data=chars)
    ds.dims[data.ndim].attach_scale(scale)
    ds.attrs["_Encoding"] = "utf-8"
    return ds


def write_table(group, t: Table) -> None:
    """A Table into an open h5py File or Group: coordinates as dimension scales, then the variables; a
    coordinate that is not a dimension's own is named in the `coordinates` attribute of each variable
    along its dimension (CF auxiliary coordinates, as a label)."""
    dims = {n: c for n, c in t.coords.items() if c.dims == (n,)}
    others = {}
    for name, c in list(dims.items()):
        if np.asarray(c.data).dtype.kind in "OUS":
            # text of a dimension (a swept precision): CF keeps coordinate variables numeric, so an
            # index, and the text its label <name>_label (open_result indexes the dimension by it)
            index = {**attributes(name), "units": "1", "granwarp_units": "1"}
            dims[name] = Var(c.dims, np.arange(len(c.data)), index)
            others = {f"{name}_label": Var(c.dims, c.data, attributes(f"{name}_label")), **others}
        ds = _create(group, name, dims[name].data)
        ds.make_scale(name)
        ds.attrs.update(dims[name].attrs)
    others.update({n: c for n, c in t.coords.items() if n not in dims})
    for name, var in {**others, **t.variables}.items():
        ds = _create(group, name, var.data)
        for i, d in enumerate(var.dims):
            ds.dims[i].attach_scale(group[d])
        labels = [n for n, c in others.items() if n != name and set(c.dims) <= set(var.dims)]
        ds.attrs.update(var.attrs)
        if labels and name in t.variables:
            ds.attrs["coordinates"] = " ".join(labels)
    group.attrs.update(t.attrs)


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
    """A parameter sweep: one group per sub-run (name, result, attributes: its swept values as
    sweep_name names them, and any provenance), each a full summary
    (`xarray.open_dataset(path, engine="h5netcdf", group=name)`), and at the root its grid (io/sweep_grid.py):
    one dimension per swept key and `sweep_group` over them. Sub-runs that are not every combination of
    their swept values once are refused (GranwarpError) before anything is written."""
    path = Path(path)
    root = sweep_table(runs)
    with _h5_in_memory(path) as f:
        for name, result, attrs in runs:
            write_table(f.create_group(name), result_table(result, command_line, extra_attrs=attrs))
        write_table(f, root)
    return path


def sweep_table(runs: list[tuple[str, object, dict]]) -> Table:
    """The root of a sweep file: one dimension per swept key (sweep_rows, sweep_angles_max_deg, ...),
    its values in the order the sub-runs first take them (the scene's), and `sweep_group` over all of
    them, the group of the sub-run at each point."""
    names = swept_names(runs[0][2]) if runs else []
    values, index = grid_points([a for _, _, a in runs], names)
    coords = {k: Var((k,), coordinate(v), _swept_attrs(k, v)) for k, v in values.items()}
    grid = group_grid([n for n, _, _ in runs], index, tuple(len(v) for v in values.values()))
    coords["sweep_group"] = Var(tuple(names), text_array(grid), attributes("sweep_group"))
    attrs = {
        "granwarp_file": "sweep",
        "sweep_groups": ", ".join(name for name, _, _ in runs),
        "scene_name": runs[0][1].scene.name,
        "title": f"granwarp sweep of scene {runs[0][1].scene.name}",
    }
    return Table(coords, {}, {"Conventions": "CF-1.8", "units_definitions": UNITS_DEFINITIONS, **attrs})


def _swept_attrs(name: str, values: list) -> dict:
    """A swept key's attributes from the table; text (a precision, an angle field) has no unit."""
    attrs = attributes(name)
    if any(isinstance(v, (str, bytes)) for v in values):
        attrs = {k: v for k, v in attrs.items() if k not in ("units", "granwarp_units")}
    return {**attrs, "description": f"the values of the swept scene key {swept_key(name)}"}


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


# attributes granwarp writes that its readers take as numbers or as text: a file whose attribute is of
# another type is refused by name, not met as a traceback in a figure
NUMBER_ATTRS = frozenset(
    "piles rows seed sites_solved wall_time_s kernel_build_time_s theta_mean_rad layer_width chain_factor "
    "fpa_phi_deg fpa_depth_rows response_depth response_x response_angle_deg float32_speedup float32_piles "
    "float32_bond_force_deviation seconds_per_pile".split()
)
TEXT_ATTRS = frozenset(
    "scene_name scene_toml granwarp_file sweep_groups title geometry recording recording_sha256".split()
)
# bytes of a recording that report hashes (about 3 s at 400 MB/s); a larger one is named, not hashed
RECORDING_HASH_LIMIT = 1 << 30


def load_summary(path, group: str | None = None) -> dict:
    """Variables and attributes of a granwarp file (or of one group of a sweep), as NumPy arrays (no
    xarray needed). The file is read as untrusted: a group that is not there, a variable that is not
    numbers or text, an attribute of the wrong type is a GranwarpError naming the file and it; text
    attributes are cut to core.text.KEPT characters (figures and messages cut them further)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise GranwarpError(f"{path}: {'not a regular file' if os.path.exists(path) else 'no such summary file'}")
    where = f"{path}" if group is None else f"{path}, group {cut(group)!r}"
    try:
        with h5py.File(path, "r") as f:
            g = f if group is None else _member(f, group, where)
            if not isinstance(g, h5py.Group):
                raise GranwarpError(f"{path}: no group {cut(group)!r} (its sweep_groups attribute names it)")
            members = {name: _member(g, name, where) for name in g.keys()}
            data = {n: _variable(where, n, m) for n, m in members.items() if isinstance(m, h5py.Dataset)}
            attrs = {k: _attribute(where, k, v) for k, v in g.attrs.items()}
    except (OSError, KeyError, TypeError, ValueError, RuntimeError) as e:
        raise GranwarpError(f"{where}: not a granwarp HDF5 summary ({line(e)})") from None
    if "scene_name" not in attrs:
        raise GranwarpError(f"{path}: not a granwarp HDF5 summary (no scene_name attribute)")
    if "v_histogram" in data and legacy_pf(data):
        attrs["pf_recomputed"] = (
            "P(f) recomputed from the raw histogram by overlap (a summary made before "
            "the exact P(f), whose pf_log aliased in narrow bins)"
        )
    return {"vars": data, "attrs": attrs}


def _member(group, name: str, where: str):
    """group[name] (None: not there), each step of the name checked before it is followed: a link to
    another HDF5 file (which h5py would open, a pipe or a device as well) is refused."""
    import h5py

    for part in [p for p in name.split("/") if p] or ["."]:
        link = group.get(part, getlink=True) if part != "." else None
        if isinstance(link, h5py.ExternalLink):
            raise GranwarpError(
                f"{where}: {cut(name)!r} links to another file ({cut(link.filename)}); granwarp's files hold no such links"
            )
        group = group.get(part) if part != "." else group
        if group is None:
            return None
    return group


def no_external_links(f, path) -> None:
    """Refuse a file (an open h5py File) that reaches anywhere outside itself (a link to another file, a
    dataset kept in other files), before a reader follows one."""
    import h5py

    def outside(name, link):
        if isinstance(link, h5py.ExternalLink):
            return name, f"links to another file ({cut(link.filename)})"
        if isinstance(link, h5py.HardLink) and isinstance(ds := f.get(name), h5py.Dataset):
            return (name, why) if (why := _kept_elsewhere(ds)) else None
        return None

    # the visit stops at the first link out (a visitor's value; an exception raised inside it upsets h5py)
    out = f.visititems_links(outside)
    if out is not None:
        raise GranwarpError(f"{path}: {cut(out[0])!r} {out[1]}; granwarp's files hold no such links")


def _kept_elsewhere(ds) -> str | None:
    """Why a dataset's values are read from other files (external storage, a virtual dataset), or None."""
    if ds.external is not None:
        return f"keeps its values in another file ({cut(ds.external[0][0])})"
    if ds.is_virtual:
        return "is a virtual dataset, its values in other files"
    return None


def _variable(where: str, name: str, ds) -> np.ndarray:
    """A dataset's values: numbers (integers, floats, booleans) or text (decoded bytes, each cut)."""
    import h5py

    if why := _kept_elsewhere(ds):
        raise GranwarpError(f"{where}: variable {cut(name)!r} {why}; granwarp's files hold no such links")
    kind = ds.dtype.kind
    if kind in "fiub":
        return ds[()]
    if ds.dtype == np.dtype("S1") and ds.ndim >= 1:  # netCDF characters: text along the last dimension
        chars = ds[()]
        values = chars.view(f"S{chars.shape[-1]}")[..., 0] if chars.shape[-1] else np.zeros(chars.shape[:-1], "S1")
        return np.vectorize(lambda b: cut(b.decode("utf-8", "replace"), KEPT), otypes=[object])(values)
    if h5py.check_string_dtype(ds.dtype) is not None:
        values = np.asarray(ds[()], dtype=object)
        return np.vectorize(lambda x: cut(x, KEPT), otypes=[object])(values) if values.size else values
    raise GranwarpError(f"{where}: variable {cut(name)!r} holds {ds.dtype} values (granwarp writes numbers and text)")


def _attribute(where: str, key: str, value):
    """An attribute's value, text decoded and cut; one that granwarp reads as a number or as text and is
    neither is refused."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, str):
        value = cut(value, KEPT)
    if key in NUMBER_ATTRS and not (np.ndim(value) == 0 and np.asarray(value).dtype.kind in "iuf"):
        raise GranwarpError(f"{where}: attribute {key} must be a number, got {shown(value)}")
    if key in TEXT_ATTRS and not isinstance(value, str):
        raise GranwarpError(f"{where}: attribute {key} must be text, got {shown(value)}")
    return value


def recording_mismatch(path: str | os.PathLike) -> str | None:
    """Why the recording beside the summary at `path` is not the one written with it (None: it is,
    or the summary names none). The recording is the file of that name in the summary's own folder:
    an attribute that is not a plain file name (a path, "..") is not followed, a link or anything but a
    regular file is not read, and one over RECORDING_HASH_LIMIT bytes is not hashed; each is said
    instead."""
    import h5py

    path = Path(path)
    with h5py.File(path, "r") as f:
        name, digest = f.attrs.get("recording"), f.attrs.get("recording_sha256")
    if name is None or digest is None:
        return None
    name = name.decode("utf-8", "replace") if isinstance(name, bytes) else str(name)
    digest = digest.decode("utf-8", "replace") if isinstance(digest, bytes) else str(digest)
    if name in ("", ".", "..") or len(name) > 255 or any(c in name for c in "/\\\x00"):
        return f"{path}: its recording attribute {shown(name)} is not a file name; no recording is checked"
    return _recording_problem(path, path.parent / name, digest)


def _recording_problem(path: Path, rrd: Path, digest: str) -> str | None:
    """Whether `rrd` (opened without following a link, and without waiting on a pipe) has `digest`."""
    import errno
    import hashlib
    import stat

    try:
        fd = os.open(rrd, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:
        return f"{rrd}: the recording written with {path.name} is not beside it"
    except OSError as e:
        if e.errno != errno.ELOOP:
            return f"{rrd}: the recording written with {path.name} cannot be read ({e.strerror}); it is not checked"
        return f"{rrd} is a link; it is not followed, and not checked against {path.name}"
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):  # a folder, a pipe: fdopen would refuse a folder with its own error
        os.close(fd)
        return f"{rrd} is not a regular file; it is not checked against {path.name}"
    with os.fdopen(fd, "rb") as f:
        if st.st_size > RECORDING_HASH_LIMIT:
            return (
                f"{rrd} is {st.st_size} bytes, over the {RECORDING_HASH_LIMIT} report hashes; it is not checked "
                f"against {path.name} (compare `sha256sum {rrd.name}` with its recording_sha256 attribute)"
            )
        h = hashlib.sha256()
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    if h.hexdigest() != digest:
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
    """Any file granwarp writes, read into memory (the file is closed again): a summary, response, study
    or comparison as one xarray Dataset as it is (a comparison's `model` indexed by its label
    `model_name`); a sweep as one Dataset with a dimension per swept key
    (sweep_rows, sweep_angles_max_deg, ...) where its sub-runs share their coordinates, or as an
    xarray.DataTree of one node per sub-run where they do not (a swept `rows`), never padded with NaN
    (io/sweep_grid.py; a sweep file of granwarp's earlier flat layout is read the same way). A file that is
    not one granwarp wrote, or is damaged (links out of itself, a sweep group it names but lacks, a grid
    that does not name each group once) is a GranwarpError naming the file and what is wrong."""
    xr = import_xarray()
    path = Path(path)
    if not path.is_file():
        raise GranwarpError(f"{path}: {'not a regular file' if os.path.exists(path) else 'no such file'}")
    groups = _sweep_groups(path)
    try:
        with xr.open_dataset(path, engine="h5netcdf") as root:
            root = _labelled(root.load())
        if groups is None:
            return root
        # the root's variables label the grid (a file-level `coordinates` attribute is not CF's)
        root = root.set_coords(list(root.data_vars))
        parts = {}
        for group in groups:
            with xr.open_dataset(path, engine="h5netcdf", group=group) as ds:
                parts[group] = ds.load()
        return sweep_result(path, root, parts)
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError, RuntimeError) as e:
        raise GranwarpError(f"{path}: not a granwarp HDF5 file, or a damaged one ({_why(e)})") from None


def quantify(ds, registry=None):
    """`ds` (a Dataset of a granwarp file from open_result, or a sweep's DataTree) with every variable that has a unit as a
    pint quantity in it (pint-xarray's `ds.pint.quantify`): a force in grain_weight, a stress in
    grain_weight / grain_diameter, read from each variable's `granwarp_units` (the file's `units` is "1"
    for these: UDUNITS does not know granwarp's units), in `registry` (cf_xarray's by default, with
    granwarp's units defined). Needs pint-xarray (granwarp[xarray])."""
    try:
        import pint_xarray  # noqa: F401  (registers the .pint accessor)
    except ImportError:
        raise GranwarpError(
            "quantities need pint-xarray: pip install 'granwarp[xarray]' (or pip install pint-xarray)"
        ) from None
    registry = define_units(registry)
    if hasattr(ds, "map_over_datasets"):  # a sweep's DataTree: each node
        return ds.map_over_datasets(lambda node: quantify(node, registry))
    units = {n: pint_units(str(n), ds[n].attrs) for n in ds.variables}
    return ds.pint.quantify({n: u for n, u in units.items() if u is not None}, unit_registry=registry)


def _labelled(ds):
    """A Dataset whose dimensions labelled by text (a comparison's `model` by `model_name`, a swept
    text key D by `D_label`) are indexed by that text, as `ds.sel(model="q")` wants."""
    for dim in list(ds.dims):
        for label in (f"{dim}_name", f"{dim}_label"):
            if label in ds.variables and ds[label].dims == (dim,) and ds[label].dtype.kind in "OUS":
                attrs = dict(ds[label].attrs) if label.endswith("_label") else dict(ds[dim].attrs)
                ds = ds.assign_coords({dim: (dim, ds[label].values.astype(str), attrs)})
                if label.endswith("_label"):
                    ds = ds.drop_vars(label)
    return ds


def _sweep_groups(path: Path) -> list[str] | None:
    """The groups a sweep file names in its sweep_groups attribute, each checked to be there (None: not
    a sweep); the whole file checked for links out of itself first."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            no_external_links(f, path)
            names = f.attrs.get("sweep_groups")
            if names is None:
                return None
            names = _attribute(str(path), "sweep_groups", names).split(", ")
            if len(names) > MAX_SWEEP_RUNS:
                raise GranwarpError(
                    f"{path}: names {len(names)} sweep groups; a granwarp sweep has at most {MAX_SWEEP_RUNS}"
                )
            for name in names:
                if not isinstance(_member(f, name, str(path)), h5py.Group):
                    raise GranwarpError(f"{path}: no group {cut(name)!r} (its sweep_groups attribute names it)")
            return names
    except (OSError, KeyError, TypeError, ValueError, RuntimeError) as e:
        raise GranwarpError(f"{path}: not a granwarp HDF5 file ({_why(e)})") from None


def _why(e: Exception) -> str:
    """An exception in a few words for a one-line message: its type and its text, cut."""
    return line(f"{type(e).__name__}: {e}" if not isinstance(e, OSError) else e)


__all__ = [
    "datasets_table",
    "legacy_pf",
    "load_summary",
    "network_variables",
    "open_result",
    "quantify",
    "provenance",
    "result_coords",
    "sweep_table",
    "write_datasets",
    "write_summary",
    "write_sweep",
    "write_table",
]
