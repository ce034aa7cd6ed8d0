"""Rerun recordings of piles and layers: the pile's body, outline, force chains and floor forces, row by
row, and the ensemble's profiles as figures.

The recording is the way a user first sees a pile: it opens on the finished pile (recording_layout), the
force chains and the outline over a faint body like the paper's Fig. 2, a key for the colours in the
view itself; scrub the `row` timeline and it builds top-down. rerun-sdk is imported here only, so a run
without a recording (or on a machine without rerun) needs nothing but Warp.

Entity paths:
    scene                       the scene TOML (static text)
    notes                       what the recording holds and what it left out (static text)
    piles/<p>/body              one faint band per row, from the row's first site to its last, drawn
                                twice (in scene units and in UI points: see _outline)
    piles/<p>/outline           pile: its two flanks and the inner region's boundaries |x| = r/2;
                                layer: its two sides
    piles/<p>/chains            force chains: paths of bonds above chain_factor x their row's mean bond
                                force running down the pile (chain_strands), one instance per strand of the
                                pile so far, a line through its grains, with its largest force and force
                                over the row's mean, mean force, rows, bond count and sites (shown in the
                                selection panel)
    piles/<p>/floor             floor forces of the bottom row, as arrows (at the last row)
    piles/<p>/key, key_swatches the colour key: labelled points under the floor (beside a tall layer)
    piles/<p>/grains, rolled, bonds, pushes
                                [recording] detail = true only: grains of row r at (k/2, r h) (rerun's y
                                points down; class 1 inner region or a layer's grain, 2 buttress), the
                                rolled ones (white dots), downward bonds coloured by force / the row's mean
                                (viridis) and the horizontal bonds of rolled grains; hidden at first
    piles/<p>/response/*        `granwarp response --record`: the extra force (arrow, ring, label) and
                                dV / dF of each site below it, and the curve of the row at the cursor
    plots/<name>/*              the ensemble's profiles as figures (plots.figure): lambda(r), floor forces,
                                stress, P(f), or the mean response

Chunks: the recorder logs whole blocks of CHUNK_ROWS rows (rows 0..99, 100..199, ...), however the run
hands it the rows (20 at a time under a progress bar, or all at once), so a recording's chunks are the
same with or without a progress bar. The chains are one snapshot of the pile's strands so far, logged at
a block's last row whenever their number has doubled since the last snapshot and at the bottom row; the
last snapshot, which the first view shows, holds each strand once.

Budget with detail (what keeps a 400-row pile's detailed recording a few MB): the first DETAIL_SITES
sites of a recorded pile (whole rows) keep everything; deeper rows, up to `max_sites` sites, keep their
grains, rolled grains and only the bonds above STRONG_BOND x the row's mean bond force (no pushes); past
`max_sites` a row keeps body, outline and chains only. What was left out is said in `notes` and returned
by `finish`.
"""

from __future__ import annotations

import errno
import math
import os
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from ..core.errors import GranwarpError
from ..core.files import remove_stale_temps, temp_beside
from ..observables.response import ResponseStats
from ..scene import scene_to_toml
from . import plots
from .chain_strands import StrandBuilder, strand_fields
from .recording_layout import (
    BODY_COLOR,
    CHAIN_COLOR,
    CURVE_COLOR,
    DETAIL,
    DRAW_ORDER,
    FLANK_COLOR,
    FLOOR_COLOR,
    FORCE_COLOR,
    INNER_COLOR,
    INNER_EDGE_COLOR,
    LESS_LOAD_COLOR,
    MORE_LOAD_COLOR,
    OUTER_COLOR,
    PUSH_COLOR,
    RAMP,
    ROLLED_COLOR,
    blueprint,
    figure_view_px,
    figures,
)
from .recording_response import FIELD_FLOOR, FIELD_POINTS, depth_lines, field_dots, mirror_symmetric

__all__ = ["CHAIN_COLOR", "FORCE_COLOR", "MORE_LOAD_COLOR", "ROLLED_COLOR", "Recorder", "blueprint", "force_colors"]

CHUNK_ROWS = 100  # rows per logged block (one chunk per entity and block)
DETAIL_SITES = 30_000  # with detail: sites of a recorded pile (whole rows) that keep all their bonds
STRONG_BOND = 2.0  # with detail, past DETAIL_SITES: bonds above this x their row's mean bond force
BOND_RADIUS = 0.05  # grain diameters: a bond is thinner than a grain at any zoom
CHAIN_POINTS = 1.0  # a chain's radius in UI points (pixels at 100% scaling), plus up to 1.5 for the strongest
BODY_ROWS = 1.0  # a body band's radius in rows (it reaches its neighbours' centre lines): see _outline
BODY_POINTS = 1.0  # and its radius on screen, in UI points: see _outline
LINE_POINTS = 0.75  # the outline's radius in UI points: visible at any zoom, thinner than a chain
RESPONSE_BOX = (3.0, 2.0)  # the response's figure: alone on the right, in a view about as tall as wide
KEY_VIEW_PX = (480, 400)  # the smallest pile view the key's labels are spaced for (a larger one spreads them)
KEY_ROW_PX = 34  # a key's point and its label below it
KEY_COLUMN_PX = 240  # a key column's width: labels up to about 32 characters


def force_colors(rel: np.ndarray, top: float) -> np.ndarray:
    """RGBA colours of bonds with relative force `rel` (force / row mean) on a ramp clipped at `top`."""
    t = np.clip(rel / top, 0.0, 1.0) * (len(RAMP) - 1)
    i = np.minimum(t.astype(int), len(RAMP) - 2)
    w = (t - i)[:, None]
    rgb = RAMP[i] * (1 - w) + RAMP[i + 1] * w
    return np.hstack([rgb, np.full((len(rel), 1), 255.0)]).astype(np.uint8)


def chain_radius(rel: np.ndarray, top: float) -> np.ndarray:
    """Radii of chains with relative force `rel`, in UI points (rerun stores them negative): a chain
    reads as a line at the overview and stays one at any zoom, wider the stronger it is."""
    return -(CHAIN_POINTS + 0.75 * np.clip(rel / top - 1, 0, 2)).astype(np.float32)


