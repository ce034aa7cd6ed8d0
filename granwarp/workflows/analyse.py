"""`analyse`: a summary's stored networks analysed again, without simulating.

A summary of a scene with `observables.network_piles = N` holds every force of its first N piles
(net_pile, net_row, net_k, net_V, net_Ax, net_f1, net_f2, net_R, net_L). `analyse` reads them (the file
as untrusted: every check below is one GranwarpError naming the file) and recomputes the observables of
the stored scene with other observable keys (chain_factor, window, depths, tail_from; any
[observables] key of a registered observable) by replaying the rows through the run's own observable
hooks (engine/replay.py). The Result is the one `simulate` gives for the *analysed scene* (the stored
scene with runs = network_piles = N and those keys), bit for bit where that run uses the thread strategy
(whose row the replay is; the block strategy sums a row's sites in another order: round-off), but for
the diagnostics, which only a solve gives (off in the analysed scene).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.errors import GranwarpError, SceneError
from ..core.text import cut, shown
from ..engine.ensemble import Result
from ..engine.networks import RowForces
from ..engine.replay import replay, replay_problem
from ..io.summary import load_summary
from ..scene import Scene, parse_scene, scene_from_dict, scene_to_dict

__all__ = ["StoredNetworks", "analyse", "analysed_scene", "default_target", "read_networks", "save_analysis"]

NETWORK_VARIABLES = ("pile", "row", "k", "V", "Ax", "f1", "f2", "R", "L")
# the keys `analyse` may not set: what decides the stored piles themselves, and the observables only a
# solve fills (engine.replay.SOLVE_ONLY)
NOT_ANALYSED = ("network_piles", "diagnostics", "response")
# a pile's padded rows (rows x slots) may exceed its stored sites by this factor (a real pile: about 4)
PADDING = 16


class StoredNetworks:
    """What a summary's stored networks are: the scene they were solved with, pile index -> its rows,
    and the file's attributes."""

    def __init__(self, path: Path, scene: Scene, networks: dict[int, list[RowForces]], attrs: dict):
        self.path, self.scene, self.networks, self.attrs = path, scene, networks, attrs

    @property
    def piles(self) -> list[int]:
        return sorted(self.networks)


def read_networks(path: str | os.PathLike) -> StoredNetworks:
    """The stored networks of a granwarp summary, checked: a file that is not a summary, holds none or
    holds ones that are not a run's (out of order, rows missing, sites that are no lattice's) is a
    GranwarpError that names the file and what is wrong."""
    path = Path(path)
    data = load_summary(path)
    attrs, v = data["attrs"], data["vars"]
    kind = attrs.get("granwarp_file", "summary")
    if kind != "summary":
        raise GranwarpError(
            f"{path}: a {cut(kind)} file, not a summary; analyse reads the stored networks of `granwarp "
            f"simulate`'s summary"
        )
    text = attrs.get("scene_toml")
    if not isinstance(text, str):
        raise GranwarpError(f"{path}: not a granwarp summary (no scene_toml attribute)")
    try:
        scene = parse_scene(text, source=f"{path}: its scene_toml")
    except SceneError as e:
        raise GranwarpError(str(e)) from None
    missing = [f"net_{n}" for n in NETWORK_VARIABLES if f"net_{n}" not in v]
    if len(missing) == len(NETWORK_VARIABLES):
        raise GranwarpError(
            f"{path}: holds no stored networks (its scene has observables.network_piles = "
            f"{scene.network_piles}); simulate with observables.network_piles = N to keep N piles' forces"
        )
    if missing:
        raise GranwarpError(f"{path}: its stored networks lack {', '.join(missing)}")
    arrays = _checked_arrays(path, v)
    return StoredNetworks(path, scene, _rows_of_piles(path, scene, arrays), attrs)


def _checked_arrays(path: Path, v: dict) -> dict[str, np.ndarray]:
    """The net_* variables: one dimension each, of one length, integers where indices, finite numbers."""
    arrays = {n: np.asarray(v[f"net_{n}"]) for n in NETWORK_VARIABLES}
    sizes = {a.shape for a in arrays.values()}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1 or next(iter(sizes))[0] == 0:
        raise GranwarpError(
            f"{path}: its net_* variables must be one list of sites each, all of one length, got shapes "
            f"{shown(sorted(sizes))}"
        )
    for n in ("pile", "row", "k"):
        if arrays[n].dtype.kind not in "iu":
            raise GranwarpError(f"{path}: net_{n} must hold integers, got {arrays[n].dtype}")
        arrays[n] = arrays[n].astype(np.int64)
    for n in NETWORK_VARIABLES[3:]:
        a = arrays[n]
        if a.dtype.kind != "f" or not np.all(np.isfinite(a)):
            raise GranwarpError(f"{path}: net_{n} must hold finite numbers")
    return arrays


