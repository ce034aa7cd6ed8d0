"""A sweep's file as a grid: one dimension per swept key.

The root of a sweep's file holds one dimension per swept key, named as `scene.sweep_name` names it
(`sweep_rows`, `sweep_angles_max_deg`, ...) with the key's values in the scene's order, and
`sweep_group` over all of them: the group (a full summary) of the sub-run at each point. A product
sweep's sub-runs fill the grid, one at each point. `sweep_result` reads the groups back as an
xarray.DataTree: at its root every variable the sub-runs share over coordinates that agree, stacked
over the grid (one N-dimensional Dataset), below it one node per sub-run with all of its own. Nothing
is padded with NaN: a variable over a coordinate that differs between sub-runs (`row` where `rows` is
swept, the floor's `x`, which the piles' spread decides) stays in each node, and an integer histogram
stays integer. Files of granwarp's earlier layout (a flat `sweep` dimension with one coordinate per
swept key along it) are read the same way.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.errors import GranwarpError
from ..core.text import cut
from ..scene import MAX_SWEEP_RUNS

PREFIX = "sweep_"
GROUP = "sweep_group"  # the root's variable: the group of each point of the grid
FLAT = "sweep"  # the earlier layout's one dimension


def swept_names(params: dict) -> list[str]:
    """The swept keys' names among a sub-run's attributes (those granwarp's sweep_name gives)."""
    return [k for k in params if k.startswith(PREFIX) and k not in (GROUP, "sweep_groups")]


def grid_points(points: list[dict], names: list[str]) -> tuple[dict[str, list], list[tuple[int, ...]]]:
    """The grid of a sweep: each swept name's values in the order the sub-runs first take them (the
    scene's order, for sub-runs in the order of its product), and each sub-run's index on it. Sub-runs
    that are not every combination of those values exactly once are a GranwarpError."""
    if not points:
        raise GranwarpError("a sweep with no sub-runs")
    values: dict[str, list] = {k: [] for k in names}
    for p in points:
        for k in names:
            if k not in p:
                raise GranwarpError(f"a sub-run of the sweep has no value of {cut(k)} (the others have)")
            if not any(_same(p[k], v) for v in values[k]):
                values[k].append(p[k])
    index = [tuple(next(i for i, v in enumerate(values[k]) if _same(p[k], v)) for k in names) for p in points]
    size = math.prod(len(v) for v in values.values())
    if len(set(index)) != len(index) or len(index) != size:
        sizes = " x ".join(str(len(v)) for v in values.values())
        raise GranwarpError(
            f"the sweep's {len(points)} sub-runs are not every combination of their swept values once "
            f"({sizes} = {size} combinations of {', '.join(names)})"
        )
    return values, index


def _same(a, b) -> bool:
    return bool(a == b)  # 1 and 1.0 are one value, as the scene's check for repeated values takes them


def coordinate(values: list) -> np.ndarray:
    """A swept key's values as a coordinate: numbers as numbers, text as fixed-length UTF-8."""
    if any(isinstance(v, (str, bytes)) for v in values):
        return text_array([v if isinstance(v, str) else str(v) for v in values])
    return np.asarray(values)


def text_array(values) -> np.ndarray:
    """Text as fixed-length UTF-8 bytes (written with `_Encoding = "utf-8"`, which netCDF readers decode)."""
    encoded = np.vectorize(lambda s: s.encode("utf-8"), otypes=[object])(np.asarray(values, dtype=object))
    return np.asarray(encoded.tolist(), dtype=bytes)


def group_grid(names: list[str], index: list[tuple[int, ...]], shape: tuple[int, ...]) -> np.ndarray:
    """The grid of group names (sweep_group): the group of the sub-run at each point."""
    grid = np.empty(shape, dtype=object)
    for name, at in zip(names, index):
        grid[at] = name
    return grid


# ---- reading -----------------------------------------------------------------------------------


def sweep_result(path: Path, root, parts: dict):
    """The sub-runs of the sweep file at `path` (its root Dataset and each group's, by name) as an
    xarray.DataTree. Its root is the grid: the swept keys' coordinates, `sweep_group`, and every
    variable the sub-runs share (held by each over the same dimensions, whose coordinates agree in
    all: lambda and alpha always) over the grid's dimensions first. Below it one node per sub-run,
    named by its group, with all of its variables and its swept values as scalar coordinates; the
    shared ones are views of the root's arrays, not copies."""
    import xarray as xr

    root, index = _grid(path, root, list(parts))
    for name in parts:
        if "/" in name:
            raise GranwarpError(f"{path}: sweep group {cut(name)!r} is not a plain name")
    parts = {name: _respelled(p) for name, p in parts.items()}
    shared = _shared_variables(list(parts.values()))
    stacked = _stacked({index[n]: p[shared] for n, p in parts.items()}, root) if shared else xr.Dataset()
    top = xr.merge([root, stacked], compat="override", join="exact", combine_attrs="override")
    top = top.assign_attrs({**stacked.attrs, **root.attrs})
    dims = root[GROUP].dims
    nodes = {}
    for name, p in parts.items():
        point = dict(zip(dims, index[name]))
        view = top[shared].isel(point).drop_vars(GROUP)
        node = p.drop_vars(shared).assign({v: view[v] for v in shared})[list(p.data_vars)]
        nodes[name] = node.assign_coords({d: top[d].values[i] for d, i in point.items()})
    return xr.DataTree.from_dict({"/": top, **nodes})


def _stacked(at: dict, root):
    """The sub-runs' datasets (by their index on the grid) as one, each variable over the grid's
    dimensions first: their coordinates agree (join="exact"), so no value is filled in."""
    import xarray as xr

    grid = root[GROUP]
    joined = xr.combine_nested(
        _nested(at, grid.shape, ()),
        concat_dim=list(grid.dims),
        data_vars="all",
        coords="different",
        compat="equals",
        join="exact",
        combine_attrs="drop_conflicts",
    )
    # combine_nested puts the dimension of the innermost lists first: the grid's order restored
    return joined.transpose(*grid.dims, ...).assign_coords(root.coords)


def _nested(at: dict, shape: tuple, prefix: tuple):
    if len(prefix) == len(shape):
        return at[prefix]
    return [_nested(at, shape, (*prefix, i)) for i in range(shape[len(prefix)])]


def _shared_variables(parts: list) -> list[str]:
    """The variables every sub-run holds over the same dimensions, each of which has the same
    coordinate values in every sub-run."""
    first = parts[0]

    def same(d) -> bool:
        return all(
            p.sizes.get(d) == first.sizes[d]
            and (d in p.indexes) == (d in first.indexes)
            and (d not in first.indexes or p.indexes[d].equals(first.indexes[d]))
            for p in parts
        )

    return [
        v
        for v in first.data_vars
        if all(v in p.data_vars and p[v].dims == first[v].dims for p in parts) and all(same(d) for d in first[v].dims)
    ]


def _one_spelling(attrs: dict) -> dict:
    """A sub-run's attributes with its swept keys named as sweep_name names them (the earlier layout
    wrote sweep_angles.max_deg)."""
    return {(k.replace(".", "_") if k.startswith(PREFIX) else k): v for k, v in attrs.items()}


def _respelled(ds):
    out = ds.copy(deep=False)
    out.attrs = _one_spelling(ds.attrs)
    return out


def swept_values(attrs: dict) -> dict:
    """A sub-run's swept values from its attributes, by the names sweep_name gives (in files of either
    layout)."""
    spelled = _one_spelling(attrs)
    return {k: spelled[k] for k in swept_names(spelled)}


def _grid(path: Path, root, groups: list[str]) -> tuple:
    """The root as a grid (an earlier-layout root turned into one) and each group's index on it."""
    if GROUP not in root.variables:
        raise GranwarpError(f"{path}: a sweep file without its {GROUP} variable")
    if root[GROUP].dims == (FLAT,):
        root = _flat_to_grid(path, root)
    grid = root[GROUP]
    for d in grid.dims:
        if d not in root.coords or root[d].dims != (d,):
            raise GranwarpError(f"{path}: {GROUP} is over {cut(d)}, which the file gives no values")
    if grid.size > MAX_SWEEP_RUNS:
        raise GranwarpError(f"{path}: a grid of {grid.size} sub-runs; a granwarp sweep has at most {MAX_SWEEP_RUNS}")
    index = {}
    for at in np.ndindex(grid.shape):
        name = grid.values[at]
        name = name.decode("utf-8", "replace") if isinstance(name, bytes) else str(name)
        if name in index or name not in groups:
            raise GranwarpError(
                f"{path}: {GROUP} names {cut(name)!r} "
                + ("twice" if name in index else "where its sweep_groups attribute does not")
            )
        index[name] = at
    if len(index) != len(groups):
        missing = next(g for g in groups if g not in index)
        raise GranwarpError(f"{path}: sweep group {cut(missing)!r} is at no point of its {GROUP}")
    return root, index


def _flat_to_grid(path: Path, root):
    """A root of the earlier layout (`sweep_group` and the swept keys along one `sweep` dimension) as a
    grid, where its sub-runs are every combination of their values; a GranwarpError otherwise."""
    import xarray as xr

    names = [k for k in swept_names(dict(root.coords)) if root[k].dims == (FLAT,)]
    points = [{k: _plain(root[k].values[i]) for k in names} for i in range(root.sizes[FLAT])]
    # the keys in the order of the product the sub-runs follow: the outermost changes least often
    names.sort(key=lambda k: sum(not _same(a[k], b[k]) for a, b in zip(points, points[1:])))
    try:
        values, index = grid_points(points, names)
    except GranwarpError as e:
        raise GranwarpError(
            f"{path}: a sweep file of granwarp's earlier layout (a flat `sweep` dimension) whose sub-runs "
            f"cannot be laid on a grid: {e}; read its groups one by one with "
            f'xarray.open_dataset(path, engine="h5netcdf", group=...)'
        ) from None
    shape = tuple(len(values[k]) for k in names)
    grid = group_grid([str(g) for g in root[GROUP].values], index, shape)
    coords = {k: xr.Variable((k,), np.asarray(values[k]), root[k].attrs) for k in names}
    coords[GROUP] = xr.Variable(tuple(names), grid.astype(str), root[GROUP].attrs)
    return xr.Dataset(coords=coords, attrs=root.attrs)


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value
