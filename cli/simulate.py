"""`granwarp simulate`: the checks of its options, and its kinds of run (plain, --target-error,
--checkpoint, --ray or a sweep) with their outputs."""

from __future__ import annotations

import contextlib
import json
import shlex
from pathlib import Path

import typer

from granwarp.workflows.outputs import save_summary

from .app import (
    BACKEND_OPTION,
    DEPTHS_OPTION,
    OUT_OPTION,
    ROWS_OPTION,
    RUNS_OPTION,
    SEED_OPTION,
    app,
    fail,
    interrupted,
    load_or_fail,
    parse_depths,
    written,
)
from .progress import ProgressBar, run_with_progress


@app.command()
def simulate(
    scene: str | None = typer.Argument(None, help="a scene TOML file or a built-in scene name (default: pile-400)"),
    out: Path | None = OUT_OPTION,
    runs: int | None = RUNS_OPTION,
    rows: int | None = ROWS_OPTION,
    seed: int | None = SEED_OPTION,
    depths: str | None = DEPTHS_OPTION,
    backend: str | None = BACKEND_OPTION,
    precision: str | None = typer.Option(None, "--precision", metavar="[float64|float32]", help="float64 or float32"),
    record: bool | None = typer.Option(
        None,
        "--record/--no-record",
        metavar="",
        help="write the rerun recording <out>/<scene>.rrd (default: the scene's)",
    ),
    record_detail: bool = typer.Option(
        False,
        "--record-detail",
        metavar="",
        help="record grains, bonds, pushes and rolled grains too (implies --record; several MB a 400-row pile)",
    ),
    live: bool = typer.Option(False, "--live", metavar="", help="also stream the recording to a running rerun viewer"),
    viewer_url: str = typer.Option(
        "rerun+http://127.0.0.1:9876/proxy", "--viewer-url", help="the viewer's gRPC address for --live"
    ),
    target_error: float | None = typer.Option(
        None, "--target-error", help="run batches until this relative standard error"
    ),
    observable: str | None = typer.Option(
        None,
        "--observable",
        metavar="[lambda|sigma_yy|mc_outer|tail_slope|v_mean]",
        help="for --target-error: lambda (default), sigma_yy, mc_outer, tail_slope, v_mean",
    ),
    max_piles: int | None = typer.Option(
        None, "--max-piles", help="for --target-error: budget of piles (default 100000)"
    ),
    max_seconds: float | None = typer.Option(
        None, "--max-seconds", help="for --target-error: budget of seconds (default: none)"
    ),
    use_ray: bool = typer.Option(
        False, "--ray", metavar="", help="run the piles as shards on Ray (a local instance unless --ray-address)"
    ),
    ray_address: str | None = typer.Option(None, "--ray-address", help="a Ray cluster's address (implies --ray)"),
    shards: int | None = typer.Option(None, "--shards", help="with --ray: number of shards (default: one per batch)"),
    checkpoint: bool = typer.Option(
        False,
        "--checkpoint",
        metavar="",
        help="save every finished shard of piles under "
        "<out>/<scene>.shards/local/; the same command resumes after an interrupt, "
        "and with a larger --runs adds piles to the finished ones",
    ),
    shard_piles: int | None = typer.Option(
        None, "--shard-piles", min=1, help="with --checkpoint: piles per shard (default: a batch per worker)"
    ),
    overwrite: bool = typer.Option(
        False,
        "--overwrite",
        metavar="",
        help="replace <out>/<scene>.h5 (and .rrd) "
        "even when it holds the result of a different run (other options or scene "
        "file) or is another program's file",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", metavar="", help="no progress bar"),
) -> None:
    """Run a scene and write <out>/<scene>.h5 with its ensemble statistics (and <scene>.rrd when recorded)."""
    from granwarp.workflows.outputs import check_recording_target, locked, no_traces_on_failure, summary_target

    _check_target_options(target_error, observable=observable, max_piles=max_piles, max_seconds=max_seconds)
    command_line = _simulate_command_line(
        scene,
        {
            "--out": out,
            "--runs": runs,
            "--rows": rows,
            "--seed": seed,
            "--depths": depths,
            "--backend": backend,
            "--precision": precision,
        },
    )
    s = load_or_fail(
        scene,
        runs=runs,
        rows=rows,
        seed=seed,
        depths=parse_depths(depths),
        backend=backend,
        precision=precision,
        output_dir=str(out) if out is not None else None,
        recording=True if record_detail else record,
        recording_detail=True if record_detail else None,
    )
    use_ray = use_ray or bool(ray_address)
    no_recording = _check_simulate_options(
        s,
        live=live,
        viewer_url=viewer_url,
        use_ray=use_ray,
        shards=shards,
        checkpoint=checkpoint,
        shard_piles=shard_piles,
        target_error=target_error,
    )
    # a --target-error run decides its number of piles itself, and a checkpointed one adds piles: their
    # own earlier result may differ in runs
    target = summary_target(s, overwrite, same_runs=target_error is None and not checkpoint)
    check_recording_target(s, no_recording, overwrite, target)
    with no_traces_on_failure(Path(s.output_dir), [target, Path(s.output_dir) / f"{s.name}.rrd"]), locked(target):
        recorder = _open_recorder(s, no_recording, viewer_url if live else None)
        if use_ray or s.sweep:
            _distributed(s, use_ray, ray_address, shards, target, command_line)
        elif target_error is not None:
            _target_error_run(
                s,
                target_error,
                observable or "lambda",
                100_000 if max_piles is None else max_piles,
                float("inf") if max_seconds is None else max_seconds,
                quiet,
                target,
                command_line,
            )
        elif checkpoint:
            _checkpointed(s, shard_piles, quiet, target, command_line)
        else:
            _plain_run(s, recorder, quiet, target, command_line)


def _simulate_command_line(scene: str | None, given: dict) -> str:
    return shlex.join(
        [
            "granwarp",
            "simulate",
            *([scene] if scene else []),
            *[str(a) for k, v in given.items() if v is not None for a in (k, v)],
        ]
    )


def _check_target_options(target_error, **budget) -> None:
    """--observable, --max-piles and --max-seconds say how a --target-error run stops: alone they are
    refused, not ignored; with it, they and its value are checked here, first."""
    given = [k for k, v in budget.items() if v is not None]
    if given and target_error is None:
        name = "--" + given[0].replace("_", "-")
        fail(
            f"{name}: only with --target-error E (it says how a run to a target error stops; a plain run "
            f"solves --runs piles)"
        )
    if target_error is not None:  # the values, before the output is looked at or the recording noted
        from granwarp.core.errors import GranwarpError
        from granwarp.workflows.study import check_target_options

        try:
            check_target_options(
                target_error,
                budget.get("observable") or "lambda",
                100_000 if budget.get("max_piles") is None else budget["max_piles"],
                float("inf") if budget.get("max_seconds") is None else budget["max_seconds"],
            )
        except GranwarpError as e:
            fail(str(e))


def _check_simulate_options(
    s, *, live: bool, viewer_url: str, use_ray: bool, shards, checkpoint: bool, shard_piles, target_error
) -> str | None:
    """The options that do not go together, refused before anything is made; returns why this kind of run
    writes no recording (None: it may)."""
    from granwarp.core.errors import GranwarpError

    if live and not s.recording:
        fail("--live: this run writes no recording (add --record, or set [recording] enabled = true)")
    if shards is not None and not use_ray:
        fail(
            "--shards: only with --ray (shards are Ray tasks; for a checkpointed run in one process use "
            "--checkpoint --shard-piles N)"
        )
    if shard_piles is not None and not checkpoint:
        fail("--shard-piles: only with --checkpoint")
    if checkpoint and use_ray:
        fail("--checkpoint: not with --ray (a Ray run saves every finished shard itself; the same command resumes)")
    if checkpoint and s.sweep:
        fail("--checkpoint: not for a scene with a [sweep] (add --ray to checkpoint a sweep's sub-runs)")
    if target_error is not None and (use_ray or s.sweep or checkpoint):
        fail(
            "--target-error: not with "
            + ("--ray" if use_ray else "a [sweep]" if s.sweep else "--checkpoint")
            + " (it decides the number of piles batch by batch, in one process)"
        )
    no_recording = (
        "--ray runs and sweeps"
        if use_ray or s.sweep
        else "--target-error runs"
        if target_error is not None
        else "--checkpoint runs"
        if checkpoint
        else None
    )
    if live and no_recording:
        fail(f"--live: {no_recording} write no recording (run the scene alone to stream it)")
    if live:
        from granwarp.io.recording import viewer_address

        try:
            viewer_address(viewer_url)
        except GranwarpError as e:
            fail(str(e))
    return no_recording


def _open_recorder(s, no_recording: str | None, live_url: str | None):
    """The run's recorder, or None where the scene records nothing or this kind of run cannot."""
    if not s.recording:
        return None
    if no_recording:
        typer.echo(f"recording: not written for {no_recording} (run the scene alone to record it)", err=True)
        return None
    from granwarp.workflows.run import open_recorder

    recorder = open_recorder(s, live_url)
    for note in recorder.notes:
        typer.echo(note, err=True)
    return recorder


def _target_error_run(
    s,
    target_error: float,
    observable: str,
    max_piles: int,
    max_seconds: float,
    quiet: bool,
    target: Path,
    command_line: str,
) -> None:
    """Batches until the observable's relative standard error reaches target_error; exit 1 if a budget ran
    out first (the summary is written either way)."""
    from granwarp.core.errors import GranwarpError
    from granwarp.workflows.study import target_run

    try:
        tr = target_run(
            s,
            target_error,
            observable,
            max_piles=max_piles,
            max_seconds=max_seconds,
            progress=None if quiet else (lambda n, rel: typer.echo(f"{n} piles: relative error {rel:.3g}", err=True)),
        )
    except GranwarpError as e:
        fail(str(e))
    result = tr.result
    typer.echo(
        f"target: {tr.reason}; {observable} = {tr.value:.6g} +- {tr.stderr:.3g} "
        f"({result.n_piles} piles, {result.wall_time:.2f} s)"
    )
    if s.hdf5:
        save_summary(target, result, command_line)
    print_summary(result, target if s.hdf5 else None)
    if not tr.reached:
        raise typer.Exit(1)


def _plain_run(s, recorder, quiet: bool, target: Path, command_line: str) -> None:
    import granwarp
    from granwarp.workflows.outputs import commit_pair
    from granwarp.workflows.run import finish_recording

    result = run_with_progress(
        lambda progress: granwarp.simulate(s, progress=progress, recorder=recorder),
        s.runs * s.rows,
        quiet,
        on_abort=recorder.abort if recorder else None,
    )
    left_out = finish_recording(recorder, result, notes=lambda m: typer.echo(m, err=True)) if recorder else None
    paths = ([target] if s.hdf5 else []) + ([recorder.path] if recorder else [])
    with written(*paths) if paths else contextlib.nullcontext():
        commit_pair(s, result, recorder, target, command_line)  # (an interrupt in it: Interrupted)
        print_summary(result, target if s.hdf5 else None)
        if recorder:
            typer.echo(
                f"  wrote {recorder.path} (piles {', '.join(map(str, recorder.piles))}; "
                f"{recorder.seconds:.2f} s of the run went to recording)"
            )
            for line in left_out:
                typer.echo(f"  recording left out: {line}")


def _checkpointed(s, shard_piles, quiet: bool, target: Path, command_line: str) -> None:
    """Shards of piles saved as they finish under <out>/<scene>.shards/local/; the same command resumes."""
    from granwarp.core.errors import GranwarpError
    from granwarp.engine.ensemble import run_checkpointed

    folder = Path(s.output_dir) / f"{s.name}.shards" / "local"
    bar = None if quiet else ProgressBar(s.runs * s.rows)

    def log(message: str) -> None:
        if not quiet:
            typer.echo(message, err=True)

    try:
        with bar or contextlib.nullcontext():
            result, ck, loaded = run_checkpointed(
                s,
                folder=folder,
                shard_piles=shard_piles,
                progress=bar.update if bar else None,
                log=log,
                warn=lambda m: typer.echo(f"warning: {m}", err=True),
            )
    except GranwarpError as e:
        fail(str(e))
    except KeyboardInterrupt:
        interrupted(f"interrupted: the finished shards are kept in {folder}; the same command resumes")
    if s.hdf5:
        save_summary(target, result, command_line + " --checkpoint")
    print_summary(result, target if s.hdf5 else None)
    typer.echo(
        f"  checkpoints: {loaded} shards of {ck.size} piles loaded, the rest solved; kept in {folder} "
        f"(run again with a larger --runs to add piles; remove the folder when done)"
    )


def _distributed(s, use_ray: bool, address, shards, target: Path, command_line: str) -> None:
    """--ray and/or a scene with a [sweep]: shards on Ray with checkpoints, or sub-runs one by one."""
    from granwarp.workflows.run import write_sweep_runs

    runs, provenance, checkpoints = _run_sub_runs(s, use_ray, address, shards)
    if s.sweep:
        write_sweep_runs(target, runs, command_line, provenance)
        for r in runs:
            lam = f", lambda = {r.result.lambda_:.4f}" if r.result.stats("widths") is not None else ""
            typer.echo(f"{r.label} {r.params}: {r.result.n_piles} piles x {r.result.scene.rows} rows{lam}")
        typer.echo(f"  wrote {target} (one group per sub-run: {', '.join(r.label for r in runs)})")
    else:
        res, prov = runs[0].result, provenance[runs[0].label]
        save_summary(target, res, command_line, extra_attrs=prov)
        print_summary(res, target)
        if prov:
            typer.echo(f"  ray: {len(json.loads(prov['ray_shards']))} shards on {prov['ray_workers']}")
    for ck in checkpoints:
        if ck is not None:
            for note in ck.remove():
                typer.echo(f"  {note}", err=True)


def _run_sub_runs(s, use_ray: bool, address, shards) -> tuple[list, dict, list]:
    """The sub-runs (workflows.run.SubRun), their provenance by label and their checkpoints (Ray); an
    interrupt says what was kept."""
    from granwarp.engine.ensemble import check_fits
    from granwarp.engine.ray import run_on_ray, sweep_scenes
    from granwarp.workflows.run import SubRun, sweep

    try:
        if not use_ray:
            return sweep(s), {}, []
        subs = sweep_scenes(s)
        for _, sub, _ in subs:
            check_fits(sub)
        params = {label: p for label, _, p in subs}
        done = run_on_ray(
            [(label, sub) for label, sub, _ in subs],
            address=address,
            shards=shards,
            log=lambda m: typer.echo(m, err=True),
        )
        return (
            [SubRun(label, params[label], res) for label, res, _, _ in done],
            {label: prov for label, _, prov, _ in done},
            [ck for *_, ck in done],
        )
    except KeyboardInterrupt:
        interrupted(
            "interrupted: finished shards are kept; run the same command again to resume"
            if use_ray
            else "interrupted: nothing written (a sweep without --ray keeps no finished sub-runs; add --ray "
            "to checkpoint them)"
        )


def print_summary(result, target) -> None:
    s = result.scene
    lines = [f"scene {s.name}: {result.n_piles} piles x {s.rows} rows, {s.geometry}, {s.precision} on {result.device}"]
    widths, d, floor = (result.stats(name) for name in ("widths", "diagnostics", "floor"))
    if widths is not None:
        lam, lam_se = widths.lambda_
        a, a_se = widths.alpha_deg
        lines.append(f"  lambda = {lam:.4f} +- {lam_se:.4f}   alpha = {a:.2f} +- {a_se:.2f} deg")
    if d is not None:
        frac = d.rolled.sum() / max(d.sites.sum(), 1)
        lines.append(
            f"  rolling sites {100 * frac:.1f}%   fixpoint sweep pairs per row: mean "
            f"{d.iters.mean().mean():.2f}, max {int(d.iters_max.max())}   largest residual {d.residual_max:.2g}, "
            f"site balance {d.site_balance_max:.2g}"
        )
    if floor is not None:
        lines.append(f"  floor balance: largest relative error {floor.balance_max:.2g}")
    lines.append(
        f"  {result.sites:,} site solves in {result.wall_time:.2f} s = "
        f"{result.sites_per_second / 1e6:.2f} M sites/s (kernel build {result.build_time:.1f} s not counted)"
    )
    if target is not None:
        lines.append(f"  wrote {target}")
    typer.echo("\n".join(lines))
