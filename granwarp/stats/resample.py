"""Errors over piles by resampling: the jackknife and the bootstrap of any statistic of per-pile rows.

A statistic is a function of arrays whose first axis is the pile (a summary's per-pile tables,
`observables.per_pile = true`), returning a number or an array; piles are independent, so resampling
them gives its standard error without the delta method's derivatives, for statistics that have none
in closed form (a fitted tail slope, a peak position, a flatness).

The jackknife is deterministic: leave one pile out (or, with `groups`, one of that many contiguous
groups of piles), se^2 = (g - 1) / g * sum_i (t_i - mean t)^2. For the mean of one per-pile value it is
exactly the summary's sqrt(var / (n - 1)). The bootstrap draws `resamples` samples of n piles with
replacement from a seeded generator, se = the replicates' standard deviation; it carries Monte Carlo
noise of about se / sqrt(2 * resamples) of its own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class Resampled(NamedTuple):
    value: np.ndarray  # the statistic of all piles
    se: np.ndarray  # its standard error over piles
    replicates: np.ndarray  # (replicates, ...) the statistic of each resample


def _piles(arrays) -> int:
    if not arrays:
        raise ValueError("no per-pile arrays given")
    n = {np.shape(a)[0] if np.ndim(a) else -1 for a in arrays}
    if len(n) != 1 or min(n) < 2:
        raise ValueError(f"per-pile arrays need one common first axis of at least 2 piles (got {sorted(n)})")
    return n.pop()


def jackknife(statistic: Callable, *arrays, groups: int | None = None) -> Resampled:
    """Leave-one-out (or leave-one-group-out, `groups` contiguous groups) jackknife over the first axis."""
    arrays = [np.asarray(a) for a in arrays]
    n = _piles(arrays)
    g = n if groups is None else int(groups)
    if not 2 <= g <= n:
        raise ValueError(f"groups must be between 2 and the number of piles ({n}), got {g}")
    cuts = np.linspace(0, n, g + 1).round().astype(int)
    reps = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        keep = np.r_[0:a, b:n]
        reps.append(np.asarray(statistic(*(x[keep] for x in arrays)), dtype=np.float64))
    reps = np.stack(reps)
    dev = reps - reps.mean(axis=0)
    se = np.sqrt((g - 1) / g * np.sum(dev * dev, axis=0))
    return Resampled(np.asarray(statistic(*arrays), dtype=np.float64), se, reps)


def bootstrap(statistic: Callable, *arrays, resamples: int = 1000, seed: int = 0) -> Resampled:
    """Bootstrap over the first axis: `resamples` samples of n piles drawn with replacement."""
    arrays = [np.asarray(a) for a in arrays]
    n = _piles(arrays)
    if resamples < 2:
        raise ValueError(f"resamples must be >= 2, got {resamples}")
    rng = np.random.default_rng(seed)
    reps = np.stack(
        [
            np.asarray(statistic(*(x[idx] for x in arrays)), dtype=np.float64)
            for idx in (rng.integers(0, n, n) for _ in range(resamples))
        ]
    )
    return Resampled(np.asarray(statistic(*arrays), dtype=np.float64), reps.std(axis=0, ddof=1), reps)


def per_pile(ds, prefix: str = "pile_") -> dict[str, np.ndarray]:
    """The per-pile tables of a summary (an xarray Dataset from open_result, or a dict of arrays), by name
    without the prefix, each with the pile as its first axis."""
    names = [n for n in (ds.data_vars if hasattr(ds, "data_vars") else ds) if n.startswith(prefix)]
    out = {}
    for name in names:
        v = ds[name]
        if hasattr(v, "dims"):
            v = v.transpose("pile", ...).values
        out[name[len(prefix) :]] = np.asarray(v)
    return out


__all__ = ["Resampled", "bootstrap", "jackknife", "per_pile"]
