"""What non-horizontal links (contact.tilt_deg, docs/model.md, "Non-horizontal links") cost on the CPU: the
default pile with horizontal links (phi_max = 0: today's law, none of the tilted code built in) against the
same piles with links tilted up to phi_max.

    python benchmarks/tilt_cost.py [--rows 400] [--runs 16] [--tilts 2 5 10] [--repeats 3]

Prints, for each, the median wall time (kernel build excluded), the sites solved, the time per site, the
fixpoint's sweep pairs per row (mean, and the largest of any row) and lambda; then the ratios to phi_max = 0,
measured in one run on one worker.
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reangle_cost import timed_run  # noqa: E402


def measure(text: str, repeats: int) -> dict:
    res, wall = timed_run(text, repeats)
    v = res.variables()
    out = {
        "wall_s": wall,
        "sites": res.sites,
        "iterations_per_row": float(np.mean(v["iterations_mean"].data)),
        "iterations_max": int(np.max(v["iterations_max"].data)),
        "lambda": res.lambda_,
    }
    out["us_per_site"] = 1e6 * out["wall_s"] / out["sites"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=400)
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--tilts", type=float, nargs="+", default=[2.0, 5.0, 10.0])
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    base = f'name = "bench"\nrows = {a.rows}\nruns = {a.runs}\nseed = 20261213\n[run]\nworkers = 1\n'
    print(
        f"# {a.runs} piles x {a.rows} rows, float64, thread strategy on 1 CPU worker "
        f"({platform.processor() or platform.machine()}), median of {a.repeats}"
    )
    zero = measure(base, a.repeats)
    rows = [("phi_max = 0", zero)]
    rows += [(f"phi_max = {t:g}", measure(base + f"[contact]\ntilt_deg = {t}\n", a.repeats)) for t in a.tilts]
    for name, m in rows:
        print(
            f"{name:>14}: {m['wall_s']:.3f} s, {m['sites']} sites, {m['us_per_site']:.3f} us/site, "
            f"{m['iterations_per_row']:.3f} sweep pairs/row (largest {m['iterations_max']}), "
            f"lambda {m['lambda']:.4f}"
        )
    for name, m in rows[1:]:
        print(
            f"ratios ({name} / 0): wall {m['wall_s'] / zero['wall_s']:.3f}, "
            f"per site {m['us_per_site'] / zero['us_per_site']:.3f}, sites {m['sites'] / zero['sites']:.3f}, "
            f"sweep pairs per row {m['iterations_per_row'] / zero['iterations_per_row']:.3f}"
        )


if __name__ == "__main__":
    main()
