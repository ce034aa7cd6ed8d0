"""What re-angling rolled grains (rollover.reangle, docs/model.md section 3) costs on the CPU: the default
pile at epsilon = 0 (today's rule, none of its code built in) against the same piles at epsilon > 0.

    python benchmarks/reangle_cost.py [--rows 400] [--runs 16] [--eps 0.3] [--repeats 3]

Prints, for each, the median wall time (kernel build excluded), the sites solved (re-angled piles are
wider), the time per site, the fixpoint's sweep pairs per row, the re-angling passes per row and the
fraction of sites re-angled; then the ratios, measured in one run on one worker.
"""

from __future__ import annotations

import argparse
import platform
import statistics

import numpy as np

import granwarp as gw


def timed_run(text: str, repeats: int):
    """The scene's result and the median wall time of `repeats` runs, its kernels built beforehand."""
    scene = gw.parse_scene(text)
    gw.simulate(scene.with_overrides(runs=1, rows=20))  # build the kernels outside the timing
    walls, res = [], None
    for _ in range(repeats):
        res = gw.simulate(scene)
        walls.append(res.wall_time)
    return res, statistics.median(walls)


def measure(text: str, repeats: int) -> dict:
    res, wall = timed_run(text, repeats)
    v = res.variables()
    out = {
        "wall_s": wall,
        "sites": res.sites,
        "iterations_per_row": float(np.mean(v["iterations_mean"].data)),
        "passes_per_row": float(np.mean(v["reangle_passes_mean"].data)) if "reangle_passes_mean" in v else 0.0,
        "reangled_fraction": float(np.sum(v["reangled_fraction"].data * v["width_mean"].data))
        / float(np.sum(v["width_mean"].data))
        if "reangled_fraction" in v
        else 0.0,
        "lambda": res.lambda_,
    }
    out["us_per_site"] = 1e6 * out["wall_s"] / out["sites"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=400)
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--eps", type=float, default=0.3)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    base = f'name = "bench"\nrows = {a.rows}\nruns = {a.runs}\nseed = 20261213\n[run]\nworkers = 1\n'
    print(
        f"# {a.runs} piles x {a.rows} rows, float64, thread strategy on 1 CPU worker "
        f"({platform.processor() or platform.machine()}), median of {a.repeats}"
    )
    zero = measure(base, a.repeats)
    on = measure(base + f"[rollover]\nreangle = {a.eps}\n", a.repeats)
    for name, m in (("epsilon = 0", zero), (f"epsilon = {a.eps}", on)):
        print(
            f"{name:>14}: {m['wall_s']:.3f} s, {m['sites']} sites, {m['us_per_site']:.3f} us/site, "
            f"{m['iterations_per_row']:.3f} sweep pairs/row, {m['passes_per_row']:.3f} re-angling passes/row, "
            f"{m['reangled_fraction']:.4f} of sites re-angled, lambda {m['lambda']:.4f}"
        )
    print(
        f"ratios (epsilon = {a.eps} / 0): wall {on['wall_s'] / zero['wall_s']:.3f}, "
        f"per site {on['us_per_site'] / zero['us_per_site']:.3f}, sites {on['sites'] / zero['sites']:.3f}, "
        f"sweep pairs per row {on['iterations_per_row'] / zero['iterations_per_row']:.3f}"
    )


if __name__ == "__main__":
    main()
