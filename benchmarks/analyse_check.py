"""`granwarp analyse` against a fresh run of the analysed scene, on each backend and strategy here.

    python benchmarks/analyse_check.py [--rows 200] [--piles 8]

Simulates a pile scene that stores every pile's network (chains, stress, P(f) on), analyses the file
with other keys (chain factor 2.5, window 9, other depths, tail fit from 1.2) and runs the analysed scene
afresh with the same backend and strategy; prints, per case, how many of the variables are bitwise
equal, the largest relative difference of the others, and the seconds of the solve and of the analysis
(kernel builds not counted). The thread strategy's run is bitwise the analysis (the replay is its row);
the block strategy's row sums are reduced in another order (tests/test_block_strategy.py), so its run
and the analysis agree to round-off.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import granwarp as gw

SCENE = """name = "check"
rows = {rows}
runs = {piles}
[observables]
network_piles = {piles}
chains = true
chain_factor = {factor}
stress = true
window = {window}
force_distribution = true
tail_from = {tail}
depths = [{depths}]
diagnostics = {diagnostics}
[run]
backend = "{backend}"
strategy = "{strategy}"
"""


def compare(a: dict, b: dict) -> tuple[int, int, float]:
    same, worst = 0, 0.0
    for name, var in a.items():
        x, y = np.asarray(var.data, dtype=float), np.asarray(b[name].data, dtype=float)
        if np.array_equal(x, y, equal_nan=True):
            same += 1
        else:
            scale = max(1e-300, float(np.nanmax(np.abs(x))))
            worst = max(worst, float(np.nanmax(np.abs(x - y))) / scale)
    return same, len(a), worst


def case(backend: str, strategy: str, rows: int, piles: int, folder: Path) -> str:
    keys = dict(rows=rows, piles=piles, backend=backend, strategy=strategy)
    stored = dict(factor=4.0, window=20, tail=1.5, depths=f"{rows // 2}, {rows}", diagnostics="true")
    asked = dict(factor=2.5, window=9, tail=1.2, depths=f"{rows // 4}, {rows}", diagnostics="false")
    run = gw.simulate(gw.parse_scene(SCENE.format(**keys, **stored)))
    path = gw.write_summary(folder / f"{backend}-{strategy}.h5", run)
    analysed = gw.analyse(
        path,
        backend=backend,
        chain_factor=2.5,
        window=9,
        tail_from=1.2,
        depths=[rows // 4, rows],
    )
    fresh = gw.simulate(gw.parse_scene(SCENE.format(**keys, **asked)))
    same, n, worst = compare(fresh.variables(), analysed.variables())
    return (
        f"{backend:5s} {strategy:7s} {same}/{n} variables bitwise equal, the others within {worst:.1e} relative; "
        f"solve {fresh.wall_time:.3f} s, analysis {analysed.wall_time:.3f} s ({rows} rows x {piles} piles)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=200)
    ap.add_argument("--piles", type=int, default=8)
    a = ap.parse_args()
    import warp as wp

    wp.init()
    cases = [("cpu", "thread")] + ([("cuda", "thread"), ("cuda", "block")] if wp.is_cuda_available() else [])
    with tempfile.TemporaryDirectory() as d:
        for backend, strategy in cases:
            print(case(backend, strategy, a.rows, a.piles, Path(d)), flush=True)


if __name__ == "__main__":
    main()
