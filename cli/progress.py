"""Progress on stderr: "building kernels" until the first row, then a bar on a terminal, or without one
a line every 10% with the rate and the time left."""

from __future__ import annotations

import contextlib
import sys

import typer

from .app import fail, interrupted


def run_with_progress(run, total: int, quiet: bool, on_abort=None, label: str = "simulating"):
    """run(progress) under a progress bar: a GranwarpError is one line and exit 2, an interrupt exit 130,
    and in both cases on_abort() first (a recording's temporary file) and nothing written."""
    from granwarp.core.errors import GranwarpError

    bar = None if quiet else ProgressBar(total, label)
    try:
        with bar or contextlib.nullcontext():
            return run(bar.update if bar else None)
    except (GranwarpError, KeyboardInterrupt) as e:
        if on_abort:
            on_abort()
        if isinstance(e, GranwarpError):
            fail(str(e))
        interrupted()


class ProgressBar:
    """Progress on stderr in pile-rows; rich draws a bar on a terminal, plain lines otherwise (every
    10%, with the rate and the time left). Until the first row is solved the kernels are being built
    (or loaded from Warp's cache), and it says so rather than showing 0% for that time."""

    def __init__(self, total: int, label: str = "simulating"):
        import time

        self.total = total
        self.label = label
        self._clock = time.perf_counter
        self._start = None  # (time, done) of the first update: the rate leaves the build out
        self._last = -1
        self._rich = None
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self._rich = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self._task = self._rich.add_task("building kernels", total=total)
            self._rich.start()
        else:
            typer.echo("building kernels (or loading them from the cache) ...", err=True)

    def update(self, done: int, total: int) -> None:
        now = self._clock()
        if self._start is None:
            self._start = (now, done)
            if self._rich is not None:
                self._rich.update(self._task, description=self.label)
        if self._rich is not None:
            self._rich.update(self._task, completed=done)
            return
        pct = int(100 * done / max(total, 1)) // 10 * 10
        if pct == self._last:
            return
        self._last = pct
        t0, d0 = self._start
        rate = (done - d0) / (now - t0) if now > t0 and done > d0 else None
        if rate is None or done >= total:
            typer.echo(f"{self.label}: {pct}% ({done:,} of {total:,} pile-rows)", err=True)
            return
        left = (total - done) / rate
        typer.echo(
            f"{self.label}: {pct}% ({done:,} of {total:,} pile-rows, {rate:,.0f} pile-rows/s, {_duration(left)} left)",
            err=True,
        )

    def close(self) -> None:
        if self._rich is not None:
            self._rich.stop()
            self._rich = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
