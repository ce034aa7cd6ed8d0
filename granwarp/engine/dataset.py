"""A result as one table of coordinates, variables and attributes: what its HDF5 summary holds
(io/summary.py writes a Table) and what `Result.to_xarray()` gives (the same Table as an xarray Dataset),
so that the file and the Dataset agree by construction.

Every dimension has a coordinate (its values, `units`, `long_name`, and `axis` where it is a direction
of the lattice); every variable's attributes come from the table of stats/variables.py; every value `name` with a standard error `name_se` links to it by CF
`ancillary_variables`, and the error carries the value's `standard_name` with the CF modifier
`standard_error` where the value has a standard name.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np

from ..core.errors import GranwarpError
from ..core.version import __version__
from ..observables import REGISTRY
from ..scene import scene_to_toml
from ..stats.variables import UNITS_DEFINITIONS, Var, attributes, axis


@dataclass
class Table:
    """Coordinates (dimension name -> Var((name,), values, attrs)), variables and global attributes."""

    coords: dict[str, Var] = field(default_factory=dict)
    variables: dict[str, Var] = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

    def to_xarray(self):
        xr = import_xarray()
        coords = {n: xr.Variable(c.dims, np.asarray(c.data), dict(c.attrs)) for n, c in self.coords.items()}
        data = {n: xr.Variable(v.dims, np.asarray(v.data), dict(v.attrs)) for n, v in self.variables.items()}
        return xr.Dataset(data, coords=coords, attrs=dict(self.attrs))


def import_xarray():
    try:
        import xarray
    except ImportError:
        raise GranwarpError(
            "results as xarray need xarray: pip install 'granwarp[xarray]' (or pip install xarray h5netcdf)"
        ) from None
    return xarray


def coord_attrs(name: str, units: str | None = None, long_name: str | None = None) -> dict:
    """A coordinate's CF attributes: its row of the table (stats/variables.py), else the units (pint's
    name) and long name given; its CF `axis` where it is a direction of the lattice."""
    given = {k: v for k, v in (("units", units), ("long_name", long_name)) if v is not None}
    attrs = attributes(name, given or {"units": "1", "long_name": name})
    if axis(name):
        attrs["axis"] = axis(name)
    return attrs


def link_errors(variables: dict[str, Var]) -> dict[str, Var]:
    """Each value `name` with a `name_se` beside it names it in `ancillary_variables`; the error gets
    the value's standard name with the `standard_error` modifier (where the value has one)."""
    for name, var in variables.items():
        se = variables.get(name + "_se")
        if se is None or name.endswith("_se"):
            continue
        var.attrs["ancillary_variables"] = name + "_se"
        if "standard_name" in var.attrs:
            se.attrs["standard_name"] = f"{var.attrs['standard_name']} standard_error"
    return variables


def result_coords(result) -> dict[str, np.ndarray]:
    """Coordinate values of every dimension the result's variables use (each observable gives its own)."""
    coords = {"row": np.arange(result.scene.rows)}
    for o in REGISTRY:
        if o.name in result.observables:
            coords.update(o.coords(result.observables[o.name], result.scene))
    return coords


def network_variables(result) -> dict[str, Var]:
    """The stored full networks (Result.networks), flattened over sites, with their pile and row."""
    if not result.networks:
        return {}
    parts = {name: [] for name in ("pile", "row", "k", "V", "Ax", "f1", "f2", "R", "L")}
    for pile in sorted(result.networks):
        for r, row in enumerate(result.networks[pile]):
            parts["pile"].append(np.full(len(row.k), pile))
            parts["row"].append(np.full(len(row.k), r))
            for name in ("k", "V", "Ax", "f1", "f2", "R", "L"):
                parts[name].append(getattr(row, name))
    return {f"net_{n}": Var(("site",), np.concatenate(v)) for n, v in parts.items()}


def provenance(result, command_line: str | None = None) -> dict:
    import warp as wp

    s = result.scene
    return {
        "title": f"granwarp summary of scene {s.name}",
        "Conventions": "CF-1.8",
        "units_definitions": UNITS_DEFINITIONS,
        "granwarp_file": "summary",  # which command's file: summary, sweep, response, study, compare
        "scene_name": s.name,
        "scene_toml": scene_to_toml(s),
        "scene_source_toml": s.text,
        "granwarp_version": __version__,
        "warp_version": wp.config.version,
        "geometry": s.geometry,
        **({"layer_width": np.int64(s.layer_width)} if s.geometry == "layer" else {}),
        "backend": s.backend,
        "device": _device_name(result.device),
        "precision": s.precision,
        "seed": np.int64(s.seed),
        "piles": np.int64(result.n_piles),
        "rows": np.int64(s.rows),
        "sites_solved": np.int64(result.sites),
        "wall_time_s": np.float64(result.wall_time),
        "kernel_build_time_s": np.float64(result.build_time),
        "theta_mean_rad": np.float64(s.theta_mean),
        **{k: v for o in REGISTRY for k, v in o.summary_attrs(s).items()},
        "command_line": command_line if command_line is not None else " ".join(sys.argv),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _device_name(device: str) -> str:
    import platform

    import warp as wp

    if device == "cpu":
        return f"cpu ({platform.processor() or platform.machine()})"
    return f"{device} ({wp.get_device(device).name})"


def table(
    coords: dict[str, np.ndarray],
    variables: dict[str, Var],
    attrs: dict,
    coord_meta: dict[str, tuple[str, str]] | None = None,
) -> Table:
    """A Table of these variables: the coordinates of the dimensions they use (coord_meta: name ->
    (units, long name) for those the table of stats/variables.py does not describe), each variable's
    attributes from that table, errors linked, nothing infinite."""
    used = {d for v in variables.values() for d in v.dims}
    out = {}
    for d, values in coords.items():
        if d in used:
            units, long_name = (coord_meta or {}).get(d, (None, None))
            attrs_d = coord_attrs(d, units, long_name)
            if f"{d}_bounds" in variables:
                attrs_d["bounds"] = f"{d}_bounds"
            out[d] = Var((d,), np.asarray(values), attrs_d)
    for name, var in variables.items():
        bad = [d for d in var.dims if d not in out]
        if bad:
            raise RuntimeError(f"variable {name} uses dimensions {bad} without coordinates")
        if np.asarray(var.data).dtype.kind == "f" and not np.all(np.isfinite(var.data) | np.isnan(var.data)):
            raise RuntimeError(f"variable {name} holds an infinite value")
    variables = {n: Var(v.dims, v.data, attributes(n, v.attrs)) for n, v in variables.items()}
    # text along one dimension labels it (a comparison's model_name): a coordinate, not a variable
    labels = [n for n, v in variables.items() if len(v.dims) == 1 and np.asarray(v.data).dtype.kind in "OUS"]
    out.update({n: variables.pop(n) for n in labels})
    return Table(
        out, link_errors(variables), {"Conventions": "CF-1.8", "units_definitions": UNITS_DEFINITIONS, **attrs}
    )


def result_table(result, command_line=None, extra=None, extra_coords=None, extra_attrs=None) -> Table:
    """The Table of one run: its observables' variables, its stored networks, `extra` variables (with
    their `extra_coords`) and attributes beside them, and its provenance."""
    variables = result.variables()
    variables.update(network_variables(result))
    variables.update(extra or {})
    coords = result_coords(result)
    coords.update(extra_coords or {})
    if "net_k" in variables:
        coords["site"] = np.arange(len(variables["net_k"].data))
    return table(coords, variables, {**provenance(result, command_line), **(extra_attrs or {})})
