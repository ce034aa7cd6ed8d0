"""A summary variable (dims, data, CF attributes), as every observable and file writer builds them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Var:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)


# granwarp's own scales are not units UDUNITS knows ("W" would read as watts, "grain diameter" and
# "sites" not at all): CF gets "1" (a number in granwarp's scale), the scale goes to `granwarp_unit`
# and into the long name
_CF_UNITS = {"1", "s", "degree", "rad"}


def cf_attrs(units: str, long_name: str, **more) -> dict:
    if units in _CF_UNITS:
        return {"units": units, "long_name": long_name, **more}
    return {"units": "1", "granwarp_unit": units, "long_name": f"{long_name} [in units of {units}]", **more}

