"""Are the summary variables bitwise the same before and after a change? (for refactors)

    git worktree add /tmp/old COMMIT
    (cd /tmp && PYTHONPATH=/tmp/old python /path/to/benchmarks/bitwise_check.py /tmp/old.pkl)
    python benchmarks/bitwise_check.py /tmp/new.pkl
    python benchmarks/bitwise_check.py --compare /tmp/old.pkl /tmp/new.pkl

Runs a few quick scenes that cover the kernels' branches (the default pile with every observable, a
layer, the linear model, the block strategy through Warp's CPU blocks) and pickles every variable;
--compare lists, per scene, the variables that are not bitwise equal (NaN equal to NaN).
"""

from __future__ import annotations

import pickle
import sys

import numpy as np


def run(path: str) -> None:
    import granwarp as gw

    cases = {
        "pile-400": gw.load_scene("pile-400").with_overrides(recording=False),
        "layer-64": gw.load_scene("layer-64"),
        "linear-pile": gw.load_scene("linear-pile").with_overrides(runs=4),
        "block-pile": gw.parse_scene('name = "b"\nrows = 120\nruns = 3\n[observables]\nstress = true\n'
                                     'force_distribution = true\ndepths = [60, 120]\nchains = true\n'
                                     '[run]\nstrategy = "block"\nblock_dim = 32\n'),
    }
    out = {k: {n: np.asarray(v.data) for n, v in gw.simulate(s, networks=0).variables().items()}
           for k, s in cases.items()}
    with open(path, "wb") as f:
        pickle.dump(out, f)


def compare(pa: str, pb: str) -> int:
    a, b = (pickle.load(open(p, "rb")) for p in (pa, pb))
    bad = 0
    for k in a:
        diff = [n for n in a[k] if n not in b[k] or not np.array_equal(a[k][n], b[k][n], equal_nan=True)]
        print(f"{k}: {len(a[k])} variables, {len(diff)} differ {diff if diff else ''}")
        bad += len(diff)
    return 1 if bad else 0


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    run(sys.argv[1])
