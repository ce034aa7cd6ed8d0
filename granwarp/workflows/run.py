"""A run written as `granwarp simulate` writes it, from Python: `run` (simulate or sweep, then write),
`save` (a result or a sweep's sub-runs, written with the same guarantees) and `sweep` (every combination
of a scene's [sweep], in this process).

The guarantees are those of outputs.py: the output checked before the first pile, another run's result
or another program's file refused (OutputError) unless overwrite=True, a lock against a second run
writing the same file, the summary and its recording committed as a pair, nothing left behind by a run
that fails or is interrupted.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..core.errors import GranwarpError
from ..scene import Scene, load_scene
from .outputs import (
    NOTHING_WRITTEN,
    Interrupted,
    check_recording_target,
    commit_pair,
    locked,
    no_traces_on_failure,
    output_target,
    summary_target,
    write_error,
    write_then_commit,
)
from .simulate import Result, simulate

__all__ = ["Saved", "SubRun", "finish_recording", "open_recorder", "run", "save", "sweep", "write_sweep_runs"]


@dataclass
class SubRun:
    """One combination of a [sweep]: its group in the file (sweep_000, ...), the swept keys' values
    (by the names scene.sweep_name gives them, as in the file: sweep_angles_max_deg) and its result."""

    label: str
    params: dict
    result: Result


@dataclass
class Saved:
    """What run() did: the result (a plain run's; None for a sweep), the sweep's sub-runs ([] for a plain
    run) and the files written (None where not written)."""

    result: Result | None
    sub_runs: list[SubRun] = field(default_factory=list)
    summary: Path | None = None
    recording: Path | None = None
    recording_notes: list[str] = field(default_factory=list)


def _scene(scene, overrides: dict) -> Scene:
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    return scene.with_overrides(**overrides) if overrides else scene


def sweep(
    scene: Scene | str | os.PathLike | None = None, *, progress: Callable[[int, int], None] | None = None, **overrides
) -> list[SubRun]:
    """Every combination of the scene's [sweep] solved in turn in this process, each checked to fit in
    memory before the first is solved; overrides as simulate's. (`granwarp simulate --ray` runs them as
    shards on Ray.)"""
    from ..engine.ensemble import check_fits
    from ..engine.ray import sweep_scenes

    scene = _scene(scene, overrides)
    if not scene.sweep:
        raise GranwarpError(
            f"scene {scene.name!r} has no [sweep] section (a table of scene keys, each with a "
            f"list of values, e.g. [sweep] rows = [100, 200])"
        )
    subs = sweep_scenes(scene)
    for _, sub, _ in subs:
        check_fits(sub)
    return [SubRun(label, params, simulate(sub, progress=progress)) for label, sub, params in subs]


def write_sweep_runs(
    target: Path, sub_runs: list[SubRun], command_line: str | None = None, provenance: dict | None = None
) -> Path:
    """The sweep file (io.summary.write_sweep) of these sub-runs, committed as every result is
    (outputs.write_then_commit); provenance: extra attributes per label."""
    from ..io.summary import write_sweep

    runs = [(r.label, r.result, {**(provenance or {}).get(r.label, {}), **r.params}) for r in sub_runs]
    write_then_commit(target, lambda tmp: write_sweep(tmp, runs, command_line=command_line))
    return target


def save(
    result: Result | list[SubRun],
    path: str | os.PathLike | None = None,
    *,
    overwrite: bool = False,
    command_line: str | None = None,
) -> Path:
    """Write a result's summary (or a sweep's file, given its sub-runs) as the CLI does: at `path`
    (default <output.dir>/<scene>.h5), refused (OutputError) where that file holds another run's result or
    is another program's file unless overwrite=True, under the output lock, atomically."""
    if isinstance(result, list):
        if not result:
            raise GranwarpError("save: a sweep with no sub-runs")
        scene = result[0].result.scene  # a sub-run's scene keeps the sweep scene's name
        expected = {r.label: r.result.scene for r in result}
    else:
        scene = result.scene
        expected = {"": scene}
    default = Path(scene.output_dir) / f"{scene.name}.h5"
    target = output_target(Path(path) if path is not None else default, overwrite, expected)
    with no_traces_on_failure(target.parent, [target]), locked(target):
        if isinstance(result, list):
            return write_sweep_runs(target, result, command_line)
        from .outputs import save_summary

        return save_summary(target, result, command_line)


