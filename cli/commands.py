"""The other commands: scenes, compare, response, study accuracy, bench and report."""

from __future__ import annotations

import contextlib
import os
import shlex
import sys
from pathlib import Path

import numpy as np
import typer

from .app import (
    BACKEND_OPTION,
    DEPTHS_OPTION,
    FORMAT_OPTION,
    OUT_OPTION,
    OVERWRITE_HELP,
    ROWS_OPTION,
    RUNS_OPTION,
    SEED_OPTION,
    app,
    check_format_or_fail,
    fail,
    load_or_fail,
    parse_depths,
    written,
)
from .progress import run_with_progress
from .simulate import print_summary


@app.command()
def scenes(show: str | None = typer.Option(None, "--show", help="print one built-in scene's TOML")) -> None:
    """List the built-in scenes (or print one with --show NAME)."""
    from granwarp import builtin_scene_names, load_scene
    from granwarp.core.errors import SceneError

    if show:
        try:
            typer.echo(load_scene(show).text, nl=False)
        except SceneError as e:
            fail(str(e))
        return
    from granwarp.scene import DEFAULT_SCENE

    for name in builtin_scene_names():
        s = load_scene(name)
        mark = " (default)" if name == DEFAULT_SCENE else ""
        typer.echo(f"{name}{mark}: {s.description}")


@app.command()
def compare(
    scene: str | None = typer.Argument(None, help="a scene file or built-in name (default: compare-quick)"),
    out: Path | None = OUT_OPTION,
    runs: int | None = RUNS_OPTION,
    rows: int | None = ROWS_OPTION,
    seed: int | None = SEED_OPTION,
    backend: str | None = BACKEND_OPTION,
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help=OVERWRITE_HELP.format("<scene>-compare.h5")),
    quiet: bool = typer.Option(False, "--quiet", "-q", metavar="", help="no progress"),
    fmt: str = FORMAT_OPTION,
) -> None:
    """Run the vector and q models on the same lattice, add the FPA wedge and closure fits (piles), and
    write <out>/<scene>-compare.h5 with its figures (compare_stress, compare_mc, compare_pf)."""
    from granwarp.workflows.compare import compare as run_compare
    from granwarp.workflows.compare import comparison_scenes
    from granwarp.workflows.outputs import locked, no_traces_on_failure, output_target, save_summary
    from granwarp.workflows.report import compare_report

    check_format_or_fail(fmt)
    s = load_or_fail(
        scene or "compare-quick",
        runs=runs,
        rows=rows,
        seed=seed,
        backend=backend,
        output_dir=str(out) if out is not None else None,
    )
    target = output_target(Path(s.output_dir) / f"{s.name}-compare.h5", overwrite, {"": comparison_scenes(s)[0]})
    with no_traces_on_failure(target.parent, [target]), locked(target):
        if not quiet:
            typer.echo(f"comparing on {s.runs} piles x {s.rows} rows: vector model, then q-model", err=True)
        vec, q, extra, coords, attrs = run_compare(s)
        save_summary(
            target,
            vec,
            shlex.join(["granwarp", "compare", *sys.argv[2:]]),
            extra=extra,
            extra_coords=coords,
            extra_attrs=attrs,
        )
        with written(target, rest=_not_drawn(target, "its figures are")):
            print_summary(vec, target)
            _compare_summary(s, vec, q, extra)
            _figures(target, lambda: compare_report(target, fmt=fmt)[0])


def _remove_new(folder: Path, had: set | None) -> int:
    """The files a command drew into `folder` (those not in `had`), and the folder if it made it;
    returns how many files it removed."""
    removed = 0
    if folder.is_dir():
        for p in set(folder.iterdir()) - (had or set()):
            if p.is_file() and not p.is_symlink():
                with contextlib.suppress(OSError):
                    p.unlink()
                    removed += 1
        if had is None:
            with contextlib.suppress(OSError):
                folder.rmdir()
    return removed


def _not_drawn(target: Path, what: str) -> str:
    return f", {what} not (`granwarp report {target}` draws the figures)"


