"""Full force networks: a batch's stored rows (Plan.network) split into the rows of each pile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    iterations: int = -1  # rollover fixpoint sweep pairs this row took (-1: not recorded)
    # the bond angles as solved, where the plan re-angles rolled grains (else None: the angles drawn)
    theta1: np.ndarray | None = None
    theta2: np.ndarray | None = None


def network_rows(out, pile: int = 0, first_row: int = 0) -> list[RowForces]:
    """Split a batch's full network (Plan.network) into the rows of one pile of the batch; the arrays
    hold rows first_row, first_row + 1, ... (a part streamed during the run starts past 0)."""
    rows = []
    net = out.network
    iters = out.data.get("diagnostics", {}).get("iterations")
    for i in range(net["s0"].shape[1]):
        n = int(out.widths[pile, i])
        s = int(net["s0"][pile, i]) + np.arange(n)
        rows.append(
            RowForces(
                k=out.slot_k(s, first_row + i),
                **{name: net[name][pile, i, :n].astype(np.float64) for name in ("V", "Ax", "f1", "f2", "R", "L")},
                iterations=int(iters[pile, first_row + i])
                if iters is not None and iters.shape[1] > first_row + i
                else -1,
                **{
                    name: net[key][pile, i, :n].astype(np.float64)
                    for name, key in (("theta1", "t1"), ("theta2", "t2"))
                    if key in net
                },
            )
        )
    return rows