def _rows_of_piles(path: Path, scene: Scene, a: dict[str, np.ndarray]) -> dict[int, list[RowForces]]:
    """Pile index -> its rows, each checked to be a row a run stores: piles 0 .. N - 1 in order, each
    with rows 0 .. rows - 1 in order, each row's sites consecutive lattice sites of its parity (a pile:
    row 0 the apex, every row spanning the one above it one site wider on each side; a layer: its
    width of sites)."""
    pile, row, k = a["pile"], a["row"], a["k"]
    starts = np.flatnonzero(np.r_[True, (pile[1:] != pile[:-1]) | (row[1:] != row[:-1])])
    ends = np.r_[starts[1:], len(pile)]
    rp, rr = pile[starts], row[starts]
    piles = np.unique(rp)
    n_piles, M = len(piles), scene.rows
    want_p, want_r = np.repeat(np.arange(n_piles), M), np.tile(np.arange(M), n_piles)
    if len(starts) != n_piles * M or not (np.array_equal(rp, want_p) and np.array_equal(rr, want_r)):
        raise GranwarpError(
            f"{path}: its stored networks are not piles 0 .. N - 1 with rows 0 .. {M - 1} each, in order "
            f"(net_pile, net_row), as granwarp stores them"
        )
    if n_piles > scene.runs:
        raise GranwarpError(f"{path}: holds {n_piles} stored networks, more than its scene's {scene.runs} piles")
    first, last = k[starts], k[ends - 1]
    width = ends - starts
    bad = np.flatnonzero((last - first != 2 * (width - 1)) | ((first - rr) % 2 != 0))
    if not len(bad):
        step = np.diff(k)
        inside = np.ones(len(k) - 1, bool)
        inside[ends[:-1] - 1] = False
        bad = np.unique(np.searchsorted(starts, np.flatnonzero(inside & (step != 2)), side="right") - 1)
    if len(bad):
        raise GranwarpError(
            f"{path}: row {int(rr[bad[0]])} of stored pile {int(rp[bad[0]])} is not a row of consecutive "
            f"lattice sites (k = r mod 2, in steps of 2)"
        )
    _check_spans(path, scene, rp, rr, first, last, width)
    return _row_forces(a, starts, ends, n_piles, M)


def _check_spans(path, scene, rp, rr, first, last, width) -> None:
    """A pile's rows grow from its apex, each over the span of the one above; a layer's rows are its width."""
    M = scene.rows
    if scene.geometry == "layer":
        bad = np.flatnonzero((width != scene.layer_width) | (first != rr % 2))
    else:
        f, lst = first.reshape(-1, M), last.reshape(-1, M)
        grows = np.ones_like(f, dtype=bool)
        grows[:, 0] = (f[:, 0] == 0) & (lst[:, 0] == 0)
        grows[:, 1:] = (f[:, 1:] <= f[:, :-1] - 1) & (lst[:, 1:] >= lst[:, :-1] + 1)
        bad = np.flatnonzero(~grows.ravel())
        if not len(bad):
            span = np.maximum(np.abs(f), np.abs(lst)).max(axis=1)
            sites = width.reshape(-1, M).sum(axis=1)
            wide = np.flatnonzero(M * (span + 4) > PADDING * sites + 4096)
            if len(wide):
                raise GranwarpError(
                    f"{path}: stored pile {int(wide[0])} reaches {int(span[wide[0]]) // 2} sites either side of its "
                    f"apex with only {int(sites[wide[0]])} sites in its {M} rows; not a pile granwarp solved"
                )
    if len(bad):
        what = f"the layer's {scene.layer_width} sites" if scene.geometry == "layer" else "a pile's row"
        raise GranwarpError(
            f"{path}: row {int(rr[bad[0]])} of stored pile {int(rp[bad[0]])} is not {what} (a pile's rows "
            f"start at its apex, k = 0, and each spans the one above it and a site more on each side)"
        )