def _figures(target: Path, draw, figure: str = "figures") -> None:
    """A command's figures, drawn by draw() into <target stem>-report beside its file: a line for each,
    or one line where they cannot be drawn; an interrupt leaves no part of the set (what it drew in a
    folder it made is removed with the folder)."""
    from granwarp.core.errors import GranwarpError
    from granwarp.core.plotting import figure_dir, figure_folder

    folder = figure_folder(target)
    if os.path.lexists(folder):
        try:
            figure_dir(folder)
        except GranwarpError as e:
            fail(f"{e}; {target} is written, its {figure} not")
    had = set(folder.iterdir()) if folder.is_dir() else None
    try:
        drawn = draw()
    except GranwarpError as e:
        typer.echo(f"  {figure} skipped: {e}")
        return
    except (KeyboardInterrupt, OSError) as e:
        _remove_new(folder, had)
        if isinstance(e, OSError):  # a full disk, a folder taken away: the file stays, and says so
            from granwarp.workflows.outputs import write_error

            why = str(write_error(folder, e)).split(": ", 1)[1]
            fail(
                f"cannot write the {figure} in {folder}: {why}; {target} is written, its {figure} "
                f"{'are' if figure.endswith('s') else 'is'} not (`granwarp report {target}` draws them)"
            )
        raise
    for p in drawn:
        typer.echo(f"  wrote {p}")


def _compare_summary(s, vec, q, extra) -> None:
    """The q-model's and the closures' lines below the vector model's summary."""
    from granwarp.observables import mean_field_tail_slope

    v = {k: float(np.asarray(e.data)) for k, e in extra.items() if np.ndim(e.data) == 0}
    qv = q.variables()
    typer.echo(
        f"  q-model: tail slope {float(qv['tail_slope'].data[-1]):.3f} (its mean field 4f e^(-2f): "
        f"{mean_field_tail_slope(s.option('tail_from')):.2f}), "
        f"P(V = W) = {float(qv['arching_weight'].data[-1]):.4f}, "
        f"adjacent correlation {float(qv['adjacent_correlation'].data[-1]):+.3f}"
    )
    if "bcc_c0_squared" in v:
        typer.echo(
            f"  FPA at phi = alpha = {vec.alpha_deg:.2f} deg; BCC fit c0^2 = {v['bcc_c0_squared']:.3f} "
            f"(rms misfit {100 * v['bcc_rms_residual']:.1f}%, chi2/dof {v['bcc_chi2_per_dof']:.1f}); "
            f"OSL fit k1 = {v['osl_k1']:.3f}, k2 = {v['osl_k2']:.3f} (rms misfit {100 * v['osl_rms_residual']:.1f}%, "
            f"chi2/dof {v['osl_chi2_per_dof']:.1f})"
        )


