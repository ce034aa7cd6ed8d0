"""Host side of both strategies: buffers, launches in row chunks, error checks, batch outputs.

`run_batch` advances a batch of piles through all rows and returns what the Plan asked for as
NumPy arrays. Nothing here touches physics; it only maps work to kernel launches. The observables'
buffers are allocated and read back by the observables themselves (observables/, REGISTRY), so
nothing here names one.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..core.errors import SolverError
from ..core.plan import (
    ERR_CAPACITY,
    ERR_FIELD,
    ERR_FORCE_SITE,
    ERR_NONFINITE,
    ERR_NOT_CONVERGED,
    Launch,
    Params,
    Plan,
    growth_limit,
    row_capacity,
    v_scale_for,
    with_flags,
)
from ..core.runtime import init_warp
from ..kernels.buffers import buffer_types, dtype_of
from ..kernels.row_step import init_kernel
from ..kernels.strategies import strategy as strategy_of
from ..model import parts_of
from ..observables import REGISTRY


def row_plans(plan: Plan) -> tuple[Plan, Plan]:
    """The sweep's two builds: (rows where nothing is measured, measured rows). The observables of the
    measured depths and the floor touch a handful of rows; built into every row's code they cost
    registers everywhere (on CUDA: fewer blocks per SM for the whole run). So the other rows run a
    kernel without them and each measured row (and the bottom row) a launch of the full plan.
    A network plan (small piles; its rows are stored per launch) keeps one build."""
    measured = [o for o in REGISTRY if o.measured and o.enabled(plan)]
    if plan.network or not measured:
        return plan, plan
    return with_flags(plan, **{o.flag: False for o in measured}), plan


def special_rows(plan: Plan, params: Params) -> set[int]:
    """The rows that run the full plan's kernel: those the enabled measured observables measure."""
    rows: set[int] = set()
    for o in REGISTRY:
        if o.measured and o.enabled(plan):
            rows |= o.special_rows(params)
    return rows


def uses_depths(plan: Plan) -> bool:
    return any(o.uses_depths and o.enabled(plan) for o in REGISTRY)


def row_segments(r0: int, r1: int, special: set[int]) -> list[tuple[int, int, bool]]:
    """[r0, r1) cut into (begin, end, is_special) runs, each special row alone."""
    out, a = [], r0
    for r in sorted(x for x in special if r0 <= x < r1):
        if a < r:
            out.append((a, r, False))
        out.append((r, r + 1, True))
        a = r + 1
    if a < r1:
        out.append((a, r1, False))
    return out


def prepare(plan: Plan, device: str = "cpu", launch: Launch = Launch()) -> float:
    """Build (or load from Warp's kernel cache) the kernels of a plan; returns the seconds it took,
    so that run times can be quoted without compilation."""
    init_warp()
    t0 = time.perf_counter()
    dev = wp.get_device(device)
    strat = strategy_of(launch)
    init_kernel(plan, REGISTRY, strat.caches_trig).module.load(dev, 1 if dev.is_cpu else 256)
    for p in dict.fromkeys(row_plans(plan)):
        strat.load(strat.kernel(p, REGISTRY), dev)
    return time.perf_counter() - t0


