"""Plotting helpers every figure uses (matplotlib is optional: `pip install 'granwarp[plot]'`)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from .errors import GranwarpError
from .files import atomic_path
from .text import cut

PLOT_HINT = "granwarp report needs matplotlib: pip install 'granwarp[plot]' (or pip install matplotlib)"
FORMATS = ("png", "pdf", "svg")
# a lower error bar that reaches zero or below is cut at this fraction of its point on a log axis (and
# its end marked), so that it neither runs off the axis nor pulls the axis down to the bar's end
LOG_FLOOR = 0.1


def pyplot():
    try:
        import matplotlib
    except ImportError:
        raise GranwarpError(PLOT_HINT) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def check_format(fmt: str) -> str:
    """The figure format, or a GranwarpError naming the allowed ones."""
    if fmt not in FORMATS:
        raise GranwarpError(f"--format: must be {', '.join(FORMATS[:-1])} or {FORMATS[-1]}, got {fmt!r}")
    return fmt


def band(ax, x, y, se, label, color=None, **kw):
    line = ax.plot(x, y, label=label, color=color, **kw)[0]
    if se is not None and np.any(np.isfinite(se)):
        ax.fill_between(x, y - se, y + se, color=line.get_color(), alpha=0.25, lw=0)
    return line


def log_errorbar(ax, x, y, se, **kw):
    """ax.errorbar on a log y axis: a lower bar that would reach zero stops at LOG_FLOOR * y, its end
    marked with a caret (the point is consistent with zero there); points with y <= 0 or not finite are
    left out (a log axis cannot show them) and a standard error that is not finite draws no bar."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if se is None:
        return ax.errorbar(x, y, **kw)
    se = np.asarray(se, float)
    # a log axis has no place for y <= 0 (the mean of a few piles can be), nor a bar for an unknown error
    ok = np.isfinite(y) & (y > 0)
    x, y, se = x[ok], y[ok], np.where(np.isfinite(se[ok]) & (se[ok] > 0), se[ok], 0.0)
    cut = y - se <= 0
    lower = np.where(cut, (1 - LOG_FLOOR) * y, se)
    bars = ax.errorbar(x, y, yerr=np.vstack([lower, se]), **kw)
    if cut.any():
        ax.plot(x[cut], LOG_FLOOR * y[cut], ls="none", marker=7, ms=4, color=bars[0].get_color())
    return bars


def figure_folder(path) -> Path:
    """Where the figures of the file at `path` go by default: <stem>-report beside it, for every file."""
    path = Path(path)
    return path.with_name(path.stem + "-report")


def figure_dir(folder) -> Path:
    """`folder`, made where it is not; a GranwarpError naming it where something else is there (a
    symbolic link, which would lead the figures into another folder, a file, a FIFO)."""
    folder = Path(folder)
    if not os.path.lexists(folder):
        folder.mkdir(parents=True, exist_ok=True)
    mode = os.lstat(folder).st_mode
    if not stat.S_ISDIR(mode):
        what = "a symbolic link" if stat.S_ISLNK(mode) else "not a folder"
        raise GranwarpError(f"{folder}: {what}; granwarp draws figures only into a folder of its own")
    return folder


def save(fig, path: Path, fmt: str = "png") -> Path:
    """Write `fig` to `path` with its suffix replaced by the format's, atomically, into a real folder."""
    path = Path(path).with_suffix("." + check_format(fmt))
    figure_dir(path.parent)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=130, bbox_inches="tight")
    return path


def title(attrs) -> str:
    """A figure's title from a file's attributes, each cut (a file may hold a name of megabytes, which
    matplotlib would lay out for minutes)."""
    return f"{cut(attrs.get('scene_name', '?'))}: {cut(attrs.get('piles', '?'))} piles x {cut(attrs.get('rows', '?'))} rows"


def layer_width(attrs) -> int:
    """The period of a periodic layer's summary (0: a pile), from its attributes."""
    if attrs.get("geometry", "") == "layer" or 'geometry = "layer"' in str(attrs.get("scene_toml", "")):
        import tomllib

        return int(attrs.get("layer_width") or tomllib.loads(str(attrs["scene_toml"]))["layer"]["width"])
    return 0


def across(ax, attrs, half_width: float, lo: float = 0.0) -> str:
    """The x axis of a profile across the base: a pile's inner region +-half_width dotted; a periodic
    layer's one period from `lo`, without the pile's lines. Returns the words for the title."""
    W = layer_width(attrs)
    if W:
        ax.set_xlim(lo, lo + W)
        return f"periodic layer, {W} wide"
    for s in (-1, 1):
        ax.axvline(s * half_width, color="gray", ls=":", lw=0.8)
    return "dotted: inner region"