def _segments(rr, a: np.ndarray, b: np.ndarray):
    """Two-point line strips a[i] -> b[i] as the arrow array rerun stores, built without rerun's
    per-strip Python loop (the cost of a recording is mostly this conversion otherwise)."""
    pts = np.empty((2 * len(a), 2), dtype=np.float32)
    pts[0::2], pts[1::2] = a, b
    return _polylines(rr, pts, np.full(len(a), 2))


def _polylines(rr, pts: np.ndarray, counts: np.ndarray):
    """Line strips through consecutive runs of `pts`, counts[i] points in strip i, as rerun's arrow array."""
    import pyarrow as pa
    from rerun.components import LineStrip2DBatch
    from rerun.encodings import Vec2DBatch

    offsets = pa.array(np.concatenate([[0], np.cumsum(counts)]).astype(np.int32))
    return pa.ListArray.from_arrays(
        offsets, Vec2DBatch(np.asarray(pts, np.float32)).as_arrow_array(), type=LineStrip2DBatch._ARROW_DATATYPE
    )


def _rerun():
    # rerun's own log lines (a full disk gives three, coloured, before granwarp's one-line error) are
    # for rerun's developers; RUST_LOG set by the user still turns them on
    os.environ.setdefault("RUST_LOG", "off")
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError:
        raise GranwarpError("recordings need rerun-sdk: pip install rerun-sdk") from None
    return rr, rrb


def _disconnect(rec, seconds: float) -> None:
    """rec.disconnect(), bounded: rerun's file sink can block for good in its last flush when the disk
    filled up under it, so the recording is given up after `seconds` (and rerun's exit hook, which
    would block the same way, is dropped)."""
    t = threading.Thread(target=rec.disconnect, daemon=True)
    t.start()
    t.join(seconds)
    if t.is_alive():
        import rerun as rr

        rr.unregister_shutdown()
        raise OSError(errno.EIO, f"the recording's file did not close within {seconds:g} s (is the disk full?)")


def viewer_address(url: str) -> tuple[str, int]:
    """(host, port) of a rerun viewer's gRPC address, such as rerun+http://127.0.0.1:9876/proxy."""
    from urllib.parse import urlsplit

    bad = GranwarpError(
        f"--viewer-url: {url!r} is not a rerun viewer address (allowed: "
        f"rerun+http://HOST:PORT/proxy, rerun+https://... or rerun://...)"
    )
    try:
        u = urlsplit(url)
        port = u.port
    except ValueError:
        raise bad from None
    if u.scheme not in ("rerun", "rerun+http", "rerun+https") or not u.hostname or port is None:
        raise bad
    return u.hostname, port


def viewer_answers(url: str, timeout: float = 2.0) -> bool:
    """Whether something listens at the viewer's address (a bounded wait, not rerun's reconnect loop)."""
    import socket

    host, port = viewer_address(url)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


