"""`solve_pile`: the seam for independent checks, one pile from angles the caller chooses."""

from __future__ import annotations

import numpy as np

from ..core.errors import GranwarpError
from ..core.plan import FieldMode, Params, Plan, RolloverMode
from ..engine.batch import run_batch
from ..engine.networks import RowForces, network_rows
from ..model.reangle import REANGLE

__all__ = ["RowForces", "network_rows", "solve_pile"]


def solve_pile(
    theta1,
    theta2,
    *,
    weight: float = 1.0,
    rollover: bool = True,
    reangle: float = 0.0,
    tolerance: float | None = None,
    max_iterations: int = 10_000,
    precision: str = "float64",
    device: str = "cpu",
) -> list[RowForces]:
    """Solve one pile whose bond angles (radians) are given.

    theta1, theta2: arrays of shape (M, K), K odd, the angles of site (r, k) at column k + K // 2.
    reangle: epsilon of the re-angling of rolled grains (docs/model.md section 3; 0: none), which needs
    the rollover; then each RowForces also holds the bond angles as solved (theta1, theta2).
    Returns one RowForces per row. Raises SolverError naming the row where a buttress would fall
    outside the K columns, where the fixpoint does not converge, or where a force is not finite.
    """
    t1 = np.asarray(theta1, dtype=np.float64)
    t2 = np.asarray(theta2, dtype=np.float64)
    if t1.ndim != 2 or t1.shape != t2.shape:
        raise GranwarpError(
            f"theta1 and theta2 must be 2-D arrays of the same shape (M, K), got {t1.shape} and {t2.shape}"
        )
    M, K = t1.shape
    if M < 1 or K % 2 != 1:
        raise GranwarpError(f"theta arrays need M >= 1 rows and an odd number K of columns, got {t1.shape}")
    if precision not in ("float64", "float32"):
        raise GranwarpError(f"precision must be 'float64' or 'float32', got {precision!r}")
    if not np.isfinite(weight) or weight <= 0:
        raise GranwarpError(f"weight must be a finite number > 0, got {weight!r}")
    if not (
        isinstance(reangle, (int, float))
        and not isinstance(reangle, bool)
        and np.isfinite(reangle)
        and 0 <= reangle < 1
    ):
        raise GranwarpError(f"reangle must be a fraction in [0, 1), got {reangle!r}")
    if reangle > 0 and not rollover:
        raise GranwarpError(f"reangle = {reangle!r} needs rollover = True (without the rollover nothing rolls)")
    if tolerance is None:
        tolerance = 1e-12 if precision == "float64" else 1e-5
    plan = Plan(
        field_mode=FieldMode.ARRAY,
        precision=precision,
        rollover=rollover,
        rollover_rule=RolloverMode.REANGLE if reangle > 0 else RolloverMode.STANDARD,
        observables={"widths", "diagnostics"},
        network=True,
    )
    params = Params(
        rows=M,
        weight=float(weight),
        tolerance=float(tolerance),
        max_iterations=int(max_iterations),
        options=((REANGLE, float(reangle)),) if reangle > 0 else (),
    )
    out = run_batch(plan, params, np.array([0]), device=device, capacity=K + 1, angles=(t1, t2))
    return network_rows(out)
