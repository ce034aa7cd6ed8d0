"""Figures drawn into a rerun 2D view: a framed plot with ticks, axis titles with units, series as lines
and a legend by name.

rerun's time-series and bar-chart views (0.41) take no axis titles and no log axis, and plot against the
timeline selected in the time panel only (the pile's `row`), so a profile across the floor or P(f)
cannot be a line there. A figure drawn as 2D geometry has all of it and shows whatever the timeline.

A figure at `path` logs, all static:
    path/frame      the axes' box and its ticks (line strips)
    path/ticks      the tick labels (labelled points)
    path/titles     the axis titles, with units
    path/legend     one labelled point per series, in the series' colour, right of the box, and under
                    them the figure's notes (what is drawn), in grey
    path/<series>   each series as line strips (a gap where a value is missing), with its name and its
                    values (data_x, data_y and the series' own: what the selection panel shows)
    path/bands/<series>
                    a series' band (y +- its half-width), one vertical segment per point in a muted
                    tint of its colour, under every line (rerun 0.41 draws 2D lines and points opaque,
                    so a band cannot be a translucent fill)
rerun's 2D views draw y downwards: the figure's y is flipped so that larger values are higher.
Labels have a fixed size on screen; their offsets are in units of the box for a plot at least
MIN_SCALE pixels per unit (a smaller view overlaps them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BOX = (3.0, 1.0)  # the plot box's width and height (the views on the right are wide and low)
LINE_ORDER = 21.0  # series' draw order: over the frame (rerun's default for lines: 20)
BAND_ORDER = 15.0  # bands' draw order: under the frame and the lines
MIN_SCALE = 110.0  # pixels per box unit of the smallest plot the label offsets are laid out for
CHAR_PX, LINE_PX = 7.0, 14.0  # rerun's label font: an average character's width and a line's height
AXIS_COLOR = (128, 128, 128, 255)  # mid grey: reads on the light and on the dark theme
# Okabe and Ito's colour-blind safe set, without its yellow (too light on white) and black (on dark)
PALETTE = [(0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (230, 159, 0), (86, 180, 233)]


@dataclass
class Series:
    name: str  # its legend entry (with units where the figure's axis has several quantities)
    x: np.ndarray
    y: np.ndarray
    color: tuple
    band: np.ndarray | None = None  # the half-width of a band around y (an error), or none
    values: dict | None = None  # more values per point for the selection panel, by name


def label_colors(colors: np.ndarray) -> np.ndarray:
    """Colours for text: rerun writes a label in its point's colour, so a colour too light or too dark for
    one of the two themes gets a mid-tone of the same hue."""
    colors = np.asarray(colors, np.uint8)
    lum = (colors[:, :3].astype(float) @ [0.299, 0.587, 0.114]) / 255
    factor = np.where((lum > 0.6) | (lum < 0.25), 0.45 / np.maximum(lum, 0.05), 1.0)
    rgb = np.clip(colors[:, :3] * factor[:, None], 0, 255).astype(np.uint8)
    alpha = colors[:, 3:] if colors.shape[1] == 4 else np.full((len(colors), 1), 255, np.uint8)
    return np.hstack([rgb, alpha])


def nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """Round tick values (1, 2 or 5 times a power of ten apart) covering [lo, hi], about n of them."""
    if not hi > lo:
        lo, hi = lo - 0.5 * max(abs(lo), 1.0), hi + 0.5 * max(abs(hi), 1.0)
    raw = (hi - lo) / max(n - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first, last = math.floor(lo / step + 1e-9), math.ceil(hi / step - 1e-9)
    return np.arange(first, last + 1) * step


def tick_text(v: float, step: float, log: bool) -> str:
    if log:
        e = int(round(v))
        return f"1e{e}" if abs(e) >= 3 else f"{10.0**e:g}"
    digits = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    return f"{v:.{digits}f}" if abs(v) > 0.5 * step else "0"


def _runs(ok: np.ndarray) -> list[slice]:
    """The runs of consecutive True values, as slices."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    return [slice(a, b) for a, b in zip(edges[0::2], edges[1::2])]