def _row_forces(a, starts, ends, n_piles: int, M: int) -> dict[int, list[RowForces]]:
    out: dict[int, list[RowForces]] = {}
    for p in range(n_piles):
        rows = []
        for i in range(p * M, (p + 1) * M):
            sl = slice(int(starts[i]), int(ends[i]))
            rows.append(RowForces(k=a["k"][sl], **{n: a[n][sl].astype(np.float64) for n in NETWORK_VARIABLES[3:]}))
        out[p] = rows
    return out


def analysed_scene(stored: Scene, n_piles: int, options: dict | None = None, backend: str | None = None) -> Scene:
    """The scene whose run `analyse` reproduces: `stored` with runs = network_piles = n_piles, the
    diagnostics off, and `options` ([observables] keys of registered observables, and depths) set,
    checked as a scene's keys are (a SceneError names the key and what is allowed)."""
    options = dict(options or {})
    refused = [k for k in options if k in NOT_ANALYSED]
    if refused:
        raise SceneError(
            [
                f"observables.{refused[0]}: cannot be analysed from stored networks (it decides the piles "
                f"stored, or comes from the solve)"
            ],
            "analyse",
        )
    data = scene_to_dict(stored)
    data["runs"] = n_piles
    obs = data.setdefault("observables", {})
    obs.update(network_piles=n_piles, diagnostics=False)
    obs.update(options)
    if backend is not None:
        data["run"]["backend"] = backend
    scene = scene_from_dict(data, source="analyse")
    problem = replay_problem(scene)
    if problem:
        raise SceneError([problem], "analyse")
    return scene


def analyse(
    path: str | os.PathLike,
    *,
    backend: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    **options,
) -> Result:
    """The observables of a summary's stored networks, recomputed with other [observables] keys
    (chain_factor=3.0, window=10, depths=[20, 40], stress=True, ...; none: the stored scene's), without
    simulating. Returns the Result `simulate(result.scene)` gives (result.scene: the analysed scene,
    analysed_scene), bit for bit, diagnostics aside; write it with write_summary or save it with the
    output checks of `granwarp analyse` (granwarp.save)."""
    stored = read_networks(path)
    scene = analysed_scene(stored.scene, len(stored.networks), options, backend)
    return replay(scene, stored.networks, progress=progress)


def default_target(source: str | os.PathLike) -> Path:
    """Where `granwarp analyse RESULT.h5` writes by default: <RESULT stem>-analysed.h5 beside it."""
    source = Path(source)
    return source.with_name(source.stem + "-analysed.h5")


def save_analysis(
    result: Result,
    source: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    vtu: str | os.PathLike | None = None,
    pile: int | None = None,
    overwrite: bool = False,
    command_line: str | None = None,
) -> list[Path]:
    """Write an analysis (analyse's Result of the summary `source`) as `granwarp analyse` does: its
    summary at `out` (default_target) and, with `vtu`, the dump of one stored pile (`pile`, default the
    first) beside it, committed together; an existing file (the input among them) is refused unless
    overwrite=True, a link or FIFO there is never followed, nothing is left by a failure."""
    from ..core.files import temp_beside
    from ..io.vtu import import_meshio, network_mesh, write_vtu
    from .outputs import OutputError, locked, no_traces_on_failure, output_target, save_summary

    target = Path(out) if out is not None else default_target(source)
    targets = [target] + ([Path(vtu)] if vtu is not None else [])
    if len({os.path.abspath(t) for t in targets}) < len(targets):
        raise OutputError(f"out: the summary and the VTU dump are both {target}; give them two paths")
    for t in targets:
        output_target(t, overwrite, expected=None, out_is_file=True)
    mesh = None
    if vtu is not None:
        import_meshio()
        pile = min(result.networks) if pile is None else pile
        if pile not in result.networks:
            raise GranwarpError(f"pile: {shown(pile)} is not a stored pile (stored: 0 .. {len(result.networks) - 1})")
        s = result.scene
        mesh = network_mesh(result.networks[pile], s.theta_mean, s.option("chain_factor"), s.solver_tolerance)
    attrs = {"analysed_from": Path(source).name}
    with no_traces_on_failure(target.parent, targets), locked(target):
        others = []
        if mesh is not None:
            tmp = temp_beside(Path(vtu))
            write_vtu(tmp, mesh)
            others.append((tmp, Path(vtu)))
        save_summary(target, result, command_line, others=others, extra_attrs=attrs)
    return targets
