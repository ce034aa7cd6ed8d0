"""`granwarp`: a thin Typer layer over the granwarp API (installed as the package granwarp.cli).

Bad input (scene files, options) is reported as one line on stderr with exit status 2, before
anything is written; nothing is left at the output path when a run fails or is interrupted. The
commands live in simulate.py, commands.py and info.py, what they share in app.py and progress.py; the
guarantees of their outputs in granwarp.workflows.outputs (the API's as well); signals.py makes Ctrl-C
and SIGTERM end a run the same way at any moment.

This module imports nothing heavy at its top: the signal handlers are in place before Typer, NumPy or
Warp are imported, so an interrupt during those imports ends the run as any other does.
"""

from __future__ import annotations

import sys

from . import signals

__all__ = ["main"]  # and `app`, the Typer app, made on first use (module __getattr__)


def __getattr__(name: str):
    if name == "app":
        return _app()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _app():
    from . import analyse, commands, info, simulate  # noqa: F401  (importing them registers their commands on the app)
    from .app import app

    return app


def main() -> None:
    """The `granwarp` command: a usage error is one line (not Click's box), and SIGTERM (a scheduler's
    stop, `kill`) unwinds as Ctrl-C does, so that no temporary file is left behind."""
    signals.install()
    code = None
    try:
        code = _run()
        if code == 0 and signals.received():  # an interrupt every layer dropped: still no success
            sys.stderr.write(AFTER_THE_END)
            code = 130
        elif code == 130 and signals.unsaid():
            sys.stderr.write((signals.written_message() or "interrupted: nothing written") + "\n")
        _release_locks()
        signals.closing(code)
    except KeyboardInterrupt:  # outside a command: the imports, Click's parsing, or once it returned
        if code in (None, 0):  # (a run that failed has said so already)
            written = code == 0 or signals.written_message()
            sys.stderr.write(AFTER_THE_END if written else "interrupted: nothing written\n")
            code = 130
        _release_locks()
        signals.closing(code)
    sys.exit(code)


def _release_locks() -> None:
    """The output locks an interrupt kept a command from releasing (one that came at the very call of
    its `with` block's exit), released before the run ends."""
    outputs = sys.modules.get("granwarp.workflows.outputs")
    if outputs is not None:
        outputs.release_held()


AFTER_THE_END = signals.AFTER_THE_END + "\n"


def _run() -> int:
    import typer

    try:
        from typer._click import (
            exceptions as cx,  # the Click that Typer vendors (0.2x on)
        )
    except ImportError:
        from click import exceptions as cx

    app = _app()
    try:
        code = app(standalone_mode=False)
    except cx.NoArgsIsHelpError as e:
        e.show()
        code = 2
    except cx.UsageError as e:
        where = e.ctx.command_path if e.ctx is not None else "granwarp"
        from .app import cut

        typer.echo(f"error: {cut(e.format_message())} (see `{where} --help`)", err=True)
        code = 2
    except typer.Abort:  # Click's word for an end of input outside a command
        typer.echo("interrupted: nothing written", err=True)
        signals.said()
        code = 130
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    main()