class Recorder:
    """Streams the first piles of a run into a .rrd file (and, with `live`, to a running viewer).

    The file is written to a temporary path beside `path` and renamed by `finish`, so an interrupted
    run leaves no partial recording. response: for `granwarp response --record`, the recorded force as
    {"force": dF, "row": r, "k": k, "ux": ux, "uy": uy}; the piles' rows are then those with the force,
    and `response_rows` adds dV against the same pile without it. detail: also record grains, bonds,
    pushes and rolled grains (default: the scene's [recording] detail). run_id: the part of the
    recording id that tells two runs of one scene and seed apart (default: a fresh random one).
    """

    close_seconds = 30.0  # the most that closing the file may take (see _disconnect)

    def __init__(
        self,
        scene,
        path: str | os.PathLike,
        *,
        piles: list[int],
        max_sites: int = 1_000_000,
        live: str | None = None,
        response: dict | None = None,
        detail: bool | None = None,
        run_id: str | None = None,
    ):
        rr, _ = _rerun()
        self.notes: list[str] = []  # what a user should hear about the live stream
        if live and not viewer_answers(live):
            self.notes.append(
                f"--live: no viewer answers at {live}; recording to the file only (start a viewer first: `rerun`)"
            )
            live = None
        self.live = live
        self.scene = scene
        self.layer = scene.geometry == "layer"
        self.response = response
        self.detail = bool(scene.recording_detail if detail is None else detail)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(self.path)
        self.tmp = temp_beside(self.path)
        self.piles = list(piles)
        self.max_sites = int(max_sites)
        self.detail_sites = min(DETAIL_SITES, self.max_sites)
        self.finished = False
        self.commit_on_finish = True  # False: finish() leaves the file at self.tmp until commit()
        self.h = math.tan(scene.theta_mean) / 2
        self.c = scene.option("chain_factor")
        self.sites = {p: 0 for p in self.piles}
        self.detail_rows = {p: 0 for p in self.piles}
        self.full_rows = {p: 0 for p in self.piles}
        self.rows_seen = {p: 0 for p in self.piles}  # rows logged
        self.pending = {p: [] for p in self.piles}  # rows handed over, waiting for their block to fill
        self.chains = {p: [] for p in self.piles}  # per logged block: its strong bonds' fields
        self.strands = {p: StrandBuilder() for p in self.piles}  # the strong bonds as strands, top-down
        self.snapshot = {p: (0, 0) for p in self.piles}  # strands and strong bonds in the last logged snapshot
        self.bottom = {}
        self.extent = {p: [math.inf, -math.inf] for p in self.piles}  # x range of the pile's sites
        self.seconds = 0.0  # time spent recording, for the cost report
        t0 = time.perf_counter()
        self.run_id = run_id or uuid.uuid4().hex[:12]
        # two recordings open together stay two: rerun merges those of one recording id
        self.recording_id = f"{scene.name}-seed{scene.seed}-{self.run_id}"
        self.rec = rr.RecordingStream("granwarp", recording_id=self.recording_id)
        # one timeline, `row`: no wall-clock `log_time` beside it (the viewer shows its age as a latency)
        self.rec.set_log_time_enabled(False)
        sinks = [rr.FileSink(str(self.tmp))]
        if live:
            sinks.append(rr.GrpcSink(live))
        # a file gets its layout at the end, fitted to the pile; a live viewer also a first one now
        first = blueprint(self.piles, scene, response=response, detail=self.detail) if live else None
        self.rec.set_sinks(*sinks, default_blueprint=first)
        self.edges = {}  # pile -> (x_min, x_max) of the last row logged
        for p in self.piles:
            for entity, order in DRAW_ORDER.items():
                if entity in DETAIL and not self.detail:
                    continue
                archetype = (
                    rr.Points2D
                    if entity in ("grains", "rolled")
                    else (rr.Arrows2D if entity == "floor" else rr.LineStrips2D)
                )
                self.rec.log(f"piles/{p}/{entity}", archetype.from_fields(draw_order=order), static=True)
            if self.detail:
                grain = "grain" if self.layer else "inner region grain"
                self.rec.log(
                    f"piles/{p}/grains",
                    rr.AnnotationContext([(1, grain, INNER_COLOR), (2, "buttress grain", OUTER_COLOR)]),
                    static=True,
                )
        self.rec.log(
            "scene",
            rr.TextDocument(f"```toml\n{scene_to_toml(scene)}```", media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        self.seconds += time.perf_counter() - t0

    # -- rows, as the run solves them ---------------------------------------------------------------
    def rows(self, pile: int, first_row: int, rows) -> None:
        """Hand over rows first_row, first_row + 1, ... of a recorded pile (a list of RowForces); they are
        logged in whole blocks of CHUNK_ROWS rows (the last, short one by `finish`)."""
        t0 = time.perf_counter()
        try:
            pend = self.pending[pile]
            skip = self.rows_seen[pile] + len(pend) - first_row  # rows already handed over (a batch rerun)
            pend.extend(rows[max(skip, 0) :])
            while pend:
                start = self.rows_seen[pile]
                size = (start // CHUNK_ROWS + 1) * CHUNK_ROWS - start
                if len(pend) < size:
                    break
                block = pend[:size]
                del pend[:size]
                self._block(pile, start, block)
        finally:
            self.seconds += time.perf_counter() - t0

    def _flush(self, pile: int) -> None:
        """Log the rows still waiting and the last snapshot of the chains."""
        pend = self.pending[pile]
        if pend:
            self._block(pile, self.rows_seen[pile], list(pend))
            pend.clear()
        if self.strands[pile].n_bonds > self.snapshot[pile][1]:
            self._snapshot(pile)

    def _block(self, pile: int, first_row: int, rows) -> None:
        self._rows(pile, first_row, rows)
        if len(self.strands[pile].paths) >= max(2 * self.snapshot[pile][0], 1):
            self._snapshot(pile)

    def _snapshot(self, pile: int) -> None:
        """The pile's strands so far, at its last logged row: one instance per strand, a line through its
        grains, with its fields."""
        rr, _ = _rerun()
        c = {k: np.concatenate([b[k] for b in self.chains[pile]]) for k in self.chains[pile][0]}
        paths = self.strands[pile].paths
        fields = strand_fields(paths, c["row"], c["k"], c["to_k"], c["force"], c["rel"])
        n = len(paths)
        # a strand's points: the upper grain of each of its bonds, then the lower grain of its last
        upper = np.concatenate([np.asarray(p) for p in paths])
        last = np.cumsum([len(p) for p in paths]) - 1
        pts = np.insert(c["a"][upper], last + 1, c["b"][upper[last]], axis=0)
        self.rec.send_columns(
            f"piles/{pile}/chains",
            indexes=[rr.TimeColumn("row", sequence=[self.rows_seen[pile] - 1])],
            columns=[
                *rr.LineStrips2D.columns(
                    strips=_polylines(rr, pts, fields["bonds"] + 1),
                    radii=chain_radius(fields["force_over_row_mean"], self.c),
                ).partition([n]),
                *rr.LineStrips2D.columns(colors=np.array([CHAIN_COLOR], np.uint8)),
                *rr.AnyValues.columns(**fields).partition([n]),
            ],
        )
        self.snapshot[pile] = (n, self.strands[pile].n_bonds)

    def _tiers(self, pile: int, n: np.ndarray) -> np.ndarray:
        """Per row: 2 = everything, 1 = grains, rolled grains and the strong bonds, 0 = none of the detail."""
        tier = np.zeros(len(n), dtype=np.int64)
        if not self.detail:
            return tier
        total = self.sites[pile]
        grains_on = self.full_rows[pile] == self.rows_seen[pile]
        detail_on = self.detail_rows[pile] == self.rows_seen[pile]
        for i, cnt in enumerate(n):
            if not grains_on or total + cnt > self.max_sites:
                break
            total += cnt
            detail_on = detail_on and total <= self.detail_sites
            tier[i] = 2 if detail_on else 1
        self.sites[pile] = total
        self.detail_rows[pile] += int((tier == 2).sum())
        self.full_rows[pile] += int((tier >= 1).sum())
        return tier

    def _send(self, rr, path, r_idx, counts, keep, per_instance: dict, per_row: dict | None = None) -> None:
        """One entity's instances of the kept rows (counts per row), with components given once per row
        (rerun repeats a component's last value over the instances it lacks)."""
        if not keep.any():
            return
        arche = per_instance.pop("_archetype")
        cols = list(arche.columns(**per_instance).partition(counts[keep]))
        if per_row:
            cols += list(arche.columns(**{k: v[keep] for k, v in per_row.items()}).partition(np.ones(keep.sum(), int)))
        self.rec.send_columns(path, indexes=[rr.TimeColumn("row", sequence=r_idx[keep])], columns=cols)

    def _rows(self, pile: int, first_row: int, rows) -> None:
        rr, _ = _rerun()
        r_idx = np.arange(first_row, first_row + len(rows))
        n = np.array([len(row.k) for row in rows])
        tier = self._tiers(pile, n)
        self.rows_seen[pile] += len(rows)
        self.bottom[pile] = (r_idx[-1], rows[-1])
        k = np.concatenate([row.k for row in rows])
        ext = self.extent[pile]
        ext[0], ext[1] = min(ext[0], k.min() / 2.0), max(ext[1], k.max() / 2.0)
        rr_site = np.repeat(r_idx, n)
        # rerun's 2D views draw y downwards: y = r h puts the top row (0) at the top, the floor below
        pos = np.stack([k / 2.0, rr_site * self.h], -1).astype(np.float32)
        f = np.stack([np.concatenate([row.f1 for row in rows]), np.concatenate([row.f2 for row in rows])], 1)
        mean = np.repeat([(row.f1.sum() + row.f2.sum()) / (2 * len(row.k)) for row in rows], n)
        rel = f / mean[:, None]
        # bonds: two per site, to (x -/+ 1/2, y + h)
        end = np.repeat(pos[:, None, :], 2, axis=1)
        end[:, 0, 0] -= 0.5
        end[:, 1, 0] += 0.5
        end[:, :, 1] += self.h
        if (tier >= 1).any():
            self._detail(rr, pile, rows, r_idx, tier, n, k, rr_site, pos, end, rel)
        strong = rel > self.c
        site = np.nonzero(strong)[0]
        c = {
            "a": pos[site],
            "b": end[strong],
            "force": f[strong],
            "rel": rel[strong].astype(np.float32),
            "row": rr_site[site].astype(np.int32),
            "k": k[site].astype(np.int32),
            "to_k": (k[site] + np.where(np.nonzero(strong)[1] == 0, -1, 1)).astype(np.int32),
        }
        self.chains[pile].append(c)
        self.strands[pile].add(c["row"], c["k"], c["to_k"], c["force"])
        self._outline(rr, pile, rows, r_idx, np.ones(len(rows), bool))

    def _detail(self, rr, pile, rows, r_idx, tier, n, k, rr_site, pos, end, rel) -> None:
        """Grains, rolled grains, pushes and bonds of the rows whose tier keeps them."""
        base = f"piles/{pile}"
        row_of_site = np.repeat(np.arange(len(rows)), n)
        R = np.concatenate([row.R for row in rows])
        L = np.concatenate([row.L for row in rows])

        def per_row(value, dtype=np.float32):
            return np.repeat(np.asarray([value], dtype=dtype), len(rows), axis=0)

        site_on = np.repeat(tier >= 1, n)
        classes = np.where(self.layer | (np.abs(k) <= rr_site), 1, 2).astype(np.uint16)
        self._send(
            rr,
            f"{base}/grains",
            r_idx,
            n,
            tier >= 1,
            {"_archetype": rr.Points2D, "positions": pos[site_on], "class_ids": classes[site_on]},
            {"radii": per_row(0.25)},
        )
        rolled = site_on & ((R > 0) | (L > 0))
        cnt = np.bincount(row_of_site[rolled], minlength=len(rows))
        self._send(
            rr,
            f"{base}/rolled",
            r_idx,
            cnt,
            (tier >= 1) & (cnt > 0),
            {"_archetype": rr.Points2D, "positions": pos[rolled]},
            {"radii": per_row(0.1), "colors": per_row(ROLLED_COLOR, np.uint8)},
        )
        push = rolled & np.repeat(tier == 2, n)
        a = pos[push]
        b = a.copy()
        b[:, 0] += np.where(R > 0, 1.0, -1.0)[push]
        cnt = np.bincount(row_of_site[push], minlength=len(rows))
        self._send(
            rr,
            f"{base}/pushes",
            r_idx,
            cnt,
            cnt > 0,
            {"_archetype": rr.LineStrips2D, "strips": _segments(rr, a, b)},
            {"radii": per_row(BOND_RADIUS), "colors": per_row(PUSH_COLOR, np.uint8)},
        )
        # past the detail rows only the strong bonds
        keep = site_on[:, None] & ((np.repeat(tier == 2, n)[:, None]) | (rel > STRONG_BOND))
        start = np.repeat(pos[:, None, :], 2, axis=1)
        cnt = np.bincount(np.repeat(row_of_site, 2)[keep.ravel()], minlength=len(rows))
        self._send(
            rr,
            f"{base}/bonds",
            r_idx,
            cnt,
            (tier >= 1) & (cnt > 0),
            {
                "_archetype": rr.LineStrips2D,
                "strips": _segments(rr, start[keep], end[keep]),
                "colors": force_colors(rel[keep], self.c),
            },
            {"radii": per_row(BOND_RADIUS)},
        )

    def _outline(self, rr, pile, rows, r_idx, ones) -> None:
        """The faint body (one band per row) and the outline, segments row to row: what reads at the
        overview, where single grains are smaller than a pixel. A pile's outline is its two flanks and
        the inner region's boundaries |x| = r/2; a layer's is its two sides."""
        ext = np.array([[row.k.min() / 2.0, row.k.max() / 2.0] for row in rows])
        y1 = r_idx * self.h
        n = len(rows)
        # each row's band twice: once BODY_ROWS rows high (in scene units, which fills the body when
        # zoomed in) and once BODY_POINTS high on screen (which fills it at the overview, where a row
        # is under a pixel high and a band that thin is drawn part-transparent: stripes)
        lo = np.repeat(np.stack([ext[:, 0] - 0.5, y1], -1), 2, axis=0).astype(np.float32)
        hi = np.repeat(np.stack([ext[:, 1] + 0.5, y1], -1), 2, axis=0).astype(np.float32)
        self._send(
            rr,
            f"piles/{pile}/body",
            r_idx,
            np.full(n, 2),
            ones,
            {
                "_archetype": rr.LineStrips2D,
                "strips": _segments(rr, lo, hi),
                "radii": np.tile(np.array([BODY_ROWS * self.h, -BODY_POINTS], np.float32), n),
            },
            {"colors": np.tile(np.array(BODY_COLOR, np.uint8), (n, 1))},
        )
        prev = self.edges.get(pile)
        prev_ext = np.vstack([[ext[0]] if prev is None else [prev], ext[:-1]])
        y0 = np.maximum(r_idx - 1, 0) * self.h
        if self.layer:
            # the sides half a grain outside the outermost sites: the bonds of those sites stay inside
            lo, hi = -0.5, self.scene.layer_width
            segs = [
                (np.stack([np.full(n, lo), y0], -1), np.stack([np.full(n, lo), y1], -1)),
                (np.stack([np.full(n, hi), y0], -1), np.stack([np.full(n, hi), y1], -1)),
            ]
        else:
            half, half0 = r_idx / 2.0, np.maximum(r_idx - 1, 0) / 2.0
            segs = [
                (np.stack([prev_ext[:, 0], y0], -1), np.stack([ext[:, 0], y1], -1)),
                (np.stack([prev_ext[:, 1], y0], -1), np.stack([ext[:, 1], y1], -1)),
                (np.stack([-half0, y0], -1), np.stack([-half, y1], -1)),
                (np.stack([half0, y0], -1), np.stack([half, y1], -1)),
            ]
        m = len(segs)
        a = np.stack([s[0] for s in segs], 1).reshape(-1, 2).astype(np.float32)  # row-major: m per row
        b = np.stack([s[1] for s in segs], 1).reshape(-1, 2).astype(np.float32)
        colors = np.tile(np.array([FLANK_COLOR, FLANK_COLOR, INNER_EDGE_COLOR, INNER_EDGE_COLOR][:m], np.uint8), (n, 1))
        self._send(
            rr,
            f"piles/{pile}/outline",
            r_idx,
            np.full(n, m),
            ones,
            {"_archetype": rr.LineStrips2D, "strips": _segments(rr, a, b), "colors": colors},
            {"radii": np.full(n, -LINE_POINTS, np.float32)},
        )
        self.edges[pile] = tuple(ext[-1])

    # -- the response to a point force (granwarp response --record) ----------------------------------
    def response_rows(self, pile: int, plain, forced) -> None:
        """Log dV / dF of every row below the force: `plain` and `forced` are the pile's rows (RowForces)
        without and with the recorded force (the rows already logged through `rows` are `forced`)."""
        rr, _ = _rerun()
        t0 = time.perf_counter()
        F, r0 = self.response["force"], self.response["row"]
        x0, y0 = self.response["k"] / 2.0, r0 * self.h
        # as long as a twentieth of the pile's height, at least eight rows: visible at the overview
        L = max(8 * self.h, 0.05 * len(forced) * self.h)
        vec = np.array([[self.response["ux"] * L, self.response["uy"] * L]], np.float32)
        # what the selection panel shows for either: the force in W and its site as the scene gives it
        angle = float(np.degrees(np.arctan2(self.response["ux"], self.response["uy"])))
        where = rr.AnyValues(force_W=float(F), depth=int(r0) + 1, x=float(x0), angle_from_vertical_deg=angle)
        self.rec.set_time("row", sequence=int(r0))
        self.rec.log(
            f"piles/{pile}/response/force",
            rr.Arrows2D(
                origins=np.array([[x0, y0]], np.float32) - vec,
                vectors=vec,
                colors=[FORCE_COLOR],
                radii=rr.Radius.ui_points(2.0),
                draw_order=48.0,
            ),
            where,
        )
        self.rec.log(
            f"piles/{pile}/response/site",
            rr.Points2D([[x0, y0]], colors=[FORCE_COLOR], radii=rr.Radius.ui_points(5.0), draw_order=47.0),
            where,
        )
        self.rec.reset_time()
        rows = range(r0, min(len(plain), len(forced)))
        field_n, pos, col, rad, prof, tops = [], [], [], [], [], []
        for r in rows:
            k = np.union1d(plain[r].k, forced[r].k)
            dV = np.zeros(len(k))
            dV[np.searchsorted(k, forced[r].k)] += forced[r].V
            dV[np.searchsorted(k, plain[r].k)] -= plain[r].V
            dV /= F
            top = np.abs(dV).max()
            tops.append(top)
            on, radii = field_dots(dV)
            field_n.append(len(on))
            pos.append(np.stack([k[on] / 2.0, np.full(len(on), r * self.h)], -1))
            col.append(
                np.where(
                    (dV[on] > 0)[:, None], np.array(MORE_LOAD_COLOR, np.uint8), np.array(LESS_LOAD_COLOR, np.uint8)
                )
            )
            rad.append(-radii)  # UI points
            prof.append(np.stack([k / 2.0, r * self.h - 6 * self.h * dV / max(top, 1e-300)], -1))
        if field_n:
            lo = min(row.k.min() for row in forced) / 2.0
            hi = max(row.k.max() for row in forced) / 2.0
            corner = (lo - 1.0, -0.04 * len(forced) * self.h, self._per_px(hi - lo))
            self._response_field(rr, pile, np.asarray(list(rows)), (field_n, pos, col, rad), prof, tops, corner)
        self.seconds += time.perf_counter() - t0

    def _response_field(self, rr, pile, r_idx, field, prof, tops, corner) -> None:
        """The dots of dV/dF row by row, the curve of each row and its scale; corner: the top left corner
        of the view the pile opens on (x, y) and its grain diameters per pixel, where the scale goes."""
        field_n, pos, col, rad = field
        keep = np.asarray(field_n) > 0
        self._send(
            rr,
            f"piles/{pile}/response/field",
            r_idx,
            np.asarray(field_n),
            keep,
            {
                "_archetype": rr.Points2D,
                "positions": np.concatenate(pos).astype(np.float32),
                "colors": np.concatenate(col),
                "radii": np.concatenate(rad).astype(np.float32),
            },
            {"draw_order": np.full(len(r_idx), 42.0, np.float32)},
        )
        n = len(r_idx)
        self.rec.send_columns(
            f"piles/{pile}/response/profile",
            indexes=[rr.TimeColumn("row", sequence=r_idx)],
            columns=[
                *rr.LineStrips2D.columns(strips=[p.astype(np.float32) for p in prof]),
                *rr.LineStrips2D.columns(
                    colors=np.tile(np.array(CURVE_COLOR, np.uint8), (n, 1)),
                    radii=np.full(n, -1.5, np.float32),
                    draw_order=np.full(n, 44.0, np.float32),
                ),
            ],
        )
        # the curve's scale (six rows high for the row's largest |dV/dF|) in the view's top left corner,
        # inside the pile's box and beside no grain (a pile is narrow at its top); a label is centred on
        # its point, so the point moves with the text's length to keep the label's left edge in place
        texts = [f"depth {r + 1}: 6 rows = |dV/dF| {t:.3g}" for r, t in zip(r_idx, tops)]
        x0, y0, per_px = corner
        at = np.array(
            [[x0 + (plots.CHAR_PX * len(t) / 2 + 6) * per_px, y0 + (plots.LINE_PX / 2 + 2) * per_px] for t in texts],
            np.float32,
        )
        self.rec.send_columns(
            f"piles/{pile}/response/profile_scale",
            indexes=[rr.TimeColumn("row", sequence=r_idx)],
            columns=rr.Points2D.columns(
                positions=at,
                labels=texts,
                colors=np.tile(plots.label_colors(np.array([CURVE_COLOR])), (n, 1)),
                radii=np.full(n, -1.0, np.float32),
                show_labels=np.ones(n, bool),
            ),
        )

    def _per_px(self, width: float) -> float:
        """Grain diameters per pixel of the smallest pile view laid out for, for a pile `width` wide."""
        return (width + 2.0) / KEY_VIEW_PX[0]

    # -- the end of the run --------------------------------------------------------------------------
    def _layout(self, p: int, n_key: int) -> tuple[tuple[float, float, float, float], np.ndarray, float]:
        """What the pile view opens on (x_min, x_max, y_min, y_max), where the key's points go (below the
        floor in two columns, beside a layer taller than wide in one), and the view's grain diameters per
        pixel. Labels have a fixed size on screen, so their spacing is in pixels of the smallest pile view
        laid out for (KEY_VIEW_PX): a larger view spreads them apart, none overlaps them."""
        lo, hi = self.extent[p]
        H = max(self.rows_seen[p], 2) * self.h
        x0, x1, y0, y1 = lo - 1.0, hi + 1.0, -0.04 * H, 1.1 * H
        scale = min(KEY_VIEW_PX[0] / (x1 - x0), KEY_VIEW_PX[1] / (y1 - y0))  # pixels per grain diameter
        if self.layer and hi - lo < H:  # a tall layer has room beside it, a pile or a wide layer below
            scale = min(KEY_VIEW_PX[0] / (x1 - x0 + (KEY_COLUMN_PX + 20) / scale), KEY_VIEW_PX[1] / (y1 - y0))
            x = np.full(n_key, hi + (KEY_COLUMN_PX / 2 + 10) / scale)
            y = 0.02 * H + KEY_ROW_PX / scale * np.arange(n_key)
            x1 = hi + (KEY_COLUMN_PX + 20) / scale
        else:
            rows = -(-n_key // 2)
            top = H + 0.05 * max(hi - lo, 1.0) + 0.05 * H  # under the floor arrows (5% of the base long)
            y1 = top + (rows + 0.5) * KEY_ROW_PX / scale
            scale = min(KEY_VIEW_PX[0] / (x1 - x0), KEY_VIEW_PX[1] / (y1 - y0))
            # two columns, each as wide as a label at the smallest view
            half = max((hi - lo) / 4, KEY_COLUMN_PX / 2 / scale)
            col, row = np.arange(n_key) // rows, np.arange(n_key) % rows
            x = (lo + hi) / 2 + (2 * col - 1) * half
            y = top + (row + 0.25) * KEY_ROW_PX / scale
            y1 = max(y1, y[-1] + 0.75 * KEY_ROW_PX / scale)
            x0, x1 = min(x0, x.min() - half), max(x1, x.max() + half)
        bounds = (float(x0), float(x1), float(y0), float(y1))
        return bounds, np.stack([x, y], -1).astype(np.float32), 1.0 / scale

    def _key_items(self) -> list[tuple[tuple, str]]:
        c = self.c
        if self.response is not None:
            items = [
                (FORCE_COLOR, "the extra force dF, its site"),
                (MORE_LOAD_COLOR, "dV/dF > 0: more load"),
                (LESS_LOAD_COLOR, "dV/dF < 0: less load"),
                (CURVE_COLOR, "curve: dV/dF of the cursor's row"),
                (CHAIN_COLOR, "force chain (hidden: chains)"),
            ]
        else:
            items = [(CHAIN_COLOR, f"force chain: bond > {c:g} x row mean")]
        items += [(FLANK_COLOR, "layer sides" if self.layer else "flanks")]
        if not self.layer:
            items += [(INNER_EDGE_COLOR, "inner region |x| = r/2")]
        items += [(FLOOR_COLOR, "floor forces (arrows)")]
        if self.detail:
            items += [(INNER_COLOR, ("grain" if self.layer else "inner-region grain") + " (hidden)")]
            if not self.layer:
                items += [(OUTER_COLOR, "buttress grain (hidden)")]
            items += [
                (ROLLED_COLOR, "rolled grain (hidden)"),
                (PUSH_COLOR, "push of a rolled grain (hidden)"),
                (tuple(RAMP[2].astype(int)) + (255,), f"bond at {0.4 * c:g} x row mean (hidden)"),
                (tuple(RAMP[-1].astype(int)) + (255,), f"bond at {c:g} x row mean (hidden)"),
            ]
        return items

    def _key(self, rr, p: int) -> tuple[tuple[float, float, float, float], float]:
        """The colour key, in the view (labelled points); returns the bounds the view opens on and its
        grain diameters per pixel."""
        items = self._key_items()
        bounds, at, per_px = self._layout(p, len(items))
        colors = np.array([it[0] for it in items], np.uint8)
        # the true colour is drawn on top of the label's point as a swatch
        self.rec.log(
            f"piles/{p}/key",
            rr.Points2D(
                at,
                colors=plots.label_colors(colors),
                labels=[it[1] for it in items],
                radii=rr.Radius.ui_points(5.0),
                show_labels=True,
                draw_order=50.0,
            ),
            static=True,
        )
        self.rec.log(
            f"piles/{p}/key_swatches",
            rr.Points2D(at, colors=colors, radii=rr.Radius.ui_points(4.0), draw_order=51.0),
            static=True,
        )
        return bounds, per_px

    def _floor(self, rr, p: int) -> None:
        r, row = self.bottom[p]
        Rl = np.concatenate([[0.0], row.R[:-1]])
        Lr = np.concatenate([row.L[1:], [0.0]])
        gx = row.Ax + Rl - Lr - row.R + row.L
        # the largest floor force drawn 5% of the base long, pointing down into the floor (y down)
        width = max(row.k.max() - row.k.min(), 2) / 2.0
        scale = 0.05 * width / max(np.hypot(gx, row.V).max(), 1e-300)
        origins = np.stack([row.k / 2, np.full(len(row.k), (r + 1) * self.h)], -1)
        self.rec.set_time("row", sequence=int(r))
        self.rec.log(
            f"piles/{p}/floor",
            rr.Arrows2D(
                origins=origins,
                vectors=np.stack([gx, row.V], -1) * scale,
                colors=[FLOOR_COLOR],
                radii=rr.Radius.ui_points(0.5),
            ),
        )
        self.rec.reset_time()

    def _force_label(self, rr, p: int, per_px: float, right: float) -> None:
        """dF's value beside its arrow, where it hides neither the site nor the arrow: right of it, or left
        of it where it would run past `right`, the right edge of the view the pile opens on."""
        r = self.response
        text = f"dF = {r['force']:g} W (depth {r['row'] + 1}, x = {r['k'] / 2:g})"
        L = max(8 * self.h, 0.05 * self.rows_seen[p] * self.h)
        half = plots.CHAR_PX * len(text) / 2 * per_px
        off = half + 12 * per_px
        side = 1 if r["k"] / 2 + off + half <= right else -1
        at = [[r["k"] / 2 + side * off, r["row"] * self.h - 0.6 * L]]
        self.rec.set_time("row", sequence=int(r["row"]))
        self.rec.log(
            f"piles/{p}/response/label",
            rr.Points2D(
                np.array(at, np.float32),
                labels=[text],
                colors=plots.label_colors(np.array([FORCE_COLOR])),
                radii=rr.Radius.ui_points(0.0),
                show_labels=True,
                draw_order=49.0,
            ),
        )
        self.rec.reset_time()

    def finish(self, result) -> list[str]:
        """Log the floor forces, the key and the ensemble's figures, close the file; returns what was left out."""
        rr, _ = _rerun()
        left_out, bounds = [], {}
        word = "layer" if self.layer else "pile"
        for p in self.piles:
            self._flush(p)
            if p not in self.bottom:
                continue
            self._floor(rr, p)
            bounds[p], per_px = self._key(rr, p)
            if self.response is not None:
                self._force_label(rr, p, per_px, bounds[p][1])
            d, f, seen = self.detail_rows[p], self.full_rows[p], self.rows_seen[p]
            if self.detail and d < f:
                left_out.append(
                    f"{word} {p}: rows {d}..{f - 1} keep their grains and rolled grains but no pushes and "
                    f"only the bonds above {STRONG_BOND:g} x their row's mean bond force (everything is "
                    f"kept for the first {self.detail_sites:,} sites)"
                )
            if self.detail and f < seen:
                left_out.append(
                    f"{word} {p}: rows {f}..{seen - 1} keep only their body, outline and force chains "
                    f"(grains, other bonds and pushes past {self.max_sites:,} sites are left out)"
                )
        if isinstance(getattr(result, "stats", None), ResponseStats):
            bounds.update(self._response_figure(rr, result))
        else:
            bounds.update(self._ensemble_figures(rr, result))
        self.rec.log(
            "notes", rr.TextDocument(self._notes(result, left_out), media_type=rr.MediaType.MARKDOWN), static=True
        )
        self.rec.send_blueprint(
            blueprint(self.piles, self.scene, bounds=bounds, response=self.response, detail=self.detail)
        )
        try:
            self.rec.flush(timeout_sec=30.0)
        except RuntimeError as e:
            if not self.live:
                raise
            self.notes.append(
                f"--live: the viewer at {self.live} stopped answering ({e}); the file recording is complete"
            )
        _disconnect(self.rec, self.close_seconds)
        self.finished = True
        if self.commit_on_finish:
            self.commit()
        return left_out

    def _notes(self, result, left_out) -> str:
        word = "layer" if self.layer else "pile"
        edges = (
            "the sides (teal)" if self.layer else "the flanks (teal), the inner region's boundaries |x| = r/2 (blue)"
        )
        notes = [
            "# granwarp recording",
            "",
            (
                f"Scene `{self.scene.name}`, seed {self.scene.seed}: {result.n_piles} {word}s x {self.scene.rows} "
                f"rows; recorded {word}s {', '.join(map(str, self.piles))} (recording `{self.recording_id}`)."
            ),
            "",
            f"The {word} opens finished, drawn top row up, floor down (as the paper's Fig. 2). The time panel "
            "opens hidden: its toggle (the middle of the three panel icons, top right) shows it; scrub its `row` "
            f"timeline and the {word} builds top-down. The key in the view names the colours: the faint body, {edges}",
        ]
        if self.response is None:
            notes[-1] += (
                f", the force chains (red: paths of bonds above {self.c:g} x their row's mean bond force "
                f"running down the {word}, where two meet or one forks the stronger going on; a few pixels wide "
                "at any zoom, wider the stronger) and the floor forces of the bottom row (arrows, the largest "
                "5% of the base long). Click a chain for, in the selection panel (the panel's icon, top "
                "right), its largest force [W] and force over its row's mean, its mean force, the rows of its "
                "first and last bond, its bond count and its sites (row, x) from top to bottom. The chains "
                f"are snapshots of the {word} so far, one each time their number has doubled and one at the "
                "bottom row: while scrubbing they may lag the body."
            )
        else:
            r = self.response
            notes[-1] += (
                " and the floor forces of the bottom row (arrows). The force chains are hidden: show them with "
                "the eye of `chains` in the blueprint panel (left)."
            )
            notes += [
                "",
                (
                    f"The {word} carries an extra force dF = {r['force']:g} W on the site x = {r['k'] / 2:g} at "
                    f"depth {r['row'] + 1} (the scene's [response] depth, rows counted 1 .. {self.scene.rows} from "
                    f"the top; orange arrow and ring). Below it each site is marked by its response dV/dF (the "
                    f"change of its vertical load per unit force, against the same {word} without the force): "
                    f"purple more, green less, the dot's area by |dV| over the row's largest, at least "
                    f"{FIELD_POINTS[0]:g} UI point in radius, so that it reads at the overview; sites below "
                    f"{FIELD_FLOOR:.0%} of their row's largest |dV| are not drawn. The pink curve is dV/dF of "
                    "the row at the time cursor, six rows high for the row's largest |dV/dF| (the label in the "
                    "view's top left corner gives the value)."
                ),
                "",
                self._response_figure_note(),
            ]
        if self.detail:
            grains = "Grains (sand)" if self.layer else "Grains (sand: inner region, blue: buttresses)"
            notes += [
                "",
                f"{grains}, rolled grains (white dots), bonds (viridis by force over the row's mean) and the "
                "pushes of rolled grains (orange) are hidden: show each with its eye in the blueprint panel (left).",
            ]
        else:
            notes += [
                "",
                "Grains, bonds, pushes and rolled grains are not in this recording (they are most of a "
                "recording's bytes): `[recording] detail = true` in the scene, or `granwarp simulate "
                "--record-detail`, adds them.",
            ]
        if self.response is None:
            titles = "; ".join(f.title for f in figures(self.scene))
            notes += [
                "",
                f"The figures on the right (whatever the timeline): {titles}. Click a line for its values.",
            ]
            if self.scene.option("response.forces"):
                notes += [
                    "",
                    "This run solves the scene's piles without its [response] force: `granwarp response "
                    f"{self.scene.name} --record` records the force and its response.",
                ]
        notes += ["", "Left out: " + "; ".join(left_out) + "."] if left_out else ["", "Nothing was left out."]
        return "\n".join(notes)

    def commit(self) -> None:
        """Put the finished recording in place (the CLI calls this right after the summary is written,
        so that the two files of one run land together)."""
        os.replace(self.tmp, self.path)

    def _draw(self, rr, fig, series) -> tuple[float, float, float, float]:
        view = figure_view_px(len(figures(self.scene)))
        return plots.figure(
            self.rec, rr, fig.origin, series, xlabel=fig.xlabel, ylabel=fig.ylabel, log_y=fig.log_y, view=view
        )

    def _ensemble_figures(self, rr, result) -> dict:
        """The scene's profiles as figures; returns each figure's bounds by origin."""
        v = result.variables()
        pal = plots.PALETTE
        out = {}
        for fig in figures(self.scene):
            name = fig.origin.split("/")[-1]
            series = []
            if name == "lambda":
                rows = np.arange(result.scene.rows, dtype=float)
                if "lambda_row" in v and not self.layer:
                    series.append(plots.Series("lambda(r)", rows, v["lambda_row"].data, pal[0]))
                if "rolling_fraction" in v:
                    series.append(plots.Series("fraction that roll", rows, v["rolling_fraction"].data, pal[1]))
            elif name == "floor":
                x = result.stats("floor").x
                series = [
                    plots.Series("f_y", x, v["floor_fy"].data, pal[0]),
                    plots.Series("f_x", x, v["floor_fx"].data, pal[1]),
                ]
            elif name == "stress":
                x = result.stats("stress").x
                series = [
                    plots.Series(c, x, v[c].data[-1], pal[i])
                    for i, c in enumerate(("sigma_yy", "sigma_xx", "sigma_xy"))
                ]
            elif name == "pf":
                edges = result.stats("forces").LINEAR_EDGES
                f = 0.5 * (edges[1:] + edges[:-1])
                series = [
                    plots.Series(f"depth {d}", f, v["pf_linear"].data[i], pal[i % len(pal)])
                    for i, d in enumerate(result.scene.measured_depths)
                ]
            out[fig.origin] = self._draw(rr, fig, series)
        return out

    def _response_figure_note(self) -> str:
        text = (
            "The figure on the right: the ensemble's mean dV/dF at the measured depths against x - x0, one line "
            "per depth, its band one standard error either side (the file's `response_fy_se`)."
        )
        if mirror_symmetric(self.scene):
            text += (
                " The ensemble is mirror symmetric about the force's column (a vertical force on the axis of a "
                "pile, or on a layer), so each line is the mean of the profile at x0 + u and at x0 - u: the "
                "same expectation with less noise. Its band is the mean of the two sides' standard errors, "
                "an upper bound on the average's. Click a line for its values: `data_y` as drawn, "
                "`file_mean` the file's profile itself."
            )
        else:
            text += " Click a line for its values (`data_y`, the file's profile; `band_half_width`)."
        return text

    def _response_figure(self, rr, result) -> dict:
        """The ensemble's mean dV / dF of the recorded force at each measured depth, against x - x0, each
        line with its band of standard errors; mirror-averaged about x0 where the ensemble is symmetric."""
        s = result.stats
        v = result.variables()
        j = int(np.argmin(np.abs(s.forces - self.response["force"])))
        (fig,) = figures(self.scene, self.response)
        symmetric = mirror_symmetric(self.scene)
        lines = depth_lines(
            s,
            v["response_fy"].data,
            v["response_fy_se"].data,
            j,
            symmetric=symmetric,
            period=self.scene.layer_width if self.layer else None,
        )
        pal = plots.PALETTE
        series = [
            plots.Series(
                f"depth {ln.depth}",
                ln.x,
                ln.y,
                pal[d % len(pal)],
                band=ln.band,
                values={"band_half_width": ln.band, "file_mean": ln.mean},
            )
            for d, ln in enumerate(lines)
        ]
        notes = (
            ["x0 + u and x0 - u averaged", "band: +- 1 standard error"] if symmetric else ["band: +- 1 standard error"]
        )
        out = plots.figure(
            self.rec,
            rr,
            fig.origin,
            series,
            xlabel=fig.xlabel,
            ylabel=fig.ylabel,
            notes=notes,
            box=RESPONSE_BOX,
            view=figure_view_px(1),
        )
        return {fig.origin: out}

    def abort(self) -> None:
        try:
            _disconnect(self.rec, self.close_seconds)
        finally:
            if self.tmp.exists():
                self.tmp.unlink()
