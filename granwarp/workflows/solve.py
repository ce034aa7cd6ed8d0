"""`solve_pile`: the seam for independent checks, one pile from angles the caller chooses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import GranwarpError
from ..core.plan import Params, Plan
from ..engine.batch import run_batch


@dataclass(frozen=True)
class RowForces:
    """One solved row: sites k, their load (Ax, -V), bond forces f1, f2 and pushes R, L."""

    k: np.ndarray
    V: np.ndarray
    Ax: np.ndarray
    f1: np.ndarray
    f2: np.ndarray
    R: np.ndarray
    L: np.ndarray
    iterations: int = -1       # rollover fixpoint sweep pairs this row took (-1: not recorded)


def network_rows(out, pile: int = 0, first_row: int = 0) -> list[RowForces]:
    """Split a batch's full network (Plan.network) into the rows of one pile of the batch; the arrays
    hold rows first_row, first_row + 1, ... (a part streamed during the run starts past 0)."""
    rows = []
    net = out.network
    iters = out.data.get("diagnostics", {}).get("iterations")
    for i in range(net["s0"].shape[1]):
        n = int(out.widths[pile, i])
        s = int(net["s0"][pile, i]) + np.arange(n)
        rows.append(RowForces(
            k=out.slot_k(s, first_row + i),
            **{name: net[name][pile, i, :n].astype(np.float64) for name in ("V", "Ax", "f1", "f2", "R", "L")},
            iterations=int(iters[pile, first_row + i]) if iters is not None and iters.shape[1] > first_row + i else -1,
        ))
    return rows


def solve_pile(
    theta1,
    theta2,
    *,
    weight: float = 1.0,
    rollover: bool = True,
    tolerance: float | None = None,
    max_iterations: int = 10_000,
    precision: str = "float64",
    device: str = "cpu",
) -> list[RowForces]:
    """Solve one pile whose bond angles (radians) are given.

    theta1, theta2: arrays of shape (M, K), K odd, the angles of site (r, k) at column k + K // 2.
    Returns one RowForces per row. Raises SolverError naming the row where a buttress would fall
    outside the K columns, where the fixpoint does not converge, or where a force is not finite.
    """
    t1 = np.asarray(theta1, dtype=np.float64)
    t2 = np.asarray(theta2, dtype=np.float64)
    if t1.ndim != 2 or t1.shape != t2.shape:
        raise GranwarpError(f"theta1 and theta2 must be 2-D arrays of the same shape (M, K), "
                            f"got {t1.shape} and {t2.shape}")
    M, K = t1.shape
    if M < 1 or K % 2 != 1:
        raise GranwarpError(f"theta arrays need M >= 1 rows and an odd number K of columns, got {t1.shape}")
    if precision not in ("float64", "float32"):
        raise GranwarpError(f"precision must be 'float64' or 'float32', got {precision!r}")
    if not np.isfinite(weight) or weight <= 0:
        raise GranwarpError(f"weight must be a finite number > 0, got {weight!r}")
    if tolerance is None:
        tolerance = 1e-12 if precision == "float64" else 1e-5
    plan = Plan(field="array", precision=precision, rollover=rollover, widths=True, floor=False,
                diagnostics=True, network=True)
    params = Params(rows=M, weight=float(weight), tolerance=float(tolerance), max_iterations=int(max_iterations))
    out = run_batch(plan, params, np.array([0]), device=device, capacity=K + 1, field=(t1, t2))
    return network_rows(out)
