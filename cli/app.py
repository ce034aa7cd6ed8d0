"""The Typer app every command registers on, and what every command shares: one-line failure, the
--version and --format options, loading a scene."""

from __future__ import annotations

import contextlib

import typer
from typer.core import TyperGroup

from granwarp.core.errors import GranwarpError

from . import signals


class _Commands(TyperGroup):
    """Every command run so that what it does not handle itself still ends in one line: a GranwarpError
    (bad input, an output that cannot be written) or an OSError with exit 2, an interrupt (Ctrl-C, SIGTERM) with 130
    and the line of what was written (workflows.outputs.Interrupted says; otherwise nothing was, every
    file being written under a temporary name and renamed)."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except GranwarpError as e:
            fail(str(e))
        except OSError as e:  # one no check foresaw: a disk that filled up, a file taken away
            fail(f"{e.filename}: {e.strerror}" if e.filename and e.strerror else str(e))
        except KeyboardInterrupt as e:
            interrupted(getattr(e, "message", None) or signals.written_message())


app = typer.Typer(
    cls=_Commands,
    add_completion=False,
    no_args_is_help=True,
    help="granwarp: Narayan's vector lattice model of granular piles, on NVIDIA Warp.",
)


OVERWRITE_HELP = "replace <out>/{} even when it holds another run's result (or is another program's file)"


def fail(message: str) -> None:
    """One line on stderr and exit 2; an output's error (workflows.outputs: "out: ...") names the option."""
    if message.startswith("out: "):
        message = "--" + message
    typer.echo(f"error: {cut(message)}", err=True)
    raise typer.Exit(2)


WORD_CHARS = 200  # a value echoed in a message is cut past this many characters
LINE_CHARS = 2000  # and a message past this many


def cut(message: str) -> str:
    """`message` on one line with every word (a value it echoes: a name, a path) of more than WORD_CHARS
    characters cut to that many and "...", and the whole cut to LINE_CHARS: a bad value of megabytes
    gives a line that still names the key and what is allowed."""
    words = [w if len(w) <= WORD_CHARS else w[:WORD_CHARS] + "..." for w in message.replace("\n", " ").split(" ")]
    line = " ".join(words)
    if len(line) > LINE_CHARS:
        line = line[: LINE_CHARS // 2] + " ... " + line[-LINE_CHARS // 4 :]
    return line


@contextlib.contextmanager
def written(*paths, rest: str = ""):
    """Where a command's files are written and it goes on (its summary lines, figures): an interrupt
    says that they are written, and `rest`, what is not; one once the block is done (the lock's release,
    the run's end), that the run had ended. The block may hold the write itself where that raises
    Interrupted, with its own message, for every interrupt before its files are written."""
    from granwarp.workflows.outputs import Interrupted

    try:
        yield
        signals.written()  # from here to the end of the run, an interrupt says the files are written
    except Interrupted:
        raise
    except KeyboardInterrupt:
        names = " and ".join(str(p) for p in paths)
        raise Interrupted(f"interrupted: {names} {'are' if len(paths) > 1 else 'is'} written{rest}") from None


def interrupted(message: str | None = None) -> None:
    """The line of an interrupted run (default: nothing was written) and exit 130."""
    from granwarp.workflows.outputs import NOTHING_WRITTEN

    typer.echo(message or NOTHING_WRITTEN, err=True)
    signals.said()
    raise typer.Exit(130)


def _print_version(value: bool) -> None:
    if value:
        from granwarp.core.version import __version__

        typer.echo(f"granwarp {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", metavar="", callback=_print_version, is_eager=True, help="print granwarp's version and exit"
    ),
) -> None:
    pass


# the options several commands share, each declared once
OUT_OPTION = typer.Option(None, "--out", help="output folder (default: the scene's output.dir)")
RUNS_OPTION = typer.Option(None, "--runs", help="number of piles")
ROWS_OPTION = typer.Option(None, "--rows", help="rows per pile")
SEED_OPTION = typer.Option(None, "--seed", help="seed of the random field")
DEPTHS_OPTION = typer.Option(
    None,
    "--depths",
    help="rows where the measured observables measure, counted 1 .. rows "
    "from the top, comma separated (default: the scene's observables.depths; with --rows, "
    "those within the new rows, the bottom row for those below it)",
)
BACKEND_OPTION = typer.Option(None, "--backend", metavar="[cpu|cuda]", help="cpu or cuda")
FORMAT_OPTION = typer.Option("png", "--format", metavar="[png|pdf|svg]", help="file format of the figures")


def check_format_or_fail(fmt: str) -> str:
    """--format checked before any work, so a run never ends on a figure it cannot write."""
    from granwarp.core.errors import GranwarpError
    from granwarp.core.plotting import check_format

    try:
        return check_format(fmt)
    except GranwarpError as e:
        fail(str(e))


def parse_depths(depths: str | None) -> list[int] | None:
    """--depths 10,20,40 as a list (None: not given); the values are checked with the scene's."""
    if depths is None:
        return None
    try:
        return [int(v) for v in depths.split(",")]
    except ValueError:
        fail(f"--depths: must be integers (rows from the top, 1 .. rows) separated by commas, got {depths!r}")


def load_or_fail(scene: str | None, **overrides):
    """The scene with the options given on the command line; a --rows that moved the scene's depths
    says so on stderr."""
    import granwarp
    from granwarp.core.errors import GranwarpError

    try:
        base = granwarp.load_scene(scene)
        s = base.with_overrides(**overrides)
    except GranwarpError as e:
        fail(str(e))
    if base.depths and s.depths != base.depths and overrides.get("depths") is None:
        gone = [d for d in base.depths if d not in s.depths]
        typer.echo(
            f"--rows {s.rows}: observables.depths {', '.join(map(str, gone))} lie below the bottom row; "
            f"measuring at {', '.join(map(str, s.depths))} (choose with --depths)",
            err=True,
        )
    return s