@app.command()
def response(
    scene: str | None = typer.Argument(
        None, help="a scene file or built-in name with a \\[response] section (default: response-vector)"
    ),
    out: Path | None = OUT_OPTION,
    runs: int | None = RUNS_OPTION,
    rows: int | None = ROWS_OPTION,
    seed: int | None = SEED_OPTION,
    depths: str | None = DEPTHS_OPTION,
    backend: str | None = BACKEND_OPTION,
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help=OVERWRITE_HELP.format("<scene>-response.h5")),
    quiet: bool = typer.Option(False, "--quiet", "-q", metavar="", help="no progress bar"),
    fmt: str = FORMAT_OPTION,
    record: bool = typer.Option(
        False,
        "--record",
        metavar="",
        help="also write <out>/<scene>-response.rrd: pile 0 with the force marked and its response dV drawn row by row",
    ),
) -> None:
    """The response to an extra force on one site: every pile solved with and without it (the same random
    field); write <out>/<scene>-response.h5 and its figure <out>/<scene>-response-report/response.png (or
    .pdf, .svg), and with --record the rerun recording <out>/<scene>-response.rrd."""
    from granwarp.workflows.outputs import (
        OutputError,
        locked,
        no_traces_on_failure,
        output_target,
        write_error,
        write_then_commit,
    )
    from granwarp.workflows.response import (
        DEFAULT_RESPONSE_SCENE,
        record_response,
        simulate_response,
        write_response,
    )

    check_format_or_fail(fmt)
    s = load_or_fail(
        scene or DEFAULT_RESPONSE_SCENE,
        runs=runs,
        rows=rows,
        seed=seed,
        depths=parse_depths(depths),
        backend=backend,
        output_dir=str(out) if out is not None else None,
    )
    forces = s.option("response.forces")
    if not forces:
        fail(
            f"scene {s.name!r} has no [response] section (response.forces, angle_deg, depth, x; "
            f"see `granwarp scenes --show {DEFAULT_RESPONSE_SCENE}`)"
        )
    target = output_target(Path(s.output_dir) / f"{s.name}-response.h5", overwrite, {"": s})
    rrd = target.with_suffix(".rrd")
    if record and rrd.is_dir():
        raise OutputError(f"out: {rrd} is a folder, not a file path")
    with no_traces_on_failure(target.parent, [target, rrd]), locked(target):
        if not quiet:
            typer.echo(
                f"response: {s.runs} piles x {s.rows} rows, each solved {len(forces) + 1} times (dF = 0, "
                f"{', '.join(f'{f:g}' for f in forces)})",
                err=True,
            )
        res = run_with_progress(lambda progress: simulate_response(s, progress=progress), s.runs * s.rows, quiet)
        line = shlex.join(["granwarp", "response", *sys.argv[2:]])
        write_then_commit(target, lambda tmp: write_response(tmp, res, command_line=line))
        with written(
            target,
            rest=_not_drawn(target, "its figure is")
            if not record
            else f", its figure or {rrd} not (`granwarp report {target}` draws the figure)",
        ):
            _response_summary(s, res, target, fmt)
            if record:
                try:
                    record_response(rrd, res)
                except (OSError, RuntimeError) as e:
                    raise write_error(rrd, e) from None
                typer.echo(f"  wrote {rrd} ({s.geometry} 0 with dF = {min(forces):g} W and its response)")


def _response_summary(s, res, target: Path, fmt: str) -> None:
    """Per force: the response's power laws and its profile at the deepest depth; then the figure."""
    from granwarp.workflows.response import resolution_lines, response_figure

    v = res.variables()
    typer.echo(
        f"wrote {target} ({res.n_piles} piles, {res.wall_time:.2f} s, {res.sites / max(res.wall_time, 1e-9) / 1e6:.1f} M sites/s)"
    )
    for j, F in enumerate(s.option("response.forces")):
        a, a_se = float(v["response_width_exponent"].data[j]), float(v["response_width_exponent_se"].data[j])
        sep = v["response_peak_separation"].data[j, -1]
        hd, hw = (float(v[f"response_{q}_exponent"].data[j]) for q in ("half_distance", "peak_height"))
        hd_se, hw_se = (float(v[f"response_{q}_exponent_se"].data[j]) for q in ("half_distance", "peak_height"))
        ew = float(v["response_edge_weight"].data[j, -1])
        typer.echo(
            f"  dF = {F:g}: width ~ t^{a:.3f} +- {a_se:.3f}, halves' distance ~ t^{hd:.3f} +- {hd_se:.3f}, "
            f"peak height ~ t^{hw:.3f} +- {hw_se:.3f} (t = depth below the force); outer band carries {ew:.3f} of dF"
        )
        typer.echo(
            f"    at depth {s.measured_depths[-1]}: width "
            f"{float(v['response_width'].data[j, -1]):.3g}, peaks {float(sep):.3g} apart, "
            f"{100 * float(v['response_changed_fraction'].data[j, -1]):.0f}% of piles changed rolling, "
            f"nonlinearity {float(v['response_nonlinearity'].data[j, -1]):.2g}"
        )
        x0, d0 = s.option("response.x"), s.option("response.depth")
        forces = s.option("response.forces")
        for line in resolution_lines(v, s.measured_depths, forces, j, res.n_piles, x0, d0):
            typer.echo(line)
    typer.echo(f"  row totals = applied force to {float(v['response_balance_max'].data):.1e} of dF")
    from granwarp.core.plotting import figure_folder

    _figures(target, lambda: [response_figure(target, figure_folder(target) / "response.png", fmt)], "figure")


study_app = typer.Typer(help="Studies of what accuracy costs.", no_args_is_help=True)


app.add_typer(study_app, name="study")