def open_recorder(scene: Scene, live: str | None = None):
    """The Recorder of a run that records (<out>/<scene>.rrd, its first recording.piles piles), its file
    path checked first."""
    from ..io.recording import Recorder

    rrd = Path(scene.output_dir) / f"{scene.name}.rrd"
    if rrd.is_dir():
        from .outputs import OutputError

        raise OutputError(f"out: {rrd} is a folder, not a file path")
    return Recorder(
        scene,
        rrd,
        piles=list(range(min(scene.recording_piles, scene.runs))),
        max_sites=scene.recording_max_sites,
        live=live,
    )


def finish_recording(recorder, result, notes: Callable[[str], None] | None = None) -> list[str]:
    """The recording's last part, written to its temporary file (committed later, beside the summary,
    by commit_pair); returns what it left out. notes(line): what the recorder has to say (a live viewer
    gone)."""
    t0 = time.perf_counter()
    recorder.commit_on_finish = False
    said = len(recorder.notes)
    try:
        left_out = recorder.finish(result)
        for note in recorder.notes[said:]:
            if notes:
                notes(note)
    except KeyboardInterrupt:
        recorder.abort()
        raise Interrupted(NOTHING_WRITTEN) from None
    except (OSError, RuntimeError) as e:
        try:
            recorder.abort()
        except Exception:  # the sink may already be gone; the temporary file is what matters
            if recorder.tmp.exists():
                recorder.tmp.unlink()
        free = shutil.disk_usage(recorder.path.parent).free
        raise write_error(recorder.path, e if free > 1 << 20 else OSError(28, "No space left on device")) from None
    recorder.seconds += time.perf_counter() - t0
    return left_out


def run(
    scene: Scene | str | os.PathLike | None = None,
    *,
    out: str | os.PathLike | None = None,
    overwrite: bool = False,
    record: bool | None = None,
    progress: Callable[[int, int], None] | None = None,
    command_line: str | None = None,
    **overrides,
) -> Saved:
    """Run a scene and write <out>/<scene>.h5 (and <scene>.rrd where it records) as `granwarp simulate`
    does: a plain run, or each combination of its [sweep] into one file.

    out: the output folder (default: the scene's output.dir); record: write the recording (default: the
    scene's; a sweep writes none). Everything is checked before the first pile; an existing file that
    holds another run's result is refused (OutputError) unless overwrite=True; overrides as simulate's."""
    scene = _scene(scene, {**overrides, "output_dir": None if out is None else str(out), "recording": record})
    target = summary_target(scene, overwrite)
    recording = scene.recording and not scene.sweep
    check_recording_target(scene, None if recording else "a sweep", overwrite, target)
    rrd = Path(scene.output_dir) / f"{scene.name}.rrd"
    with no_traces_on_failure(target.parent, [target, rrd]), locked(target):
        if scene.sweep:
            sub_runs = sweep(scene, progress=progress)
            if scene.hdf5:
                write_sweep_runs(target, sub_runs, command_line)
            return Saved(None, sub_runs, target if scene.hdf5 else None)
        recorder = open_recorder(scene) if recording else None
        try:
            result = simulate(scene, progress=progress, recorder=recorder)
        except BaseException:
            if recorder:
                recorder.abort()
            raise
        notes: list[str] = []
        if recorder:
            notes = finish_recording(recorder, result)
        commit_pair(scene, result, recorder, target, command_line)
        return Saved(result, [], target if scene.hdf5 else None, recorder.path if recorder else None, notes)