def band_color(color) -> tuple:
    """A band's colour: its line's hue, muted towards a mid grey, so the line drawn over it stands out on
    the light and on the dark theme."""
    c = 0.45 * np.asarray(color[:3], float) + 0.55 * np.array([150.0, 150.0, 150.0])
    return (*(int(round(v)) for v in c), 255)


def figure(
    rec,
    rr,
    path: str,
    series: list[Series],
    *,
    xlabel: str,
    ylabel: str,
    log_y: bool = False,
    notes=(),
    box: tuple[float, float] = BOX,
) -> tuple[float, float, float, float]:
    """Log the figure at `path` (static); returns the (x_min, x_max, y_min, y_max) its view opens on.
    notes: lines under the legend that say what is drawn (a band's meaning, an average); box: the plot
    box's width and height (a figure alone in a tall view gets a taller one)."""
    W, H = box
    ys = [np.log10(np.where(s.y > 0, s.y, np.nan)) if log_y else np.asarray(s.y, float) for s in series]
    finite = [np.isfinite(y) & np.isfinite(s.x) for s, y in zip(series, ys)]
    xs_all = np.concatenate([s.x[ok] for s, ok in zip(series, finite)] + [np.zeros(0)])
    ys_all = np.concatenate(
        [y[ok] for y, ok in zip(ys, finite)]
        + [(y + sign * s.band)[ok] for s, y, ok in zip(series, ys, finite) if s.band is not None for sign in (-1, 1)]
        + [np.zeros(0)]
    )
    if not len(xs_all):
        xs_all, ys_all = np.zeros(1), np.zeros(1)
    xt = nice_ticks(xs_all.min(), xs_all.max())
    lo, hi = (min(ys_all.min(), 0.0) if ys_all.min() >= 0 else ys_all.min()), ys_all.max()
    yt = np.arange(math.floor(ys_all.min()), math.ceil(hi) + 1.0) if log_y else nice_ticks(lo, hi)
    if log_y and len(yt) < 2:
        yt = np.array([yt[0] - 1, yt[0]])
    x0, x1, y0, y1 = xt[0], xt[-1], yt[0], yt[-1]

    def X(x):
        return (np.asarray(x, float) - x0) / (x1 - x0) * W

    def Y(y):
        return H - (np.asarray(y, float) - y0) / (y1 - y0) * H

    unit = 1.0 / MIN_SCALE  # box units per pixel at the smallest scale laid out for
    tick = 5 * unit
    strips = [np.array([[0, 0], [W, 0], [W, H], [0, H], [0, 0]], np.float32)]
    strips += [np.array([[X(v), H], [X(v), H + tick]], np.float32) for v in xt]
    strips += [np.array([[0, Y(v)], [-tick, Y(v)]], np.float32) for v in yt]
    if not log_y and y0 < 0 < y1:
        strips.append(np.array([[0, Y(0)], [W, Y(0)]], np.float32))
    rec.log(f"{path}/frame", rr.LineStrips2D(strips, colors=[AXIS_COLOR], radii=rr.Radius.ui_points(0.5)), static=True)
    xstep, ystep = xt[1] - xt[0], yt[1] - yt[0]
    xlabels = [tick_text(v, xstep, False) for v in xt]
    ylabels = [tick_text(v, ystep, log_y) for v in yt]
    # a point's label is centred under it: x labels under their ticks, y labels left of theirs
    at = [(X(v), H + tick) for v in xt]
    at += [(-tick - (CHAR_PX * len(t) / 2 + 4) * unit, Y(v) - (LINE_PX / 2 + 3) * unit) for v, t in zip(yt, ylabels)]
    rec.log(
        f"{path}/ticks",
        rr.Points2D(
            np.array(at, np.float32),
            labels=xlabels + ylabels,
            colors=[AXIS_COLOR],
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
        ),
        static=True,
    )
    left = (CHAR_PX * max(len(t) for t in ylabels) + 16) * unit + tick  # the tick labels' margin
    # the y title above the axis, starting at the view's left edge: a long one is not cut there
    titles = [
        (W / 2, H + tick + (LINE_PX + 6) * unit),
        (-left + (CHAR_PX * len(ylabel) / 2 + 2) * unit, -(2 * LINE_PX + 6) * unit),
    ]
    rec.log(
        f"{path}/titles",
        rr.Points2D(
            np.array(titles, np.float32),
            labels=[xlabel, ylabel],
            colors=[AXIS_COLOR],
            radii=rr.Radius.ui_points(0.0),
            show_labels=True,
        ),
        static=True,
    )
    for i, (s, y, ok) in enumerate(zip(series, ys, finite)):
        if s.band is not None and ok.any():
            b = np.asarray(s.band, float)[ok]
            _band(rec, rr, f"{path}/bands/{slug(s.name)}", (X(s.x[ok]), Y(y[ok] - b), Y(y[ok] + b)), s, ok, i)
        pts = np.stack([X(s.x), Y(np.where(ok, y, 0.0))], -1).astype(np.float32)
        runs = [pts[r] for r in _runs(ok)]
        single = [p for p in runs if len(p) == 1]
        strips = [p for p in runs if len(p) > 1] + [np.vstack([p, p]) for p in single]
        if strips:
            more = {k: np.asarray(v)[ok] for k, v in (s.values or {}).items()}
            rec.log(
                f"{path}/{slug(s.name)}",
                # the first series over the later ones (the response's shallowest depth, its tallest
                # and narrowest line, over the deeper depths' noise)
                rr.LineStrips2D(
                    strips, colors=[s.color], radii=rr.Radius.ui_points(1.0), draw_order=LINE_ORDER - 0.01 * i
                ),
                rr.AnyValues(series=s.name, data_x=s.x[ok], data_y=np.asarray(s.y, float)[ok], **more),
                static=True,
            )
    _legend(rec, rr, path, series, list(notes), unit, W)
    right = (CHAR_PX * max([len(s.name) for s in series] + [len(t) for t in notes] + [0]) + 20) * unit
    return (-left, W + right, -(2 * LINE_PX + 10) * unit, H + tick + (2 * LINE_PX + 12) * unit)


