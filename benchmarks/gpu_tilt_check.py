"""The tilted contact law (contact.tilt_deg) on CUDA against the CPU, pile by pile.

    python benchmarks/gpu_tilt_check.py [--rows 150] [--piles 8] [--device cuda]

For phi_max = 0 (the horizontal law), 5 and 10 degrees: the CPU thread strategy's piles against the
device's thread and block strategies: the largest difference of any force (V, Ax, f1, f2, R, L) over
the largest V of its row, per strategy, and whether the rolled sets agree. Shallow piles: the same to
round-off (docs/numerical-limits.md: deeper, the rollover network can amplify round-off).
"""

from __future__ import annotations

import argparse

import numpy as np

from granwarp.core.plan import ContactMode, Launch, Params, Plan
from granwarp.engine.batch import run_batch
from granwarp.model.tilted import TILT
from granwarp.workflows.solve import network_rows

FIELDS = ("V", "Ax", "f1", "f2", "R", "L")


def piles(rows, n, deg, device, strategy):
    contact = ContactMode.TILTED if deg else ContactMode.HORIZONTAL
    plan = Plan(contact=contact, geometry="pile", observables={"widths", "diagnostics"}, network=True)
    opts = ((TILT, float(deg)),) if deg else ()
    params = Params(rows=rows, seed=7, theta_min=np.pi / 6, theta_max=np.pi / 3, options=opts)
    kw = {"launch": Launch(strategy="block", block_dim=32)} if strategy == "block" else {}
    out = run_batch(plan, params, np.arange(n), device=device, **kw)
    return [network_rows(out, p) for p in range(n)]


def worst(a, b):
    d, rolled_same = 0.0, True
    for pa, pb in zip(a, b):
        for ra, rb in zip(pa, pb):
            scale = max(float(np.max(np.abs(ra.V))), 1e-300)
            for f in FIELDS:
                d = max(d, float(np.max(np.abs(getattr(ra, f) - getattr(rb, f)))) / scale)
            rolled_same &= bool(np.array_equal(ra.R > 0, rb.R > 0) and np.array_equal(ra.L > 0, rb.L > 0))
    return d, rolled_same


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=150)
    ap.add_argument("--piles", type=int, default=8)
    ap.add_argument("--device", default="cuda")
    a = ap.parse_args()
    print(f"{a.piles} piles x {a.rows} rows; CPU thread strategy against {a.device}")
    print("tilt_deg  strategy  largest |difference| / row's largest V  same pushes")
    for deg in (0.0, 5.0, 10.0):
        ref = piles(a.rows, a.piles, deg, "cpu", "thread")
        for strategy in ("thread", "block"):
            d, same = worst(ref, piles(a.rows, a.piles, deg, a.device, strategy))
            print(f"{deg:8g}  {strategy:8s}  {d:.2e}  {'yes' if same else 'no'}", flush=True)


if __name__ == "__main__":
    main()
