"""`granwarp analyse`: a summary's stored networks analysed again with other observable keys, without
simulating (granwarp.workflows.analyse), and their per-site VTU dump."""

from __future__ import annotations

import shlex
from pathlib import Path

import typer

from .app import BACKEND_OPTION, DEPTHS_OPTION, app, fail, parse_depths, written
from .progress import run_with_progress


def parse_settings(settings: list[str]) -> dict:
    """--set KEY=VALUE (an [observables] key, VALUE in TOML: true, 3.5, [10, 20]) as key -> value."""
    import tomllib

    out = {}
    for item in settings:
        key, eq, value = item.partition("=")
        key = key.strip().removeprefix("observables.")
        if not eq or not key:
            fail(f"--set: must be KEY=VALUE with KEY an [observables] key (such as window=10), got {item!r}")
        try:
            out[key] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            fail(f'--set {key}: the value must be a TOML value (true, 3.5, 10, [10, 20], "text"), got {value!r}')
    return out


def _command_line(result: Path, settings: list[str], named: dict) -> str:
    """The analysis as a command line, for its summary's provenance (a list of depths comma separated)."""
    words = ["granwarp", "analyse", str(result)] + [w for item in settings for w in ("--set", item)]
    for option, value in named.items():
        if value is not None:
            words += [option, ",".join(map(str, value)) if isinstance(value, list) else str(value)]
    return shlex.join(words)


@app.command()
def analyse(
    result: Path = typer.Argument(..., help="a summary of `granwarp simulate` that stores networks"),
    out: Path | None = typer.Option(None, "--out", help="the new summary (default: <RESULT stem>-analysed.h5)"),
    chain_factor: float | None = typer.Option(
        None, "--chain-factor", help="force chains: bonds above this many times their row's mean force"
    ),
    window: int | None = typer.Option(None, "--window", help="sites per stress window"),
    depths: str | None = DEPTHS_OPTION,
    tail_from: float | None = typer.Option(None, "--tail-from", help="where the P(f) tail fit starts, in f"),
    settings: list[str] = typer.Option(
        [], "--set", help="any [observables] key as KEY=VALUE (TOML value), such as stress=true; repeatable"
    ),
    backend: str | None = BACKEND_OPTION,
    vtu: Path | None = typer.Option(
        None, "--vtu", help="also write one stored pile's network as a VTU file (ParaView, OVITO; needs meshio)"
    ),
    pile: int | None = typer.Option(None, "--pile", help="the pile --vtu dumps (default: the first stored)"),
    overwrite: bool = typer.Option(
        False, "--overwrite", metavar="", help="replace --out (and --vtu) where a file is there, the input included"
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", metavar="", help="no progress bar"),
) -> None:
    """Recompute a summary's observables from its stored networks (observables.network_piles) with
    other keys (chain factor, stress window, depths, ...), without simulating; with --vtu, dump a pile."""
    from granwarp.core.errors import GranwarpError
    from granwarp.engine.replay import replay
    from granwarp.workflows import analyse as an

    options = parse_settings(settings)
    given = {"chain_factor": chain_factor, "window": window, "depths": parse_depths(depths), "tail_from": tail_from}
    options.update({k: v for k, v in given.items() if v is not None})
    if vtu is None and pile is not None:
        fail("--pile: chooses the pile that --vtu dumps; give --vtu FILE as well")
    try:
        stored = an.read_networks(result)
        scene = an.analysed_scene(stored.scene, len(stored.networks), options, backend)
        if pile is not None and pile not in stored.networks:
            fail(f"--pile: {pile} is not a stored pile of {result} (stored: 0 .. {len(stored.networks) - 1})")
        for t in [out or an.default_target(result)] + ([vtu] if vtu else []):
            from granwarp.workflows.outputs import output_target

            output_target(t, overwrite, expected=None, out_is_file=True)
    except GranwarpError as e:
        fail(str(e))
    res = run_with_progress(
        lambda progress: replay(scene, stored.networks, progress=progress),
        len(stored.networks) * scene.rows,
        quiet,
        label="analysing",
    )
    named = {"--out": out, "--backend": backend, "--vtu": vtu, "--pile": pile}
    named.update({"--" + k.replace("_", "-"): v for k, v in given.items()})
    command_line = _command_line(result, settings, named)
    target = out or an.default_target(result)
    paths = [target] + ([vtu] if vtu else [])
    with written(*paths):
        an.save_analysis(res, result, target, vtu=vtu, pile=pile, overwrite=overwrite, command_line=command_line)
        typer.echo(
            f"analysed {len(stored.networks)} stored piles of {result} ({res.sites:,} sites, "
            f"{res.wall_time:.2f} s, no solve)"
        )
        for p in paths:
            typer.echo(f"  wrote {p}")
