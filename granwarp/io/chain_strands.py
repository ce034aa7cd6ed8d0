"""Force chains as strands: paths of strong bonds running down a pile, each strong bond in exactly one.

A strong bond (r, k) -> (r + 1, k +/- 1) joins the grain at site k of row r to a grain of the next row.
A strand is a path of such bonds, each starting at the grain where the one before it ends. The strands
are built top-down, grain by grain: the strands that end at a grain (at most two, from the grains above
it) take the strong bonds below it (at most two), the strongest strand (by the force of its last bond)
the strongest bond; a strand left without a bond ends there, a bond left without a strand starts a new
one. Ties go to the left: the strand coming from the smaller k, the bond to the smaller k. So no strand
ends at a grain where another starts, and the count is the fewest paths that cover the strong bonds
(at each grain, the bonds below it beyond the strands arriving start new strands).

Pure NumPy and Python: the recorder (recording.py) logs one instance per strand.
"""

from __future__ import annotations

import itertools

import numpy as np

SITES_SHOWN = 12  # a strand's sites text lists all its sites up to this many, else its first and last ones


class StrandBuilder:
    """Strands of strong bonds handed over row by row, top-down (`add`, any number of rows at a time).

    Bonds are numbered in the order they are handed over (across calls); `paths` holds each strand's
    bond numbers, top-down, strands in the order they start (top-down, then left to right).
    """

    def __init__(self):
        self.paths: list[list[int]] = []
        self._end_force: list[float] = []  # per strand: the force of its last bond
        self._end_k: list[int] = []  # per strand: the upper site of its last bond
        self._open: dict[int, list[int]] = {}  # site k of row _open_row -> strands that end at that grain
        self._open_row = -1
        self._last_row = -1
        self.n_bonds = 0

    def add(self, row, k, to_k, force) -> None:
        """Hand over the strong bonds of rows below those handed over so far: bond i runs from the grain
        (row[i], k[i]) to (row[i] + 1, to_k[i]) and carries force[i]."""
        row, k, to_k = (np.asarray(a, dtype=np.int64) for a in (row, k, to_k))
        force = np.asarray(force, dtype=np.float64)
        if not len(row) == len(k) == len(to_k) == len(force):
            raise ValueError("strong bonds: row, k, to_k and force must have one value per bond")
        if len(row) == 0:
            return
        if row.min() <= self._last_row:
            raise ValueError(f"strong bonds are added top-down: row {int(row.min())} after row {self._last_row}")
        if np.any(np.abs(to_k - k) != 1):
            raise ValueError("strong bonds: each bond runs to the site to the left or right below (to_k = k -/+ 1)")
        order = np.lexsort((to_k, k, row))
        key = np.stack([row, k, to_k], 1)[order]
        if np.any(np.all(key[1:] == key[:-1], axis=1)):
            raise ValueError("strong bonds: a bond (row, k, to_k) is given twice")
        base = self.n_bonds
        rows, ks, tos, fs = row.tolist(), k.tolist(), to_k.tolist(), force.tolist()  # Python's scalars: faster here
        for r, in_row in itertools.groupby(order.tolist(), key=rows.__getitem__):
            arriving = self._open if self._open_row == r else {}
            leaving: dict[int, list[int]] = {}
            for site, bonds in itertools.groupby(in_row, key=ks.__getitem__):
                self._grain(site, arriving.get(site, []), list(bonds), tos, fs, base, leaving)
            self._open, self._open_row = leaving, r + 1
        self._last_row = int(row.max())
        self.n_bonds += len(row)

    def _grain(self, site, arriving, bonds, to_k, force, base, leaving) -> None:
        """The strands that end at one grain take its bonds below, strongest to strongest."""
        arriving = sorted(arriving, key=lambda s: (-self._end_force[s], self._end_k[s]))
        bonds = sorted(bonds, key=lambda i: (-force[i], to_k[i]))
        starts = sorted(bonds[len(arriving) :], key=lambda i: to_k[i])
        for s, i in itertools.chain(zip(arriving, bonds), ((None, i) for i in starts)):
            if s is None:
                s = len(self.paths)
                self.paths.append([])
                self._end_force.append(0.0)
                self._end_k.append(0)
            self.paths[s].append(base + i)
            self._end_force[s] = force[i]
            self._end_k[s] = site
            leaving.setdefault(to_k[i], []).append(s)


def strands(row, k, to_k, force) -> list[list[int]]:
    """The strands of a pile's strong bonds (any order): each strand's bond indices, top-down."""
    b = StrandBuilder()
    b.add(row, k, to_k, force)
    return b.paths


def sites_text(row: list[int], k: list[int], last_to_k: int, shown: int = SITES_SHOWN) -> str:
    """A strand's grains as "(r, x) -> (r + 1, x') -> ...", x = k / 2 in grain diameters: every grain up
    to `shown` of them, else the first shown - 2, "...", the last one and the count."""
    sites = [*zip(row, k), (row[-1] + 1, last_to_k)]
    text = [f"({r}, {x / 2:g})" for r, x in sites]
    if len(text) <= shown:
        return " -> ".join(text)
    return " -> ".join([*text[: shown - 2], "...", text[-1]]) + f" ({len(text)} sites)"


def strand_fields(paths, row, k, to_k, force, rel) -> dict[str, np.ndarray | list[str]]:
    """Per strand: its largest force and force over its row's mean, its mean force, its bonds' first and
    last row ("r0..r1"), its bond count and its sites (sites_text)."""
    row, k, to_k = (np.asarray(a) for a in (row, k, to_k))
    force, rel = np.asarray(force, np.float64), np.asarray(rel)
    counts = np.array([len(p) for p in paths], np.int64)
    if not len(paths):
        empty = np.zeros(0)
        return {
            "force": empty,
            "force_over_row_mean": empty.astype(np.float32),
            "mean_force": empty,
            "rows": [],
            "bonds": counts.astype(np.int32),
            "sites": [],
        }
    idx = np.concatenate([np.asarray(p, np.int64) for p in paths])
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    last = first + counts - 1
    r, kk = row[idx].tolist(), k[idx].tolist()
    r0, r1, below = row[idx[first]].tolist(), row[idx[last]].tolist(), to_k[idx[last]].tolist()
    return {
        "force": np.maximum.reduceat(force[idx], first),
        "force_over_row_mean": np.maximum.reduceat(rel[idx], first).astype(np.float32),
        "mean_force": np.add.reduceat(force[idx], first) / counts,
        "rows": [f"{a}..{b}" for a, b in zip(r0, r1)],
        "bonds": counts.astype(np.int32),
        "sites": [sites_text(r[a : b + 1], kk[a : b + 1], t) for a, b, t in zip(first.tolist(), last.tolist(), below)],
    }
