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
Labels have a fixed size on screen (rerun 0.41 draws a point's label in a box centred under the point,
text_px wide and LABEL_PX high, see label_box); their offsets are laid out in pixels of the view the figure
opens in at the default window (the figure's `view`), converted to box units at the scale that view
shows the returned range at. A larger view spreads the labels apart, a smaller one overlaps them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BOX = (3.0, 1.0)  # the plot box's width and height (the views on the right are wide and low)
LINE_ORDER = 21.0  # series' draw order: over the frame (rerun's default for lines: 20)
BAND_ORDER = 15.0  # bands' draw order: under the frame and the lines
VIEW_PX = (636, 190)  # a figure's view at the default window (1600 x 1000, four figures stacked)
MIN_SCALE = 40.0  # pixels per box unit at the least, in a view too small for its labels
CHAR_PX, LINE_PX = 7.0, 14.0  # rerun's label font: an average character's width and a line's height
# rerun 0.41's label font (measured on its screenshots): narrow characters, digits and capitals, the rest
NARROW, NARROW_PX, WIDE_PX, OTHER_PX = set("fijlrt ()[]|.,:;'!-/"), 4.2, 11.0, 7.0
LABEL_PAD = (6.0, 1.0)  # a label's box: this wider than its text either side, its top this below its point
LABEL_PX = 23.0  # a label's box height
LEGEND_PX = 10.0  # the legend's left edge right of the box
GAP_PX = 5.0  # between labels that follow each other, and between a label and the view's edge
AXIS_COLOR = (128, 128, 128, 255)  # mid grey: reads on the light and on the dark theme
# Okabe and Ito's colour-blind safe set: neighbours (and any five of the first) at least 40 apart in CIE76
# on both themes; its orange, 33 from its vermillion, and its black (on dark) left out, its sky blue last
# (26 from its blue: the two meet only in a sixth series)
PALETTE = [(0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (240, 228, 66), (86, 180, 233)]


@dataclass
class Series:
    name: str  # its legend entry (with units where the figure's axis has several quantities)
    x: np.ndarray
    y: np.ndarray
    color: tuple
    band: np.ndarray | None = None  # the half-width of a band around y (an error), or none
    values: dict | None = None  # more values per point for the selection panel, by name


def text_px(text: str) -> float:
    """A label's text width on screen in pixels, estimated from its characters."""
    return sum(NARROW_PX if c in NARROW else WIDE_PX if c in "mwMW" else OTHER_PX for c in text)


def label_box(text: str, at, px: float) -> tuple[float, float, float, float]:
    """The box (x_min, x_max, y_min, y_max) rerun draws the label of a point at `at` in, in the view's
    units at `px` units per pixel (y down): centred under the point."""
    half = (text_px(text) / 2 + LABEL_PAD[0]) * px
    top = at[1] + LABEL_PAD[1] * px
    return (at[0] - half, at[0] + half, top, top + LABEL_PX * px)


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
    view: tuple[float, float] = VIEW_PX,
) -> tuple[float, float, float, float]:
    """Log the figure at `path` (static); returns the (x_min, x_max, y_min, y_max) its view opens on.
    notes: lines under the legend that say what is drawn (a band's meaning, an average); box: the plot
    box's width and height (a figure alone in a tall view gets a taller one); view: the pixels of its
    view at the default window, which the returned range fills."""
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

    xstep, ystep = xt[1] - xt[0], yt[1] - yt[0]
    xlabels = [tick_text(v, xstep, False) for v in xt]
    ylabels = [tick_text(v, ystep, log_y) for v in yt]
    # the x tick labels under their ticks, or under the lowest y tick label where the first one reaches
    # left of the axis into the y tick labels' column
    drop = 5 if text_px(xlabels[0]) / 2 + LABEL_PAD[0] <= 5 + GAP_PX else LABEL_PX / 2 + 1 - LABEL_PAD[1]
    left, right, top, bottom = _margins(ylabels, [s.name for s in series] + list(notes), drop)
    scale = max(min((view[0] - left - right) / W, (view[1] - top - bottom) / H), MIN_SCALE)
    unit = 1.0 / scale  # box units per pixel of the figure's view at the default window
    tick = 5 * unit
    strips = [np.array([[0, 0], [W, 0], [W, H], [0, H], [0, 0]], np.float32)]
    strips += [np.array([[X(v), H], [X(v), H + tick]], np.float32) for v in xt]
    strips += [np.array([[0, Y(v)], [-tick, Y(v)]], np.float32) for v in yt]
    if not log_y and y0 < 0 < y1:
        strips.append(np.array([[0, Y(0)], [W, Y(0)]], np.float32))
    rec.log(f"{path}/frame", rr.LineStrips2D(strips, colors=[AXIS_COLOR], radii=rr.Radius.ui_points(0.5)), static=True)
    # a point's label is centred under it: x labels under their ticks, y labels left of theirs, their
    # boxes' middles at the tick
    at = [(X(v), H + drop * unit) for v in xt]
    at += [
        (-tick - (GAP_PX + text_px(t) / 2 + LABEL_PAD[0]) * unit, Y(v) - (LABEL_PAD[1] + LABEL_PX / 2) * unit)
        for v, t in zip(yt, ylabels)
    ]
    _labels(rec, rr, f"{path}/ticks", at, xlabels + ylabels, [AXIS_COLOR])
    # the x title under the tick labels, the y title above the top y tick label from the view's left
    # edge (a long one is not cut there)
    titles = [
        (W / 2, H + (drop + LABEL_PAD[1] + LABEL_PX + GAP_PX) * unit),
        (
            (-left + GAP_PX + text_px(ylabel) / 2 + LABEL_PAD[0]) * unit,
            -(1.5 * LABEL_PX + GAP_PX + LABEL_PAD[1]) * unit,
        ),
    ]
    _labels(rec, rr, f"{path}/titles", titles, [xlabel, ylabel], [AXIS_COLOR])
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
    return (-left * unit, W + right * unit, -top * unit, H + bottom * unit)


def _margins(ylabels: list[str], legend: list[str], drop: float) -> tuple[float, float, float, float]:
    """The pixels of the view left, right, above and below the plot box: the y tick labels and the y
    title above them, the legend, the x tick labels (`drop` under the box) and the x title under them,
    GAP_PX apart and from the view's edges."""
    tick_labels = max(text_px(t) for t in ylabels) + 2 * LABEL_PAD[0]
    left = 5 + GAP_PX + tick_labels + GAP_PX
    right = LEGEND_PX + max([text_px(t) for t in legend] + [0]) + 2 * LABEL_PAD[0] + GAP_PX
    top = 1.5 * LABEL_PX + 2 * GAP_PX
    bottom = drop + 2 * (LABEL_PAD[1] + LABEL_PX) + 2 * GAP_PX
    return left, right, top, bottom


def _labels(rec, rr, path: str, at, labels: list[str], colors) -> None:
    rec.log(
        path,
        rr.Points2D(
            np.array(at, np.float32), labels=labels, colors=colors, radii=rr.Radius.ui_points(0.0), show_labels=True
        ),
        static=True,
    )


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
    no data. Each label's point is half its box right of the legend's left edge, so that the boxes line
    up on the left."""
    lines = [s.name for s in series] + notes
    step = LABEL_PX + 2 * LABEL_PAD[1] + 1  # one label under the other, boxes apart
    rows = list(range(len(series))) + [len(series) + 0.5 + i for i in range(len(notes))]
    at = [(W + (LEGEND_PX + text_px(t) / 2 + LABEL_PAD[0]) * unit, step * r * unit) for t, r in zip(lines, rows)]
    if series:
        colors = label_colors(np.array([s.color for s in series]))
        _labels(rec, rr, f"{path}/legend", at[: len(series)], lines[: len(series)], colors)
    if notes:
        _labels(rec, rr, f"{path}/legend_notes", at[len(series) :], notes, [AXIS_COLOR])


def slug(name: str) -> str:
    """An entity path part for a series name (letters, digits and underscores)."""
    out = "".join(c if c.isalnum() else "_" for c in name).strip("_")
    while "__" in out:
        out = out.replace("__", "_")
    return out or "series"