def _band(rec, rr, path: str, ends, s: Series, ok: np.ndarray, i: int) -> None:
    """A series' band as one vertical segment per point, ends = (x, lo, hi) in plot box units, packed a
    pixel or less apart at the overview; the first series' band on top of the others', all under the lines."""
    x, lo, hi = ends
    strips = np.stack([np.stack([x, lo], -1), np.stack([x, hi], -1)], 1).astype(np.float32)
    rec.log(
        path,
        rr.LineStrips2D(
            strips, colors=[band_color(s.color)], radii=rr.Radius.ui_points(0.75), draw_order=BAND_ORDER - 0.01 * i
        ),
        rr.AnyValues(series=f"{s.name}: band", data_x=s.x[ok], band_half_width=np.asarray(s.band, float)[ok]),
        static=True,
    )


def _legend(rec, rr, path: str, series: list[Series], notes: list[str], unit: float, W: float) -> None:
    """The legend right of the box, from its top, one line per series, then the notes in grey: it hides
    no data."""
    names = [s.name for s in series]
    at = [(W + (CHAR_PX * len(t) / 2 + 10) * unit, (LINE_PX + 6) * i * unit) for i, t in enumerate(names)]
    if series:
        rec.log(
            f"{path}/legend",
            rr.Points2D(
                np.array(at, np.float32),
                labels=names,
                colors=label_colors(np.array([s.color for s in series])),
                radii=rr.Radius.ui_points(0.0),
                show_labels=True,
            ),
            static=True,
        )
    if notes:
        first = len(names) + 0.5
        at = [(W + (CHAR_PX * len(t) / 2 + 10) * unit, (LINE_PX + 6) * (first + i) * unit) for i, t in enumerate(notes)]
        rec.log(
            f"{path}/legend_notes",
            rr.Points2D(
                np.array(at, np.float32),
                labels=notes,
                colors=[AXIS_COLOR],
                radii=rr.Radius.ui_points(0.0),
                show_labels=True,
            ),
            static=True,
        )


def slug(name: str) -> str:
    """An entity path part for a series name (letters, digits and underscores)."""
    out = "".join(c if c.isalnum() else "_" for c in name).strip("_")
    while "__" in out:
        out = out.replace("__", "_")
    return out or "series"
