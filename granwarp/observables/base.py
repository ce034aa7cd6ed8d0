"""What every observable is built from: the Observable interface, exact moments, the delta method.

An observable (one module of this package, listed once in `REGISTRY`, __init__.py) says
- which Plan flag builds it into a kernel, and whether it runs on every row or only on the rows it
  measures (then the other rows get a kernel without it, engine.row_plans);
- its device side: a Warp struct of its parameters and outputs (a field of buffers.Outputs) and the
  `@wp.func` hooks both strategies call (device.py says when, and how per-row sums are reduced);
- its host side: how a batch's buffers are allocated and read back, and a mergeable accumulator whose
  `variables()` go into the HDF5 summary (name -> Var(dims, data, attrs)) with their coordinates.

Accumulators keep sums over piles (counts, sums, sums of squares), never the piles themselves, so
batches, shards and workers combine by `merge`, and exactly (exact.ExactSum): the result does not
depend on how the piles were split. Standard errors are those of a mean over independent piles,
sqrt(var / (n - 1)) with var the population variance; derived quantities get theirs by the delta method.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ..exact import ExactSum, cov_of_means, exact_mean


@dataclass
class Var:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)


# granwarp's own scales are not units UDUNITS knows ("W" would read as watts, "grain diameter" and
# "sites" not at all): CF gets "1" (a number in granwarp's scale), the scale goes to `granwarp_unit`
# and into the long name
_CF_UNITS = {"1", "s", "degree", "rad"}


def _attrs(units: str, long_name: str, **more) -> dict:
    if units in _CF_UNITS:
        return {"units": units, "long_name": long_name, **more}
    return {"units": "1", "granwarp_unit": units, "long_name": f"{long_name} [in units of {units}]", **more}


@dataclass
class Moments:
    """Count, sum and sum of squares of a per-pile quantity (any shape), over piles, summed exactly
    (exact.ExactSum): the same bits whatever the batches, workers or shards, and variances without
    cancellation."""

    n: int
    S1: ExactSum
    S2: ExactSum

    @classmethod
    def zeros(cls, shape) -> "Moments":
        return cls(0, ExactSum(shape), ExactSum(shape))

    def add(self, samples: np.ndarray) -> None:
        """samples: (piles, *shape)."""
        x = np.asarray(samples)
        if not (np.issubdtype(x.dtype, np.integer) or x.dtype == np.bool_):
            x = x.astype(np.float64, copy=False)
        else:
            x = x.astype(np.int64, copy=False)
        self.n += x.shape[0]
        self.S1.add(x)
        self.S2.add_products(x[..., None], [0], [0])

    def merged(self, other: "Moments") -> "Moments":
        return Moments(self.n + other.n, self.S1.merged(other.S1), self.S2.merged(other.S2))

    def pad(self, axis: int, before: int, after: int) -> None:
        self.S1.pad(axis, before, after)
        self.S2.pad(axis, before, after)

    @property
    def shape(self) -> tuple:
        return self.S1.shape

    @property
    def s1(self) -> np.ndarray:
        return self.S1.value()

    def mean(self) -> np.ndarray:
        return exact_mean(self.S1, self.n)

    def stderr(self) -> np.ndarray:
        """sqrt(var / (n - 1)), var the population variance (NaN with fewer than 2 piles)."""
        A, sa = self.S1.exact()
        C, sc = self.S2.exact()
        v = cov_of_means(A, sa, A, sa, C, sc, self.n)
        bad = (self.S1.special != 0) | (self.S2.special != 0)
        return np.where(bad, np.nan, np.sqrt(np.maximum(v, 0.0)))


def _pad(a: np.ndarray, before: int, after: int) -> np.ndarray:
    return np.pad(a, (before, after)) if before or after else a

# ---- vector moments and the delta method ---------------------------------------------------------

class VectorMoments:
    """Per-pile vector samples at many positions: count, sums (..., d) and sums of the products of
    components (i <= j), summed exactly (exact.ExactSum).

    Enough for the mean of each component, their covariance, and so the standard error of any smooth
    function of the means by the delta method.
    """

    def __init__(self, n: int, S1: ExactSum, S2: ExactSum, d: int):
        self.n, self.S1, self.S2, self.d = n, S1, S2, d

    @classmethod
    def zeros(cls, shape, d) -> "VectorMoments":
        shape = tuple(np.atleast_1d(np.asarray(shape, dtype=np.int64)).tolist())
        return cls(0, ExactSum((*shape, d)), ExactSum((*shape, d * (d + 1) // 2)), d)

    @property
    def shape(self) -> tuple:
        return self.S1.shape[:-1]

    def _pairs(self):
        return np.triu_indices(self.d)

    def add(self, samples: np.ndarray) -> None:
        """samples: (piles, *shape, d)."""
        x = np.asarray(samples, dtype=np.float64)
        i, j = self._pairs()
        self.n += x.shape[0]
        self.S1.add(x)
        self.S2.add_products(x, i, j)

    def merged(self, other: "VectorMoments") -> "VectorMoments":
        return VectorMoments(self.n + other.n, self.S1.merged(other.S1), self.S2.merged(other.S2), self.d)

    def iadd(self, other: "VectorMoments", index: tuple = ()) -> None:
        """Add another's sums into these, or into self[index] (slices of the leading axes); n is the caller's."""
        self.S1.iadd(other.S1, index)
        self.S2.iadd(other.S2, index)

    def pad(self, axis: int, before: int, after: int) -> None:
        self.S1.pad(axis, before, after)
        self.S2.pad(axis, before, after)

    def mean(self) -> np.ndarray:
        return exact_mean(self.S1, self.n)

    def cov_of_mean(self) -> np.ndarray:
        """Covariance matrix of the mean vector, (..., d, d); NaN with fewer than 2 piles."""
        A, sa = self.S1.exact()
        C, sc = self.S2.exact()
        cov = np.full((*self.shape, self.d, self.d), np.nan)
        if self.n < 2:
            return cov
        bad = np.any(self.S1.special != 0, axis=-1) | np.any(self.S2.special != 0, axis=-1)
        for q, (i, j) in enumerate(zip(*self._pairs())):
            c = cov_of_means(A[..., i], sa, A[..., j], sa, C[..., q], sc, self.n)
            cov[..., i, j] = cov[..., j, i] = np.where(bad, np.nan, c)
        return cov


def delta_method(g, mean: np.ndarray, cov: np.ndarray, eps: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """g(mean) and its standard error sqrt(J C J^T), J the gradient of g by central differences.

    g maps (..., d) -> (...); mean (..., d); cov (..., d, d).
    """
    value = g(mean)
    d = mean.shape[-1]
    grads = []
    for i in range(d):
        h = eps * np.maximum(np.abs(mean[..., i]), 1e-300)
        up, dn = mean.copy(), mean.copy()
        up[..., i] += h
        dn[..., i] -= h
        grads.append((g(up) - g(dn)) / (2 * h))
    J = np.stack(grads, axis=-1)
    var = np.einsum("...i,...ij,...j->...", J, cov, J)
    return value, np.sqrt(np.maximum(var, 0.0))


# ---- the interface ----------------------------------------------------------------------------

class Observable:
    """One observable. A subclass sets what it has; everything is optional but `name` and `flag`.

    Device (Warp), built once per (plan, precision) by device.observers:
    - data_type(T): a wp.struct of its parameters and output arrays, the field `Outputs.<name>`;
    - hooks(T, plan, at): a SimpleNamespace of @wp.funcs (`at` holds the types to annotate them with:
      at.Model, at.State, at.Outputs, at.RowCtx, at.SiteCtx, at.vecS, at.vecM, at.vecS2), any of
        row_start(p, r, par, cur, s0, n, m, st, out) -> int: before the row's sites are set up (one
            thread of a pile), an error code or 0;
        site(c, m, st, out, sums, maxs) -> (sums, maxs): each site once its bond forces are known
            (c: device.SiteCtx); it adds into sums[at.s + i] (i < n_sums) and maxes into
            maxs[at.m + i] (i < n_maxs); per-site writes to its own arrays are fine here;
        row_end(rc, m, st, out, sums, maxs): once per row with the row's reduced sums and maxima;
        site2 / row_end2: the same over sums2[at.s2 + i] (i < n_sums2), in a second pass that knows the
            row's total bond force rc.total_f; its sites carry only j, s, k, inner, V, f1 and f2 (read
            back from the stored row), the rest zero;
        seg_bounds(rc, m, out) -> (first, last), seg_sites(rc, w, first, m, out) -> (j0, j1),
        seg_of(c, m, out) -> int, seg_add(c, w, m, st, out): a pass over segments w of the row, each
            summing its sites (those of [j0, j1) with seg_of == w) in site order: deterministic in
            both strategies, one thread per segment.
    Host:
    - allocate(b, used): an instance of data_type, its arrays sized for batch b (engine.BatchSetup), or
      (1, ...) placeholders where the plan does not use it (the code that would touch them is compiled out);
    - read(data, b): its outputs as NumPy arrays (BatchOutput.data[name]);
    - accumulator(scene): the mergeable accumulator simulate() keeps (Result.observables[name]) or None;
      it has add(batch_output), merge(other) and variables();
    - coords(acc, scene): values of the dimensions its variables use, other than row (io.py);
    - figures(): its figures for `granwarp report`, each drawn where a summary has what it needs.
    """

    name: str = ""
    flag: str = ""              # the Plan field that builds it in
    measured: bool = False      # runs only on its special rows (the other rows' kernel leaves it out)
    uses_depths: bool = False   # reads Model.depth_slot (the measured depths)
    n_sums: int = 0
    n_maxs: int = 0
    n_sums2: int = 0
    segmented: bool = False
    reads_row_forces: bool = False   # reads st.F1, st.F2 after the site pass (site2, segments)

    # [observables] keys of an observable that has no Scene field of its own: key -> (default, type,
    # rule or None, what is allowed); the one named `flag` turns it on (Scene.extras, Plan.extra)
    scene_keys: dict = {}
    # the built-in observables' keys are Scene fields: `keys` names them, `scene_fields(c, ctx)` reads
    # and checks them (c: the scene's checker, c.get(key, default, type, rule, allowed); ctx: the
    # scene's model, geometry, and the problems list for checks across keys) and `scene_dict(scene)`
    # writes them back
    keys: tuple = ()

    def scene_fields(self, c, ctx) -> dict:
        return {}

    def scene_dict(self, scene) -> dict:
        return {}

    def enabled(self, plan) -> bool:
        if self.flag in type(plan).__dataclass_fields__:
            return bool(getattr(plan, self.flag))
        return self.flag in plan.extra

    def special_rows(self, params) -> set[int]:
        return set()

    def data_type(self, T):
        return None

    def hooks(self, T, plan, at) -> SimpleNamespace:
        return SimpleNamespace()

    def allocate(self, b, used: bool):
        return None

    def read(self, data, b) -> dict:
        return {}

    def accumulator(self, scene):
        return None

    def coords(self, acc, scene) -> dict:
        return {}

    def figures(self) -> list:
        """(function(plt, vars, attrs, out_dir) -> path, names of the variables it needs) for `granwarp report`."""
        return []