@study_app.command("accuracy")
def study_accuracy(
    scene: str | None = typer.Argument(None, help="a scene file or built-in name (default: study-quick)"),
    out: Path | None = OUT_OPTION,
    sizes: str = typer.Option("8,16,32,64", "--sizes", help="ensemble sizes, comma separated"),
    tolerances: str = typer.Option("1e-12,1e-9,1e-6,1e-3", "--tolerances", help="fixpoint tolerances"),
    rows: int | None = ROWS_OPTION,
    seed: int | None = SEED_OPTION,
    backend: str | None = BACKEND_OPTION,
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help=OVERWRITE_HELP.format("<scene>-accuracy.h5")),
    quiet: bool = typer.Option(False, "--quiet", "-q", metavar="", help="no progress lines"),
    fmt: str = FORMAT_OPTION,
) -> None:
    """Error against time for ensemble size, precision, fixpoint tolerance and depth; HDF5, figure, table.
    The ensemble sizes (--sizes) take the place of --runs."""
    from granwarp.core.plotting import figure_folder
    from granwarp.workflows.outputs import locked, no_traces_on_failure, output_target
    from granwarp.workflows.study import accuracy_study, study_figure, study_table, write_study

    check_format_or_fail(fmt)
    try:
        sz = [int(v) for v in sizes.split(",")]
    except ValueError:
        fail(f"--sizes: must be integers separated by commas, got {sizes!r}")
    try:
        tl = [float(v) for v in tolerances.split(",")]
    except ValueError:
        fail(f"--tolerances: must be numbers separated by commas, got {tolerances!r}")
    if any(n < 2 for n in sz):
        fail(f"--sizes: every size must be >= 2, got {sizes!r}")
    if any(not (0 < t < 1) for t in tl):
        fail(f"--tolerances: every tolerance must be between 0 and 1, got {tolerances!r}")
    s = load_or_fail(
        scene or "study-quick", rows=rows, seed=seed, backend=backend, output_dir=str(out) if out is not None else None
    )
    target = output_target(Path(s.output_dir) / f"{s.name}-accuracy.h5", overwrite, {"": s})
    with no_traces_on_failure(target.parent, [target]), locked(target):
        st = accuracy_study(s, sz, tl, log=(lambda m: None) if quiet else (lambda m: typer.echo(m, err=True)))
        write_study(st, s.output_dir, fmt, figure=False)
        with written(target, rest=_not_drawn(target, "its figure is")):
            typer.echo(study_table(st))
            typer.echo(f"wrote {target}")
            _figures(target, lambda: [study_figure(st, figure_folder(target) / "accuracy.png", fmt)], "figure")


@app.command()
def bench(
    workload: list[str] = typer.Option(
        ["400x64", "2000x16"],
        "--workload",
        "-w",
        help="400x64, 2000x16 or 8000x2000 (rows x piles); repeat for several",
    ),
    precision: list[str] = typer.Option(
        ["float64", "float32"],
        "--precision",
        metavar="[float64|float32]",
        help="float64 and/or float32 (repeat the option for both)",
    ),
    backend: str = typer.Option("cpu", "--backend", metavar="[cpu|cuda]", help="cpu or cuda"),
    repeats: int = typer.Option(3, "--repeats", help="timed repeats per case (the median is reported)"),
    peers: bool = typer.Option(True, "--peers/--no-peers", metavar="", help="also time the NumPy and Numba peers"),
    peer: list[str] | None = typer.Option(
        None,
        "--peer",
        metavar="[numba|numba-gw|numpy]",
        help="which peers: numba (the plain site-by-site iteration of the model's specification), numba-gw "
        "(granwarp's algorithm in Numba), numpy (default: all three, "
        "the Numba ones where Numba is installed)",
    ),
    out: Path | None = typer.Option(None, "--out", help="also write the table to this file"),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="", help="replace the --out file if it exists"),
) -> None:
    """Sites per second on fixed workloads, granwarp against NumPy and Numba peers on the same work."""
    from granwarp.core.errors import GranwarpError
    from granwarp.workflows import bench as b
    from granwarp.workflows.outputs import locked, output_target
    from granwarp.workflows.simulate import device_for

    if repeats < 1:
        fail(f"--repeats: must be >= 1, got {repeats}")
    bad = [p for p in precision if p not in ("float64", "float32")]
    if bad:
        fail(f"--precision: must be float64 or float32, got {bad[0]!r}")
    if backend not in ("cpu", "cuda"):
        fail(f"--backend: must be cpu or cuda, got {backend!r}")
    if out is not None and (out.is_dir() or (out.exists() and not out.is_file())):
        fail(f"--out: {out} is a folder (or not a plain file); give a file for the table")
    bad_peer = [p for p in peer or () if p not in ("numba", "numba-gw", "numpy")]
    if bad_peer:
        fail(f"--peer: must be numba, numba-gw or numpy, got {bad_peer[0]!r}")
    if peers and any(p.startswith("numba") for p in peer or ()) and _numba_missing():
        fail(
            "--peer numba: Numba is not installed here; install it with pip install 'granwarp[bench]', "
            "or leave the Numba peers out (--peer numpy, or --no-peers)"
        )
    if out is not None:
        output_target(out, overwrite, expected=None, out_is_file=True)
    with locked(out) if out is not None else contextlib.nullcontext():
        try:
            device = device_for(backend)
            timings = b.run(
                tuple(workload),
                tuple(precision),
                repeats,
                peers,
                backend,
                log=lambda m: typer.echo(m, err=True),
                peer_names=tuple(peer or ("numba", "numba-gw", "numpy")),
            )
        except GranwarpError as e:
            fail(str(e))
        import warp as wp

        text = b.table(timings, f"{device} ({wp.get_device(device).name})")
        typer.echo(text)
        if out is not None:
            from granwarp.workflows.outputs import write_then_commit

            write_then_commit(out, lambda tmp: tmp.write_text(text + "\n"))


