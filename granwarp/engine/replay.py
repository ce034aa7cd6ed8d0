"""Observables recomputed from stored networks, without solving: the host side of kernels/replay.py.

`replay(scene, networks)` fills the accumulators of the scene's observables from the rows of piles
solved before (pile index -> its rows, engine/networks.py RowForces), in batches merged as a run's are
(exact sums), and returns the Result a run of those piles with this scene would give, its diagnostics
and fixpoint residuals aside (they come from the solve). Each batch's buffers are the run's own
(engine/batch.py), so the observables read back what they read back in a run.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import warp as wp

from ..core.errors import GranwarpError
from ..core.plan import Launch
from ..core.runtime import init_warp
from ..kernels.buffers import buffer_types
from ..kernels.replay import replay_kernel
from ..kernels.strategies import ThreadStrategy
from ..model import parts_of
from ..observables import REGISTRY
from ..scene import Scene
from ..stats.exact import exact_device
from .batch import BatchOutput, _model, _setup, _state
from .ensemble import Result, accumulators, device_for
from .networks import RowForces

# what a batch's stored rows may take on the device (its piles x rows x slots x 6 values)
BATCH_BYTES = 256 << 20
# observables that only the solve can fill: replayed, they would be wrong, so a replay has them off
SOLVE_ONLY = ("diagnostics", "response")


def replay_problem(scene: Scene) -> str | None:
    """Why stored networks of this scene cannot be replayed (None: they can)."""
    plan = scene.plan()
    on = [f for f in SOLVE_ONLY if plan.has(f)]
    if on:
        return (
            f"observables.{on[0]}: comes from the solve (its sweeps and residuals), not from the stored "
            f"forces; it cannot be recomputed from a network"
        )
    if parts_of(plan).rollover.reangles:
        return (
            "rollover.reangle: the stored networks keep the angles drawn, not those of re-angled grains; "
            "their observables cannot be recomputed (simulate again)"
        )
    return None


def slots(geometry: str, k: np.ndarray, row, cap: int) -> np.ndarray:
    """The row-buffer slots of lattice indices k in rows `row` (kernels/lattice.py slot_k, inverted)."""
    par = row % 2
    return (k - par) // 2 if geometry == "layer" else (k + cap - par) // 2


def capacity_for(scene: Scene, networks: dict[int, list[RowForces]]) -> int:
    """Row-buffer slots that hold every stored row (a layer: its width)."""
    if scene.geometry == "layer":
        return scene.layer_width
    # a row's sites are consecutive: its ends are its widest
    widest = max(max(abs(int(row.k[0])), abs(int(row.k[-1]))) for rows in networks.values() for row in rows)
    cap = widest + 4
    return cap + cap % 2


def replay(
    scene: Scene,
    networks: dict[int, list[RowForces]],
    *,
    progress: Callable[[int, int], None] | None = None,
) -> Result:
    """The Result of `scene`'s observables over the piles of `networks` (every row of each), computed
    from the stored forces; progress(done, total) in pile-rows, after each batch."""
    problem = replay_problem(scene)
    if problem:
        raise GranwarpError(problem)
    device = device_for(scene.backend)
    init_warp()
    plan, params = scene.plan(), scene.params()
    ids = np.array(sorted(networks), dtype=np.int64)
    cap = capacity_for(scene, networks)
    T_bytes = 8 if scene.precision == "float64" else 4
    batch = max(1, BATCH_BYTES // max(1, scene.rows * cap * 6 * T_bytes))
    acc = accumulators(scene, plan)
    t0 = time.perf_counter()
    build = _build(plan, device)
    sites, done = 0, 0
    with exact_device(device if device.startswith("cuda") else "cpu"):
        for b0 in range(0, len(ids), batch):
            group = ids[b0 : b0 + batch]

            def rows_done(n: int, group=group) -> None:
                nonlocal done
                done += n * len(group)
                if progress is not None:
                    progress(done, len(ids) * scene.rows)

            out = _replay_batch(plan, params, group, [networks[int(p)] for p in group], device, cap, rows_done)
            sites += int(out.widths.sum())
            for a in acc.values():
                a.add(out)
    wall = time.perf_counter() - t0 - build
    return Result(scene, len(ids), sites, wall, device, acc, dict(networks), build)


def _build(plan, device: str) -> float:
    """Build (or load from Warp's cache) the replay kernel; the seconds it took."""
    t0 = time.perf_counter()
    dev = wp.get_device(device)
    replay_kernel(plan, REGISTRY).module.load(dev, 1 if dev.is_cpu else 256)
    return time.perf_counter() - t0


def _stored(setup, rows_of: list[list[RowForces]], geometry: str):
    """The batch's stored rows as the arrays a network plan writes: (P, M) spans and widths, and
    (P, M, cap) loads, forces and pushes."""
    P, M, cap = setup.P, setup.M, setup.cap
    dt = np.float64 if setup.T is wp.float64 else np.float32
    s0 = np.zeros((P, M), np.int32)
    widths = np.zeros((P, M), np.int32)
    values = {name: np.zeros((P, M, cap), dt) for name in ("V", "Ax", "f1", "f2", "R", "L")}
    for p, rows in enumerate(rows_of):
        n = np.array([len(row.k) for row in rows])
        firsts = np.array([row.k[0] for row in rows])
        widths[p] = n
        s0[p] = slots(geometry, firsts, np.arange(M), cap)
        at = np.repeat(np.arange(M), n), np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        for name, arr in values.items():
            arr[p][at] = np.concatenate([getattr(row, name) for row in rows])
    return s0, widths, values


def _replay_batch(plan, params, pile_ids, rows_of, device, cap, rows_done) -> BatchOutput:
    setup, depth_slot = _setup(plan, params, pile_ids, device, cap, None)
    P, M, T = setup.P, setup.M, setup.T
    bt = buffer_types(T, REGISTRY, parts_of(plan))
    st = _state(bt, setup, ThreadStrategy(Launch()))  # the thread strategy's buffers, whose row it replays
    m = _model(bt, setup, pile_ids, None, depth_slot)
    s0, widths, values = _stored(setup, rows_of, plan.geometry)
    out_b = bt.Outputs()
    out_b.widths = wp.array(widths, dtype=wp.int32, device=device)
    for o in REGISTRY:
        if o.data_type(T) is not None:
            setattr(out_b, o.name, o.allocate(setup, o.enabled(plan)))
    net = bt.Network()
    net.s0 = wp.array(s0, dtype=wp.int32, device=device)
    for name, arr in values.items():
        # on the CPU the kernel reads the host arrays in place (they outlive the launches)
        setattr(net, name, wp.array(arr, dtype=T, device=device, copy=device != "cpu"))
    kernel = replay_kernel(plan, REGISTRY)
    step = max(1, M // 20)  # rows per launch: progress in twentieths
    for r0 in range(0, M, step):
        r1 = min(M, r0 + step)
        wp.launch(kernel, dim=P, device=device, inputs=[r0, r1, m, st, out_b, net])
        wp.synchronize_device(device)
        rows_done(r1 - r0)
    last = np.arange(P), np.full(P, M - 1)
    out = BatchOutput(
        plan=plan,
        pile_ids=np.asarray(pile_ids),
        capacity=cap,
        res_max=np.zeros(P),
        bottom_s0=s0[last],
        bottom_n=widths[last],
        widths=widths,
    )
    for o in REGISTRY:
        if o.data_type(T) is not None and o.enabled(plan):
            out.data[o.name] = o.read(getattr(out_b, o.name), setup)
    return out