@dataclass
class BatchSetup:
    """What an observable's `allocate` sizes its buffers by: the batch, its plan and parameters."""

    plan: Plan
    params: Params
    P: int  # pile entries
    M: int  # rows
    D: int  # measured depths
    cap: int  # slots per row buffer
    T: type  # the kernels' float type
    device: str
    v_scale: np.ndarray  # (D,) a load scale near each measured row's mean V
    force_scale: np.ndarray | None = None  # response: per pile entry, the extra force's magnitude

    def empty(self, shape, dtype, used: bool = True):
        """Zeros of `shape`, or a (1, ...) placeholder of its rank where the plan does not use them."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        return wp.zeros(shape if used else (1,) * len(shape), dtype=dtype, device=self.device)

    def array(self, values, dtype):
        return wp.array(np.asarray(values), dtype=dtype, device=self.device)


@dataclass
class BatchOutput:
    plan: Plan
    pile_ids: np.ndarray
    capacity: int
    res_max: np.ndarray  # (P,) largest fixpoint residual / row max V
    bottom_s0: np.ndarray  # (P,) slot span of the bottom row
    bottom_n: np.ndarray
    widths: np.ndarray  # (P, M) sites per row
    network: dict[str, np.ndarray] = field(default_factory=dict)
    data: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # observable name -> its read-back

    def slot_k(self, slots: np.ndarray, row: int) -> np.ndarray:
        par = row % 2
        if self.plan.geometry == "layer":
            return 2 * slots + par
        return 2 * slots - self.capacity + par


_REASONS = {
    ERR_NOT_CONVERGED: "rollover fixpoint did not converge within {max_iter} sweep pairs "
    "(residual {value:.3g} of the row's largest V, tolerance {tol:.3g})",
    ERR_NONFINITE: "a load or force became NaN or infinite",
    ERR_CAPACITY: "the row grew wider than the row buffer ({cap} slots; raise run.capacity, or set it to 0 "
    "to let it grow)",
    ERR_FIELD: "the pile, with its buttresses, grows outside the columns of the given angle arrays",
    ERR_FORCE_SITE: "the response force's site (response.x) is not a site of its row (response.row)",
}


# why a row with tilted links stops (docs/model.md, "Non-horizontal links", "The row's fixpoint")
_TILTED_NOT_CONVERGED = (
    "; with tilted links a row below grains lifted by the pushes (a load from above V < 0) can have several "
    "consistent rolling patterns, or none, and its sweeps can cycle: the law gives that pile no answer from "
    "this row down (a smaller contact.tilt_deg or fewer rows)"
)


def _check_errors(st, pile_ids, params, cap, tilted: bool = False) -> None:
    codes = st.err_code.numpy()
    bad = np.flatnonzero(codes)
    if len(bad):
        i = bad[0]
        reason = _REASONS[int(codes[i])].format(
            max_iter=params.max_iterations, value=st.err_value.numpy()[i], tol=params.tolerance, cap=cap
        )
        if tilted and int(codes[i]) == ERR_NOT_CONVERGED:
            reason += _TILTED_NOT_CONVERGED
        raise SolverError(int(pile_ids[i]), int(st.err_row.numpy()[i]), reason)


def run_batch(
    plan: Plan,
    params: Params,
    pile_ids: np.ndarray,
    *,
    device: str = "cpu",
    launch: Launch = Launch(),
    capacity: int | None = None,
    angles: tuple[np.ndarray, np.ndarray] | None = None,
    chunk_rows: int | None = None,
    on_rows: Callable[[int], None] | None = None,
    on_network_rows: Callable[[int, int, BatchOutput], None] | None = None,
    force_scale: np.ndarray | None = None,
) -> BatchOutput:
    """Run piles `pile_ids` through every row. With capacity None, a row buffer that overflows is
    doubled and the batch rerun (a pile is a pure function of its index, so nothing changes).

    on_rows(n) is called after each chunk of n rows; with a network plan, on_network_rows(r0, r1, part)
    gets the rows [r0, r1) of every pile as they are solved (part.network and part.widths hold those
    rows only), so a recording can stream while the run goes on."""
    init_warp()
    auto = capacity is None
    rule = parts_of(plan).rollover
    cap = capacity or row_capacity(plan, params, rule.widening(lambda key: rule.option(params, key)))
    # a rerun (the buffers grew) repeats rows: report only rows beyond the furthest reached, so that
    # progress never counts a row twice (nor passes 100%)
    reached = 0
    attempt = 0

    def rows_done(n: int) -> None:
        nonlocal reached, attempt
        attempt += n
        if attempt > reached:
            on_rows(attempt - reached)
            reached = attempt

    while True:
        attempt = 0
        try:
            return _run_batch(
                plan,
                params,
                pile_ids,
                device,
                launch,
                cap,
                angles,
                chunk_rows,
                rows_done if on_rows is not None else None,
                on_network_rows,
                force_scale,
            )
        except SolverError as e:
            if not (auto and e.reason.startswith("the row grew wider")) or cap > growth_limit(params.rows):
                raise
            cap *= 2


def _state(bt, setup: BatchSetup, strat):
    P, cap, T, plan, empty = setup.P, setup.cap, setup.T, setup.plan, setup.empty
    st = bt.State()
    st.V, st.Ax = empty((P, 2 * cap), T), empty((P, 2 * cap), T)
    # tilted links (model/tilted.py) keep a site's slopes beside its capacities, and its right link's cos, sin
    tilted = parts_of(plan).contact.tilted
    st.hi, st.lo = (empty((P, 2 * cap if tilted else cap), T) for _ in range(2))
    st.R, st.L = (empty((P, cap), T) for _ in range(2))
    trig = strat.caches_trig
    # re-angling starts from the angles, so a strategy that keeps cos and sin keeps them too
    reangles = parts_of(plan).rollover.reangles
    st.t1, st.t2 = (empty((P, cap), T, not trig or reangles) for _ in range(2))
    st.c1, st.s1, st.c2, st.s2 = (empty((P, cap), T, trig) for _ in range(4))
    # the row's bond forces, for a strategy that gathers them and for observables that read them after the
    # site pass
    keep = strat.keeps_row_forces or any(o.reads_row_forces and o.enabled(plan) for o in REGISTRY)
    st.F1, st.F2 = empty((P, cap), T, keep), empty((P, cap), T, keep)
    st.s0, st.n = empty(P, wp.int32), empty(P, wp.int32)
    st.err_code, st.err_row = empty(P, wp.int32), empty(P, wp.int32)
    st.err_value, st.res_max = empty(P, wp.float64), empty(P, wp.float64)
    if reangles:
        st.ra, st.ra_count = empty((P, cap), wp.int32), empty((P, 2), wp.int32)
    if tilted:
        st.tc, st.ts = empty((P, cap), T), empty((P, cap), T)
    return st


def _model(bt, setup: BatchSetup, pile_ids, angles, depth_slot):
    params, T, device, cap = setup.params, setup.T, setup.device, setup.cap
    m = bt.Model()
    m.n_rows, m.cap = setup.M, cap
    m.seed = wp.uint32(params.seed & 0xFFFFFFFF)
    m.weight, m.tol, m.max_iter = T(params.weight), T(params.tolerance), int(params.max_iterations)
    m.layer_width, m.top_load, m.top_site = params.layer_width, T(params.top_load), params.top_load_site
    m.pile_ids = wp.array(np.asarray(pile_ids, dtype=np.int32), dtype=wp.int32, device=device)
    # each model component's own struct, set from the batch's parameters (the array field: the given angles)
    for c in parts_of(setup.plan):
        t = c.data_type(T)
        if t is not None:
            setattr(m, str(c.kind), c.fill(t(), params, angles, device, setup.empty))
    m.depth_slot = wp.array(depth_slot, dtype=wp.int32, device=device)
    return m


def _setup(plan, params, pile_ids, device, cap, force_scale):
    T = dtype_of(plan)
    M = params.rows
    D = len(params.depths)
    depths_used = uses_depths(plan)
    if depths_used and D == 0:
        raise ValueError("a plan that measures depths needs Params.depths")
    depth_slot = np.full(M if depths_used else 1, -1, dtype=np.int32)
    for d, r in enumerate(params.depths):
        depth_slot[r] = d
    v_scale = np.array([v_scale_for(plan, params, r) for r in params.depths] or [1.0])
    setup = BatchSetup(
        plan=plan,
        params=params,
        P=len(pile_ids),
        M=M,
        D=D,
        cap=cap,
        T=T,
        device=device,
        v_scale=v_scale,
        force_scale=force_scale,
    )
    return setup, depth_slot


def _run_batch(
    plan, params, pile_ids, device, launch, cap, angles, chunk_rows, on_rows, on_network_rows, force_scale=None
) -> BatchOutput:
    if plan.geometry == "pile":
        cap += cap % 2
    setup, depth_slot = _setup(plan, params, pile_ids, device, cap, force_scale)
    P, M, T, empty = setup.P, setup.M, setup.T, setup.empty
    strat = strategy_of(launch)
    bt = buffer_types(T, REGISTRY, parts_of(plan))
    st = _state(bt, setup, strat)
    m = _model(bt, setup, pile_ids, angles, depth_slot)
    out_b = bt.Outputs()
    out_b.widths = empty((P, M), wp.int32)  # always: the pile's shape, and the sites solved
    for o in REGISTRY:
        if o.data_type(T) is not None:
            setattr(out_b, o.name, o.allocate(setup, o.enabled(plan)))
    step = chunk_rows or M
    # rows of the network are written per launch (row r at r - r_begin) and copied out after it
    net = bt.Network()
    net.s0 = empty((P, step), wp.int32, plan.network)
    net.V, net.Ax, net.f1, net.f2, net.R, net.L = (empty((P, step, cap), T, plan.network) for _ in range(6))
    reangles = parts_of(plan).rollover.reangles
    if reangles:
        net.t1, net.t2 = (empty((P, step, cap), T, plan.network) for _ in range(2))

    wp.launch(init_kernel(plan, REGISTRY, strat.caches_trig), dim=P, device=device, inputs=[m, st])
    plain, full = row_plans(plan)
    special = special_rows(plan, params) if plain != full else set()
    kernels = {False: strat.kernel(plain, REGISTRY), True: strat.kernel(full, REGISTRY)}
    net_parts = []
    for r0 in range(0, M, step):
        r1 = min(M, r0 + step)
        for a, b, measured in row_segments(r0, r1, special):
            strat.launch(kernels[measured], P, [a, b, m, st, out_b, net], device)
        if on_rows is not None:
            wp.synchronize_device(device)
            on_rows(r1 - r0)
        if plan.network:
            _check_errors(st, pile_ids, params, cap, parts_of(plan).contact.tilted)
            part = _network_rows(net, r1 - r0, reangles)
            if on_network_rows is not None:
                view = _output(plan, pile_ids, cap, st, out_b.widths.numpy()[:, r0:r1])
                view.network = part
                on_network_rows(r0, r1, view)
            else:
                net_parts.append(part)
    _check_errors(st, pile_ids, params, cap, parts_of(plan).contact.tilted)
    out = _output(plan, pile_ids, cap, st, out_b.widths.numpy())
    for o in REGISTRY:
        if o.data_type(T) is not None and o.enabled(plan):
            out.data[o.name] = o.read(getattr(out_b, o.name), setup)
    if net_parts:
        out.network = {name: np.concatenate([p[name] for p in net_parts], axis=1) for name in net_parts[0]}
    return out


def _network_rows(net, rows: int, angles: bool) -> dict[str, np.ndarray]:
    names = ("V", "Ax", "f1", "f2", "R", "L") + (("t1", "t2") if angles else ())
    part = {name: getattr(net, name).numpy()[:, :rows].copy() for name in names}
    part["s0"] = net.s0.numpy()[:, :rows].copy()
    return part


def _output(plan, pile_ids, cap, st, widths) -> BatchOutput:
    return BatchOutput(
        plan=plan,
        pile_ids=np.asarray(pile_ids),
        capacity=cap,
        res_max=st.res_max.numpy(),
        bottom_s0=st.s0.numpy(),
        bottom_n=st.n.numpy(),
        widths=widths,
    )
