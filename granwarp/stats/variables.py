"""A summary variable (dims, data, CF attributes), as every observable and file writer builds them,
and the units granwarp's numbers are in.

Forces are in units of the grain weight W and lengths in grain diameters, so a `units` string names
those two units ("grain_weight", "grain_diameter", and products of them in UDUNITS syntax, such as
"grain_weight grain_diameter-1" for a 2D stress). Neither is a unit UDUNITS or pint knows ("W" would
read as watts): every file declares them in its `units_definitions` attribute (pint definitions, one
a line), and `define_units` adds them to a pint registry (cf_xarray's by default), which then reads
each variable's `units` as that unit, not as a plain number.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Var:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)


# granwarp's own dimensions: neither is a multiple of a unit pint knows, so each is its own base unit
UNITS_DEFINITIONS = "grain_weight = [grain_weight]\ngrain_diameter = [grain_diameter]"

# the scales the observables name -> the CF `units` string; counts (sites, bonds, rows) are numbers
_UNITS = {
    "W": "grain_weight",
    "W per grain": "grain_weight grain_diameter-1",  # a stress: bond force x bond length per site area
    "grain diameter": "grain_diameter",
    "sites": "1",
    "bonds": "1",
    "rows": "1",
}
_CF_UNITS = {"1", "s", "degree", "rad", *_UNITS.values()}


def cf_units(units: str) -> str:
    """The CF `units` string of one of granwarp's scales (or of a CF unit string, unchanged)."""
    if units in _CF_UNITS:
        return units
    if units not in _UNITS:
        raise ValueError(f"no CF units for {units!r} (known: {', '.join(sorted(_UNITS))})")
    return _UNITS[units]


def cf_attrs(units: str, long_name: str, **more) -> dict:
    return {"units": cf_units(units), "long_name": long_name, **more}


def define_units(registry=None):
    """Add granwarp's units (UNITS_DEFINITIONS) to a pint registry, cf_xarray's by default, and return
    it; units it already has are left as they are."""
    if registry is None:
        from cf_xarray.units import units as registry
    for line in UNITS_DEFINITIONS.splitlines():
        name = line.split("=")[0].strip()
        if name not in registry:
            registry.define(line)
    return registry


# Every statistic a summary writes without a `<name>_se` beside it, and why it needs none: each is
# exact for the piles of the run (a count, a maximum, a scale fixed before the run, a bin edge, a
# pile's own value), not an estimate of an ensemble mean with a sampling error. A trailing "*" covers
# every name with that prefix. tests/test_per_pile.py checks that every variable a run writes has its
# `_se` or a row here, and docs/outputs.md lists them.
EXACT = {
    "f_linear_bounds": "the edges of the linear bins of f, fixed",
    "f_log_bounds": "the edges of the logarithmic bins of f, fixed",
    "v_scale": "the histogram's unit of V, fixed before the run",
    "v_histogram": "counts of the run's inner sites",
    "tail_samples": "a count of the run's inner sites above tail_from (a straddled bin split by overlap)",
    "floor_balance_max": "the largest floor-balance error over the run's piles (a check: round-off)",
    "residual_max": "the largest fixpoint residual over the run's piles (a check: below the tolerance)",
    "site_balance_max": "the largest site-balance error over the run's piles (a check: round-off)",
    "iterations_max": "the most fixpoint sweep pairs over the run's piles (a cost, not an estimate)",
    "net_*": "a stored pile's own forces",
    "pile_*": "a pile's own value (the per-pile tables: resample them for errors, granwarp.stats.resample)",
}

# statistics of the response file that have no error yet (its noise floors are to give them one)
NO_SE_YET = {
    "response_peak_left": "position of the left peak of the mean response",
    "response_peak_right": "position of the right peak of the mean response",
    "response_peak_separation": "distance between the peaks",
    "response_changed_fraction": "fraction of piles whose response changed",
    "response_nonlinearity": "the response's departure from linearity in dF",
    "response_fy_spread": "pile-to-pile standard deviation of dV",
    "response_fx_spread": "pile-to-pile standard deviation of dAx",
    "response_balance_max": "the largest response-balance error (a check: round-off; exact)",
}


def error_note(name: str) -> str | None:
    """Why variable `name` has no `_se` (EXACT, NO_SE_YET), or None where it should have one."""
    for table in (EXACT, NO_SE_YET):
        if name in table:
            return table[name]
        for key, why in table.items():
            if key.endswith("*") and name.startswith(key[:-1]):
                return why
    return None
