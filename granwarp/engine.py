"""Host side of the CPU strategy: buffers, launches in row chunks, error checks, batch outputs.

`run_batch` advances a batch of piles through all rows and returns what the Plan asked for as
NumPy arrays. Nothing here touches physics; it only maps work to kernel launches.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import warp as wp

from .errors import SolverError
from .kernels import FORCE_SUMS, HIST_BINS, dtype_of, pile_kernels
from .plan import ERR_CAPACITY, ERR_FIELD, ERR_NONFINITE, ERR_NOT_CONVERGED, Params, Plan

_initialised = False


def init_warp() -> None:
    """Initialise Warp once, quietly: no banner, no module-load lines, and no driver warning on a
    machine without a GPU (granwarp says so itself when a scene asks for cuda)."""
    global _initialised
    if _initialised:
        return
    wp.config.log_level = wp.LOG_WARNING
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    _initialised = True


def prepare(plan: Plan, device: str = "cpu", strategy: str = "thread", block_dim: int = 128) -> float:
    """Build (or load from Warp's kernel cache) the kernels of a plan; returns the seconds it took,
    so that run times can be quoted without compilation."""
    init_warp()
    t0 = time.perf_counter()
    dev = wp.get_device(device)
    kernels = list(pile_kernels(plan))
    init_k = kernels[0]
    init_k.module.load(dev, 1 if dev.is_cpu else 256)  # the block size wp.launch resolves by default
    if strategy == "block":
        from .kernels_block import block_kernel

        _enable_cpu_blocks(dev)
        block_kernel(plan, block_dim).module.load(dev, block_dim)
    else:
        kernels[1].module.load(dev, 1 if dev.is_cpu else 256)
    return time.perf_counter() - t0


def _enable_cpu_blocks(dev) -> None:
    # the block strategy on the CPU (for tests and checks) needs Warp's cooperative CPU blocks
    if dev.is_cpu and not wp.config.enable_cpu_blocks:
        wp.config.enable_cpu_blocks = True


def default_capacity(plan: Plan, params: Params) -> int:
    """Slots per row buffer: a pile's rows are about 1.75 (r + 1) wide, centred; a layer's are fixed."""
    if plan.geometry == "layer":
        return params.layer_width
    return 2 * params.rows + 32


@dataclass
class BatchOutput:
    plan: Plan
    pile_ids: np.ndarray
    capacity: int
    res_max: np.ndarray                       # (P,) largest fixpoint residual / row max V
    bottom_s0: np.ndarray                     # (P,) slot span of the bottom row
    bottom_n: np.ndarray
    widths: np.ndarray                        # (P, M) sites per row
    rolled: np.ndarray | None = None          # (P, M)
    iterations: np.ndarray | None = None      # (P, M)
    site_balance: np.ndarray | None = None    # (P,) largest site force-balance error / row max V
    floor_fx: np.ndarray | None = None        # (P, capacity), zero off the bottom row
    floor_v: np.ndarray | None = None
    network: dict[str, np.ndarray] = field(default_factory=dict)
    depths: tuple[int, ...] = ()
    window: int = 0
    w0: int = 0                               # window index of x = 0 in `stress`
    v_scale: np.ndarray | None = None         # (D,) scale of the V histogram at each depth
    stress: np.ndarray | None = None          # (P, D, windows, 3): sigma_xx, sigma_yy, sigma_xy per window
    force_sums: np.ndarray | None = None      # (P, D, 6): see kernels.FORCE_SUMS
    force_hist: np.ndarray | None = None      # (D, HIST_BINS + 1) counts of V / v_scale, last = overflow
    chains: np.ndarray | None = None          # (P, M, 2): chain bonds per row, and those in the inner region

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
}


def _check_errors(err_code, err_row, err_value, pile_ids, params, cap) -> None:
    codes = err_code.numpy()
    bad = np.flatnonzero(codes)
    if len(bad):
        i = bad[0]
        reason = _REASONS[int(codes[i])].format(max_iter=params.max_iterations, value=err_value.numpy()[i],
                                                tol=params.tolerance, cap=cap)
        raise SolverError(int(pile_ids[i]), int(err_row.numpy()[i]), reason)


def v_scale_for(plan: Plan, params: Params, r: int) -> float:
    """A load scale of row r, near its mean V (the perfect lattice's (r + 2) W / 2 in a pile)."""
    W = params.weight if plan.weight else 0.0
    if plan.geometry == "layer":
        top = params.top_load * (1.0 if plan.top_load == "uniform" else 1.0 / params.layer_width)
        return (r + 1) * W + (top if plan.top_load != "none" else 0.0)
    return (r + 2) * W / 2


def _empty(shape, dtype, device):
    return wp.zeros(shape, dtype=dtype, device=device)


def run_batch(
    plan: Plan,
    params: Params,
    pile_ids: np.ndarray,
    *,
    device: str = "cpu",
    strategy: str = "thread",
    block_dim: int = 128,
    capacity: int | None = None,
    field: tuple[np.ndarray, np.ndarray] | None = None,
    chunk_rows: int | None = None,
    on_rows: Callable[[int], None] | None = None,
    on_network_rows: Callable[[int, int, "BatchOutput"], None] | None = None,
) -> BatchOutput:
    """Run piles `pile_ids` through every row. With capacity None, a row buffer that overflows is
    doubled and the batch rerun (a pile is a pure function of its index, so nothing changes).

    on_rows(n) is called after each chunk of n rows; with a network plan, on_network_rows(r0, r1, part)
    gets the rows [r0, r1) of every pile as they are solved (part.network and part.widths hold those
    rows only), so a recording can stream while the run goes on."""
    init_warp()
    auto = capacity is None
    cap = capacity or default_capacity(plan, params)
    while True:
        try:
            return _run_batch(plan, params, pile_ids, device, cap, field, chunk_rows, on_rows, on_network_rows,
                              strategy, block_dim)
        except SolverError as e:
            if not (auto and e.reason.startswith("the row grew wider")) or cap > 64 * params.rows + 64:
                raise
            cap *= 2


def _run_batch(plan, params, pile_ids, device, cap, field, chunk_rows, on_rows, on_network_rows,
               strategy="thread", block_dim=128) -> BatchOutput:
    T = dtype_of(plan)
    if plan.geometry == "pile":
        cap += cap % 2
    P = len(pile_ids)
    M = params.rows
    init_k, sweep_k = pile_kernels(plan)
    ids = wp.array(np.asarray(pile_ids, dtype=np.int32), dtype=wp.int32, device=device)

    Vb = _empty((P, 2 * cap), T, device)
    Axb = _empty((P, 2 * cap), T, device)
    t1, t2, hi, lo, R, L = (_empty((P, cap), T, device) for _ in range(6))
    s0, n = _empty(P, wp.int32, device), _empty(P, wp.int32, device)
    err_code, err_row = _empty(P, wp.int32, device), _empty(P, wp.int32, device)
    err_value, res_max = _empty(P, wp.float64, device), _empty(P, wp.float64, device)
    site_bal = _empty(P, wp.float64, device)

    one2i = _empty((1, 1), wp.int32, device)
    one2t = _empty((1, 1), T, device)
    one3t = _empty((1, 1, 1), T, device)
    widths = _empty((P, M), wp.int32, device)  # always: the pile's shape, and the sites solved
    rolled = _empty((P, M), wp.int32, device) if plan.diagnostics else one2i
    iters = _empty((P, M), wp.int32, device) if plan.diagnostics else one2i
    floor_fx = _empty((P, cap), T, device) if plan.floor else one2t
    floor_v = _empty((P, cap), T, device) if plan.floor else one2t
    step = chunk_rows or M
    if plan.network:
        # rows of the network are written per launch (row r at r - r_begin) and copied out after it
        net_s0 = _empty((P, step), wp.int32, device)
        net = {name: _empty((P, step, cap), T, device) for name in ("V", "Ax", "f1", "f2", "R", "L")}
    else:
        net_s0 = one2i
        net = {name: one3t for name in ("V", "Ax", "f1", "f2", "R", "L")}

    D = len(params.depths)
    if plan.measures_depths and D == 0:
        raise ValueError("a plan that measures depths needs Params.depths")
    depth_slot = np.full(M if plan.measures_depths else 1, -1, dtype=np.int32)
    for d, r in enumerate(params.depths):
        depth_slot[r] = d
    v_scale = np.array([v_scale_for(plan, params, r) for r in params.depths] or [1.0])
    n_win = max(1, params.window)
    if plan.geometry == "layer":
        w0, NW = 0, params.layer_width // n_win + 2
    else:
        w0 = cap // (2 * n_win) + 2
        NW = 2 * w0 + 1
    one4 = _empty((1, 1, 1, 1), wp.float64, device)
    stress = _empty((P, D, NW, 3), wp.float64, device) if plan.stress else one4
    force_sums = _empty((P, D, FORCE_SUMS), wp.float64, device) if plan.forces else _empty((1, 1, 1), wp.float64, device)
    force_hist = _empty((D, HIST_BINS + 1), wp.int32, device) if plan.forces else one2i
    chains = _empty((P, M, 2), wp.int32, device) if plan.chains else _empty((1, 1, 1), wp.int32, device)
    F1 = _empty((P, cap), T, device) if plan.chains else one2t
    F2 = _empty((P, cap), T, device) if plan.chains else one2t
    meas = [wp.array(depth_slot, dtype=wp.int32, device=device), wp.array(v_scale, dtype=wp.float64, device=device),
            n_win, w0, T(params.chain_factor), F1, F2, stress, force_sums, force_hist, chains]

    if strategy == "block":
        BF1, BF2 = _empty((P, cap), T, device), _empty((P, cap), T, device)

    if plan.field == "array":
        f1 = wp.array(np.ascontiguousarray(field[0], dtype=np.float64), dtype=wp.float64, device=device)
        f2 = wp.array(np.ascontiguousarray(field[1], dtype=np.float64), dtype=wp.float64, device=device)
        half = field[0].shape[1] // 2
    else:
        f1 = f2 = _empty((1, 1), wp.float64, device)
        half = 0

    wp.launch(init_k, dim=P, device=device,
              inputs=[cap, T(params.weight), params.layer_width, T(params.top_load), params.top_load_site],
              outputs=[Vb, Axb, s0, n, err_code, err_row, err_value, res_max])

    span = params.theta_max - params.theta_min
    net_parts = []
    for r0 in range(0, M, step):
        r1 = min(M, r0 + step)
        head = [r0, r1, M, cap, wp.uint32(params.seed & 0xFFFFFFFF), wp.float64(params.theta_min),
                wp.float64(span), T(params.weight), T(params.tolerance), int(params.max_iterations), ids, f1, f2, half]
        nets = [net["V"], net["Ax"], net["f1"], net["f2"], net["R"], net["L"]]
        if strategy == "block":
            from .kernels_block import block_kernel

            _enable_cpu_blocks(wp.get_device(device))
            wp.launch_tiled(
                block_kernel(plan, block_dim), dim=[P], block_dim=block_dim, device=device,
                inputs=[*head, Vb, Axb, t1, t2, hi, lo, R, L, BF1, BF2, s0, n, err_code, err_row, err_value,
                        res_max, site_bal, widths, rolled, iters, floor_fx, floor_v, net_s0, *nets,
                        meas[0], meas[1], meas[2], meas[3], meas[4], *meas[7:]])
        else:
            wp.launch(sweep_k, dim=P, device=device, inputs=head,
                      outputs=[Vb, Axb, t1, t2, hi, lo, R, L, s0, n, err_code, err_row, err_value, res_max, site_bal,
                               widths, rolled, iters, floor_fx, floor_v, net_s0, *nets, *meas])
        if on_rows is not None:
            wp.synchronize_device(device)
            on_rows(r1 - r0)
        if plan.network:
            _check_errors(err_code, err_row, err_value, pile_ids, params, cap)
            part = {name: a.numpy()[:, :r1 - r0].copy() for name, a in net.items()}
            part["s0"] = net_s0.numpy()[:, :r1 - r0].copy()
            if on_network_rows is not None:
                view = BatchOutput(plan=plan, pile_ids=np.asarray(pile_ids), capacity=cap, res_max=res_max.numpy(),
                                   bottom_s0=s0.numpy(), bottom_n=n.numpy(), widths=widths.numpy()[:, r0:r1])
                view.network = part
                on_network_rows(r0, r1, view)
            else:
                net_parts.append(part)

    _check_errors(err_code, err_row, err_value, pile_ids, params, cap)

    out = BatchOutput(plan=plan, pile_ids=np.asarray(pile_ids), capacity=cap, res_max=res_max.numpy(),
                      bottom_s0=s0.numpy(), bottom_n=n.numpy(), widths=widths.numpy())
    if plan.diagnostics:
        out.site_balance = site_bal.numpy()
        out.rolled = rolled.numpy()
        out.iterations = iters.numpy()
    if plan.floor:
        out.floor_fx = floor_fx.numpy().astype(np.float64)
        out.floor_v = floor_v.numpy().astype(np.float64)
    if plan.measures_depths:
        out.depths, out.window, out.w0, out.v_scale = tuple(params.depths), n_win, w0, v_scale
    if plan.stress:
        out.stress = stress.numpy()
    if plan.forces:
        out.force_sums = force_sums.numpy()
        out.force_hist = force_hist.numpy()
    if plan.chains:
        out.chains = chains.numpy()
    if net_parts:
        out.network = {name: np.concatenate([p[name] for p in net_parts], axis=1) for name in net_parts[0]}
    return out
