"""How often tilted links lift a grain (docs/model.md, "Non-horizontal links"): the sites whose bond pulls
(a force below -1e-12 x its row's largest V) in piles with links tilted up to phi_max.

    python benchmarks/tilt_lift.py [--rows 400] [--runs 16] [--tilts 2 5 10]

Prints, per phi_max, the sites and those with a pulling bond, the piles with at least one, the most
negative bond force relative to its row's largest V, and the shallowest row where one pulls.
"""

from __future__ import annotations

import argparse

import numpy as np

import granwarp as gw


def lifted(rows) -> tuple[int, int, float, int]:
    """(sites, sites with a pulling bond, the most negative bond / row's largest V, first such row or -1)"""
    sites = pulled = 0
    worst, first = 0.0, -1
    for r, row in enumerate(rows):
        vmax = row.V.max()
        low = np.minimum(row.f1, row.f2) / vmax
        bad = int(np.sum(low < -1e-12))
        sites += len(row.k)
        pulled += bad
        worst = min(worst, float(low.min()))
        if bad and first < 0:
            first = r
    return sites, pulled, worst, first


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=400)
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--tilts", type=float, nargs="+", default=[2.0, 5.0, 10.0])
    a = ap.parse_args()
    print(f"# {a.runs} piles x {a.rows} rows, angles 30 .. 60 degrees, seed 20261213")
    for t in a.tilts:
        text = f'name = "lift"\nrows = {a.rows}\nruns = {a.runs}\nseed = 20261213\n[contact]\ntilt_deg = {t}\n'
        res = gw.simulate(gw.parse_scene(text), networks=a.runs)
        per = [lifted(rows) for rows in res.networks.values()]
        sites = sum(p[0] for p in per)
        pulled = sum(p[1] for p in per)
        firsts = [p[3] for p in per if p[3] >= 0]
        print(
            f"phi_max = {t:g} deg: {pulled} of {sites} sites pull ({pulled / sites:.2e}), in "
            f"{len(firsts)} of {len(per)} piles; most negative bond {min(p[2] for p in per):.4f} x the row's "
            f"largest V; shallowest row {min(firsts) if firsts else '-'}"
        )


if __name__ == "__main__":
    main()
