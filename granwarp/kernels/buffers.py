"""The arrays a batch of piles runs on, grouped as Warp structs (mujoco_warp's Model / Data split).

`buffer_types(T, observables, parts)` returns, for the kernels' float type T, the registry of observables
and the plan's model components (model.parts_of):

- Model: what a launch reads and never writes (the batch's pile indices, the seed, the tolerances, the
  measured depths, and one field per model component with a device part: `Model.field`, the angle
  field's own struct of parameters);
- State: a pile's row buffers, carried between row-chunk launches (loads of this row and the next in
  two halves, the angles, the bonds' x capacities, the pushes, the bond forces of the row, the row's
  span, the error slot);
- Outputs: each row's width, and one field per registered observable with a device part
  (`Outputs.<name>`, the observable's own struct of parameters and outputs; the caller passes the registry,
  so the device layer never imports the observables above it);
- Network: the full force network of the rows of one launch (only when a plan keeps it).

Where the plan's rollover rule re-angles rolled grains (model/reangle.py), State also holds each site's
mark (re-angled in its row, `ra`) and the row's count of re-angled sites and passes (`ra_count`), and
Network the bond angles as solved (t1, t2). Where the plan's contact law tilts its links
(model/tilted.py), State holds the cos and sin of each site's right link (tc, ts), and the capacity arrays
hi, lo are twice as wide: a site's slope of the rollover equations (cr, cl) at slot cap + s.

Both strategies (thread.py, block.py) take (r_begin, r_end, Model, State, Outputs, Network),
so a buffer is added in one place. Arrays a plan does not use are (1, ...) placeholders, never read:
the code that would touch them is specialised away.
"""

import functools
from typing import NamedTuple

import warp as wp

_DTYPES = {"float64": wp.float64, "float32": wp.float32}


def dtype_of(plan):
    """The kernels' float type for a plan's precision."""
    return _DTYPES[plan.precision]


def _struct(name: str, T, fields: dict, parts: tuple):
    tag = "_".join([T.__name__, *(str(c.name) for c in parts)])
    return wp.struct(
        type(name, (), {"__annotations__": fields, "__module__": __name__, "__qualname__": f"{name}_{tag}"})
    )


def _with_fields(cls, on: bool, tag: str = "reangle", **fields):
    """cls with these fields added at its end where on (and a name of its own, so that Warp never takes it
    for the plain struct), else cls as it is."""
    if on:
        cls.__annotations__ = {**cls.__annotations__, **fields}
        cls.__qualname__ = f"{cls.__qualname__}_{tag}"
    return cls


class BufferTypes(NamedTuple):
    Model: type
    State: type
    Outputs: type
    Network: type
    store_network: object
    store_network_angles: object


@functools.cache
def buffer_types(T, observables: tuple, parts: tuple) -> BufferTypes:
    # what every plan's Model has, then each model component's own struct (Model.field, ...; model/),
    # as the observables have theirs in Outputs
    model_fields = {
        "n_rows": int,
        "cap": int,  # slots per row buffer
        "seed": wp.uint32,
        "weight": T,
        "tol": T,
        "max_iter": int,
        "layer_width": int,
        "top_load": T,
        "top_site": int,
        "pile_ids": wp.array(dtype=wp.int32),
        "depth_slot": wp.array(dtype=wp.int32),  # row -> index of its measured depth, or -1
    }
    for c in parts:
        t = c.data_type(T)
        if t is not None:
            model_fields[str(c.kind)] = t
    Model = _struct("Model", T, model_fields, parts)
    # a rollover rule that re-angles rolled grains (model/reangle.py) adds its row state and the network's
    # angles; every other plan's structs are today's
    reangles = parts.rollover.reangles

    class State:
        V: wp.array2d(dtype=T)  # (P, 2 cap): this row's loads and the next row's
        Ax: wp.array2d(dtype=T)
        t1: wp.array2d(dtype=T)  # (P, cap) from here on: the bond angles, or
        t2: wp.array2d(dtype=T)  # their cos and sin taken once at setup (the
        c1: wp.array2d(dtype=T)  # strategy's choice: Strategy.caches_trig)
        s1: wp.array2d(dtype=T)
        c2: wp.array2d(dtype=T)
        s2: wp.array2d(dtype=T)
        hi: wp.array2d(dtype=T)
        lo: wp.array2d(dtype=T)
        R: wp.array2d(dtype=T)
        L: wp.array2d(dtype=T)
        F1: wp.array2d(dtype=T)
        F2: wp.array2d(dtype=T)
        s0: wp.array(dtype=wp.int32)
        n: wp.array(dtype=wp.int32)
        err_code: wp.array(dtype=wp.int32)
        err_row: wp.array(dtype=wp.int32)
        err_value: wp.array(dtype=wp.float64)
        res_max: wp.array(dtype=wp.float64)
        counts: wp.array2d(dtype=wp.int64)  # benchmark-only event counters (block.COUNTERS); unset
        # (null) in a run, touched only by a kernel built to count

    State = _with_fields(State, reangles, ra=wp.array2d(dtype=wp.int32), ra_count=wp.array2d(dtype=wp.int32))
    # tilted links (model/tilted.py): cos and sin of the link to each site's right; hi and lo are then
    # (P, 2 cap), the slopes cr, cl at cap + s
    State = wp.struct(
        _with_fields(State, parts.contact.tilted, "tilted", tc=wp.array2d(dtype=T), ts=wp.array2d(dtype=T))
    )

    fields = {"widths": wp.array2d(dtype=wp.int32)}  # (P, rows): always, the pile's shape and the sites solved
    for o in observables:
        t = o.data_type(T)
        if t is not None:
            fields[o.name] = t
    Outputs = _struct("Outputs", T, fields, ())

    class Network:
        s0: wp.array2d(dtype=wp.int32)  # (P, rows of the launch)
        V: wp.array3d(dtype=T)  # (P, rows of the launch, cap)
        Ax: wp.array3d(dtype=T)
        f1: wp.array3d(dtype=T)
        f2: wp.array3d(dtype=T)
        R: wp.array3d(dtype=T)
        L: wp.array3d(dtype=T)

    Network = wp.struct(_with_fields(Network, reangles, t1=wp.array3d(dtype=T), t2=wp.array3d(dtype=T)))

    @wp.func
    def store_network(net: Network, p: int, i: int, j: int, V: T, Ax: T, f1: T, f2: T, R: T, L: T):
        net.V[p, i, j] = V
        net.Ax[p, i, j] = Ax
        net.f1[p, i, j] = f1
        net.f2[p, i, j] = f2
        net.R[p, i, j] = R
        net.L[p, i, j] = L

    store_network_angles = None
    if reangles:

        @wp.func
        def store_network_angles(net: Network, p: int, i: int, j: int, t1: T, t2: T):
            net.t1[p, i, j] = t1
            net.t2[p, i, j] = t2

    return BufferTypes(Model, State, Outputs, Network, store_network, store_network_angles)
