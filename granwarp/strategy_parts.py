"""What both strategies (thread_strategy.py, block_strategy.py) are built from, for one plan.

`strategy_parts(plan)` gathers, by name, the kernels' float type and geometry, the buffers' structs
(buffers.py), the lattice (lattice.py), the row setup (row_setup.py), the row solver (row_solver.py) and
the plan's composed observables (observables/device.py). The strategies differ only in how they map
this work to threads.
"""

import functools
from types import SimpleNamespace

from .buffers import buffer_types, dtype_of
from .lattice import lattice_funcs
from .observables.device import observers
from .row_setup import row_setup
from .row_solver import make_row_solver


@functools.cache
def strategy_parts(plan, cache_trig: bool = True) -> SimpleNamespace:
    T = dtype_of(plan)
    periodic = plan.geometry == "layer"
    bt = buffer_types(T)
    lat = lattice_funcs(periodic, plan.field)
    rs = row_setup(T, periodic, plan.field, plan.rollover, cache_trig)
    return SimpleNamespace(
        T=T, periodic=periodic, zero=T(0.0),
        Model=bt.Model, State=bt.State, Outputs=bt.Outputs, Network=bt.Network, store_network=bt.store_network,
        slot_k=lat.slot_k, draw_angles=lat.draw_angles,
        setup_site=rs.setup_site, outward_site=rs.outward_site, add_site=rs.add_site,
        settled_loads=rs.settled_loads, bond_trig=rs.bond_trig,
        solver=make_row_solver(T, periodic), obs=observers(plan, T, cache_trig),
    )
