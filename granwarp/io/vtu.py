"""A stored pile network as a VTK unstructured grid (.vtu), the per-site dump ParaView and OVITO read.

Points are the pile's sites at their lattice positions (x = k / 2, y = -r h, h = tan(theta_mean) / 2,
z = 0: SPEC section 1, the drawing convention), then the floor points below the bottom row where its
bonds end. Cells are the bonds, as lines from a site to its two descendants. Point data: `row`, `k`,
`site` (1; 0 on floor points), `inner` (|x| <= r / 2), `V`, `Ax`, `R`, `L` (in W) and `rolled` (+1: the
site rolls right, R above the row's tolerance; -1: left; 0: it does not). Cell data: `force` (the bond's
force, W), `bond` (1: left-down, 2: right-down), `relative` (the force over its row's mean bond force)
and `chain` (1 where the force exceeds chain_factor times that mean: the force chains, counted as the
chains observable counts them). `network_mesh` gives the arrays; `write_vtu` writes them through meshio
(pip install 'granwarp[vtu]').
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..core.errors import GranwarpError

POINT_FIELDS = ("row", "k", "site", "inner", "V", "Ax", "R", "L", "rolled")
CELL_FIELDS = ("force", "bond", "relative", "chain")


def chain_threshold(f1: np.ndarray, f2: np.ndarray, factor: float) -> float:
    """factor times the row's mean bond force, formed as the chains observable forms it on the device
    (observables/chains.py): the bond forces summed site by site, left-down then right-down."""
    total = np.cumsum(np.column_stack([f1, f2]).ravel())[-1]
    return factor * total / (2 * len(f1))


def network_mesh(rows, theta_mean: float, chain_factor: float, tolerance: float) -> dict:
    """The mesh of one pile's rows (engine.networks.RowForces, rows 0 .. M - 1): points (n, 3), lines
    (m, 2) point indices, point_data and cell_data (name -> array), as module text says."""
    h = math.tan(theta_mean) / 2
    first = [int(r.k[0]) for r in rows]
    offsets = np.cumsum([0] + [len(r.k) for r in rows])
    M = len(rows)
    bottom = rows[-1]
    floor_k = np.arange(int(bottom.k[0]) - 1, int(bottom.k[-1]) + 2, 2)
    k = np.concatenate([r.k for r in rows] + [floor_k])
    row = np.concatenate([np.full(len(r.k), i) for i, r in enumerate(rows)] + [np.full(len(floor_k), M)])
    points = np.column_stack([k / 2, -row * h, np.zeros(len(k))])
    site = np.r_[np.ones(offsets[-1], np.int8), np.zeros(len(floor_k), np.int8)]
    pd = {"row": row.astype(np.int32), "k": k.astype(np.int32), "site": site}
    pd["inner"] = (np.abs(k) <= row).astype(np.int8)
    for name in ("V", "Ax", "R", "L"):
        pd[name] = np.concatenate([getattr(r, name) for r in rows] + [np.zeros(len(floor_k))])
    rolled = []
    for r in rows:
        tolv = tolerance * r.V.max()
        rolled.append(np.where(r.R > tolv, 1, np.where(r.L > tolv, -1, 0)).astype(np.int8))
    pd["rolled"] = np.concatenate(rolled + [np.zeros(len(floor_k), np.int8)])
    lines, cd = [], {n: [] for n in CELL_FIELDS}
    for i, r in enumerate(rows):
        me = offsets[i] + np.arange(len(r.k))
        below_first = first[i + 1] if i + 1 < M else int(floor_k[0])
        below = offsets[i + 1] if i + 1 < M else offsets[-1]
        mean = chain_threshold(r.f1, r.f2, 1.0)
        threshold = chain_threshold(r.f1, r.f2, chain_factor)
        for bond, dk, f in ((1, -1, r.f1), (2, 1, r.f2)):
            lines.append(np.column_stack([me, below + (r.k + dk - below_first) // 2]))
            cd["force"].append(f)
            cd["bond"].append(np.full(len(f), bond, np.int8))
            cd["relative"].append(f / mean if mean != 0 else np.zeros(len(f)))
            cd["chain"].append((f > threshold).astype(np.int8))
    cells = {n: np.concatenate(v) for n, v in cd.items()}
    return {"points": points, "lines": np.concatenate(lines).astype(np.int64), "point_data": pd, "cell_data": cells}


def import_meshio():
    try:
        import meshio
    except ImportError:
        raise GranwarpError("a VTU dump needs meshio: pip install 'granwarp[vtu]' (or pip install meshio)") from None
    return meshio


def write_vtu(path: str | os.PathLike, mesh: dict) -> Path:
    """The mesh (network_mesh) as a VTU file at `path` (written as it is: the caller writes to a
    temporary and commits it, workflows/analyse.py)."""
    meshio = import_meshio()
    m = meshio.Mesh(
        mesh["points"],
        [("line", mesh["lines"])],
        point_data=mesh["point_data"],
        cell_data={n: [v] for n, v in mesh["cell_data"].items()},
    )
    meshio.write(str(path), m, file_format="vtu")
    return Path(path)
