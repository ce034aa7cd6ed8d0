"""The tilted law's piles under the block strategy against the thread strategy's (docs/model.md,
"Non-horizontal links", "The row's fixpoint"): how many piles the block strategy cannot finish (a row's
fixpoint cycles) and how many it finishes on another solution (a row rolls a different number of sites).

    python benchmarks/tilt_strategies.py [--rows 2000] [--piles 32] [--seeds 3601] [--tilts 2 5 10]
        [--device cuda] [--block-dim 128] [--strategies thread block]

A pile that stops is recorded, not raised; the other piles of its batch go on (a row that outgrows the
row buffer still raises, so that the batch runs again with a larger one).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import granwarp.engine.batch as batch
from granwarp.core.errors import SolverError
from granwarp.core.plan import ERR_CAPACITY, ContactMode, Launch, Params, Plan
from granwarp.model.tilted import TILT

STOPPED: list[tuple[int, int]] = []  # (pile, row) of the piles that stopped in the last batch


def _record_errors(st, pile_ids, params, cap, tilted=False) -> None:
    codes = st.err_code.numpy()
    if np.any(codes == ERR_CAPACITY):
        # a row outgrew the buffer: raised, so that run_batch doubles it and runs the batch again
        STOPPED.clear()
        raise SolverError(int(pile_ids[0]), 0, "the row grew wider than the row buffer")
    rows = st.err_row.numpy()
    STOPPED.extend((int(pile_ids[i]), int(rows[i])) for i in np.flatnonzero(codes))


def piles(rows: int, n: int, seed: int, deg: float, device: str, launch: Launch):
    """(rolled sites per row (n, rows), the (pile, row) of each pile that stopped, seconds)"""
    plan = Plan(contact=ContactMode.TILTED, geometry="pile", observables={"widths", "diagnostics"})
    params = Params(rows=rows, seed=seed, theta_min=np.pi / 6, theta_max=np.pi / 3, options=((TILT, deg),))
    STOPPED.clear()
    t = time.perf_counter()
    out = batch.run_batch(plan, params, np.arange(n), device=device, launch=launch)
    return out.data["diagnostics"]["rolled"], sorted(set(STOPPED)), time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=2000)
    ap.add_argument("--piles", type=int, default=32)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3601])
    ap.add_argument("--tilts", type=float, nargs="+", default=[2.0, 5.0, 10.0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--block-dim", type=int, default=128)
    ap.add_argument("--strategies", nargs="+", choices=["thread", "block"], default=["thread", "block"])
    a = ap.parse_args()
    batch._check_errors = _record_errors
    print(f"# {a.piles} piles x {a.rows} rows per seed, angles 30 .. 60 degrees, on {a.device}")
    for deg in a.tilts:
        for seed in a.seeds:
            got = {}
            for name in a.strategies:
                launch = Launch("block", a.block_dim) if name == "block" else Launch()
                got[name] = piles(a.rows, a.piles, seed, deg, a.device, launch)
            line = f"tilt {deg:g} seed {seed}: " + "; ".join(
                f"{name} {t:.0f} s, stopped {len(s)} {s}" for name, (_, s, t) in got.items()
            )
            if len(got) == 2:
                (thr, st, _), (blk, sb, _) = got["thread"], got["block"]
                gone = {q for q, _ in st + sb}
                other = [p for p in range(a.piles) if p not in gone and not np.array_equal(blk[p], thr[p])]
                line += f"; finished by both, rolled counts differ: {len(other)} {other}"
            print(line, flush=True)


if __name__ == "__main__":
    main()