def _numba_missing() -> bool:
    import importlib.util

    return importlib.util.find_spec("numba") is None


@app.command()
def report(
    result: Path = typer.Argument(
        ..., help="an HDF5 file granwarp wrote: simulate's summary, a sweep, response, study or compare"
    ),
    out: Path | None = typer.Option(
        None, "--out", help="folder for the figures (default: <RESULT stem>-report beside it)"
    ),
    overwrite: bool = typer.Option(
        False,
        "--overwrite",
        metavar="",
        help="with --out: replace the figures "
        "already in that folder (those in <RESULT stem>-report, the result's own, are "
        "always drawn again)",
    ),
    fmt: str = FORMAT_OPTION,
) -> None:
    """Draw the figures (PNG, PDF or SVG) of any file granwarp writes: a summary's (the pile (Fig. 2), floor
    forces, stress, P(f), MC ratio), each sub-run's of a sweep, a response's, a study's or a comparison's."""
    from granwarp.core.errors import GranwarpError
    from granwarp.workflows.report import report as draw

    check_format_or_fail(fmt)
    if out is not None and out.exists() and not out.is_dir():
        fail(f"--out: {out} is a file; give a folder for the figures")
    # the folder beside the file (<stem>-report, where the command that wrote it drew its figures) is
    # the file's own: its figures are drawn again from the same file; another folder's are kept
    folder = out if out is not None else result.with_name(result.stem + "-report")
    old = sorted(p.name for p in folder.glob(f"*.{fmt}")) if folder.is_dir() and out is not None else []
    if old and not overwrite:
        fail(
            f"--out: {folder} already holds figures ({', '.join(old[:3])}{', ...' if len(old) > 3 else ''}); "
            f"pass --overwrite to replace them, or --out DIR to draw elsewhere"
        )
    had = set(folder.iterdir()) if folder.is_dir() else None
    try:
        written, skipped = draw(result, out, fmt)
    except GranwarpError as e:
        fail(str(e))
    except OSError as e:  # a full disk, a read-only folder: none of the figures it added is left
        removed = _remove_new(folder, had)
        fail(
            f"--out: cannot write the figures in {folder} ({e.strerror or e}); give a folder that can be "
            f"written{' (the figures this run added are removed)' if removed else ''}"
        )
    for p in written:
        typer.echo(f"wrote {p}")
    if skipped:
        typer.echo(f"skipped (the summary lacks their data): {', '.join(skipped)}")
    from granwarp.io.summary import recording_mismatch

    mismatch = recording_mismatch(result)
    if mismatch:
        typer.echo(f"warning: {mismatch}", err=True)
