"""The ensemble runner: a scene's piles in batches on worker threads, merged into one Result.

Every way granwarp runs an ensemble goes through here: `simulate`, the response to a point force, the
accuracy study and the comparison (through simulate), the checkpointed run (`run_checkpointed`, shards
saved as they finish) and the Ray path (engine/ray.py, whose tasks run `run_ensemble` on their shards).
The runner owns the batches, the worker threads, progress, interrupts, networks and recordings, and
the merge; a workflow that needs other kernels or batches passes a `Hook` (its plan and parameters,
and what each batch is given) instead of a loop of its own.

Accumulators hold exact sums over piles (stats/exact.py) and batches are merged in batch order, so a
result does not depend on the batch size, the number of workers or the shard layout.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import warp as wp

from ..core.errors import GranwarpError
from ..core.plan import Params, Plan, slots_per_row, widest_row
from ..core.runtime import init_warp
from ..model import ComponentKind, parts_of
from ..observables import REGISTRY
from ..scene import Scene
from ..stats.exact import exact_device
from ..stats.variables import Var
from .batch import BatchOutput, prepare, run_batch
from .checkpoints import PileCheckpoints
from .dataset import result_coords, result_table
from .networks import RowForces, network_rows
from .shard_data import Expected


@dataclass
class Result:
    """What a run gives back: the scene, merged accumulators, and (on request) full networks."""

    scene: Scene
    n_piles: int
    sites: int  # site solves, buttresses included
    wall_time: float
    device: str
    observables: dict = field(default_factory=dict)  # observable name -> its accumulator
    networks: dict[int, list[RowForces]] = field(default_factory=dict)  # pile index -> rows
    build_time: float = 0.0  # seconds spent building kernels (not in wall_time)

    @classmethod
    def from_shard(cls, scene: Scene, shard) -> Result:
        """The result a checkpoint's shard holds (engine.shard_data.Shard), of this scene."""
        return cls(
            scene,
            shard.n_piles,
            shard.sites,
            shard.wall_time,
            shard.device,
            shard.observables,
            shard.networks,
            shard.build_time,
        )

    def stats(self, name: str):
        """The accumulator of observable `name` (Observable.name), or None where the run did not have it."""
        return self.observables.get(name)

    @property
    def lambda_(self) -> float:
        w = self.stats("widths")
        return w.lambda_[0] if w else math.nan

    @property
    def lambda_se(self) -> float:
        """The standard error of lambda_ (delta method over piles)."""
        w = self.stats("widths")
        return w.lambda_[1] if w else math.nan

    @property
    def alpha_deg(self) -> float:
        w = self.stats("widths")
        return w.alpha_deg[0] if w else math.nan

    @property
    def alpha_deg_se(self) -> float:
        w = self.stats("widths")
        return w.alpha_deg[1] if w else math.nan

    @property
    def sites_per_second(self) -> float:
        return self.sites / self.wall_time if self.wall_time > 0 else math.nan

    def variables(self) -> dict[str, Var]:
        out: dict[str, Var] = {}
        for acc in self.observables.values():
            out.update(acc.variables())
        return out

    def coords(self) -> dict[str, np.ndarray]:
        """The values of every dimension its variables use (row, x, depth, window, the bins of P(f))."""
        return result_coords(self)

    def to_xarray(self, command_line: str | None = None):
        """The run as one xarray Dataset: the variables, coordinates and attributes its summary file
        holds (write_summary writes the same Table), networks included. Needs xarray."""
        return result_table(self, command_line).to_xarray()

    def merge(self, other: Result) -> Result:
        """Combine two results of the same scene over disjoint piles."""
        if other.scene != self.scene:
            raise GranwarpError("can only merge results of the same scene")
        obs = {k: v.merge(other.observables[k]) for k, v in self.observables.items()}
        return Result(
            self.scene,
            self.n_piles + other.n_piles,
            self.sites + other.sites,
            self.wall_time + other.wall_time,
            self.device,
            obs,
            {**self.networks, **other.networks},
            self.build_time + other.build_time,
        )


class Hook:
    """What a workflow changes in the runner's batches (the default changes nothing): the plan and
    parameters the kernels get, how many entries each pile has in a batch (every entry a solution of
    the same pile, on the same random field) and the per-entry arguments of run_batch."""

    copies: int = 1

    def plan(self, scene: Scene, plan: Plan) -> Plan:
        return plan

    def params(self, scene: Scene, params: Params) -> Params:
        return params

    def batch_args(self, scene: Scene, piles: np.ndarray) -> dict:
        return {}


PLAIN = Hook()


# ---- batches, memory, workers, device --------------------------------------------------------------


def _widening(scene: Scene) -> float:
    """How much wider than today's the scene's rollover rule makes a pile's rows (RolloverRule.widening)."""
    return scene.chosen()[ComponentKind.ROLLOVER].widening(scene.component)


def _width(scene: Scene) -> int:
    return scene.capacity or slots_per_row(scene.geometry, scene.rows, scene.layer_width, _widening(scene))


def _per_pile_bytes(scene: Scene) -> int:
    width = _width(scene)
    per_pile = width * 8 * (4 + 8) + scene.rows * 12
    if parts_of(scene.plan()).contact.tilted:
        per_pile += width * 8 * 4  # the slopes beside the capacities, the links' cos and sin (model/tilted.py)
    if scene.backend == "cuda":
        per_pile += width * 8 * 2 + scene.rows * 8  # the block strategy's row forces, per-row outputs
    return per_pile


def auto_batch(scene: Scene, workers: int = 1) -> int:
    """Piles per launch: enough to amortise a launch, few enough to bound memory (~256 MiB of buffers),
    and on the CPU small enough that every worker gets batches."""
    if scene.batch:
        return scene.batch
    per_pile = _per_pile_bytes(scene)
    if scene.backend == "cuda":
        return int(max(1, min(scene.runs, (8 << 30) // per_pile, 4096)))
    share = -(-scene.runs // max(1, workers))  # ceil(runs / workers)
    return int(max(1, min(share, (256 << 20) // per_pile, 8)))


def memory_needed(scene: Scene, n_workers: int, networks: int = 0) -> dict[str, int]:
    """Bytes a run holds at once, roughly, by what holds them: the row buffers and per-row outputs of
    the batches in flight, the observables' buffers and accumulators (depth histograms, stress
    windows), the full networks of `networks` piles (stored per batch, then split per pile) and the
    pile lists."""
    width = _width(scene)
    batch = auto_batch(scene, n_workers)
    batches = min(n_workers if scene.backend == "cpu" else 1, -(-scene.runs // batch))
    in_flight = min(scene.runs, batch * batches)
    plan = scene.plan()
    return {
        "row buffers": in_flight * (_per_pile_bytes(scene) + scene.rows * (4 * 3 + 8 * 2))
        + scene.rows * 8 * 12
        + width * 8 * 12,
        "observables": sum(o.memory(scene, in_flight, batches, width) for o in REGISTRY if o.enabled(plan)),
        "networks": networks * scene.rows * width * (8 if parts_of(plan).rollover.reangles else 6) * 8 * 2,
        "pile lists": scene.runs * 8 * 4,  # the pile indices and their batches, as int64 arrays
    }


def _address_space_left() -> int | None:
    """Bytes this process may still map under its RLIMIT_AS (`ulimit -v`), None without a limit."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft == resource.RLIM_INFINITY:
            return None
        with open("/proc/self/status") as f:
            size = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmSize:"))
        return max(0, soft - size)
    except (ImportError, OSError, StopIteration, ValueError):
        return None


def memory_available(device: str) -> int | None:
    """Bytes free for a run: the CUDA device's free memory, or on the host the smaller of MemAvailable
    and what the process's address-space limit leaves."""
    if device != "cpu":
        try:
            return int(wp.get_device(device).free_memory)
        except Exception:
            return None
    have = None
    try:
        with open("/proc/meminfo") as f:
            have = next((int(line.split()[1]) * 1024 for line in f if line.startswith("MemAvailable:")), None)
    except OSError:
        pass
    limit = _address_space_left()
    if limit is not None:
        have = limit if have is None else min(have, limit)
    return have


def check_memory(scene: Scene, device: str, n_workers: int, networks: int = 0) -> None:
    parts = memory_needed(scene, n_workers, networks)
    need, have = sum(parts.values()), memory_available(device)
    if have is not None and need > 0.8 * have:
        where = "on the GPU" if device != "cpu" else "to this process"
        big = ", ".join(f"{k} {v / 2**30:.1f}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1]) if v >= 2**27)
        raise GranwarpError(
            f"this run needs about {need / 2**30:.1f} GiB of memory (GiB: {big or 'no single part over 0.1'}; "
            f"{scene.rows} rows, rows up to {_width(scene):,} slots wide, {auto_batch(scene, n_workers)} piles per "
            f"batch x {n_workers} worker(s), {scene.runs:,} piles, {len(scene.measured_depths)} measured depths, "
            f"{networks} full networks); {have / 2**30:.1f} GiB are available {where}. Use fewer rows, piles, "
            f"depths or networks, or a smaller run.batch"
        )


def check_fits(scene: Scene, workers: int | None = None) -> None:
    """The memory check a run of `scene` makes when it starts, made now (a sweep checks every
    combination before the first is solved)."""
    device = device_for(scene.backend)
    check_memory(scene, device, workers_for(scene, device, workers), networks=min(scene.runs, scene.network_piles))


def workers_for(scene: Scene, device: str, workers: int | None) -> int:
    # Warp's cooperative CPU blocks (the block strategy on the CPU) are not safe to launch from two
    # threads at once: that strategy runs on one worker here (it is for checking the CUDA kernel)
    if device != "cpu" or scene.resolved_strategy == "block":
        return 1
    n = workers if workers is not None else scene.workers
    return n if n > 0 else (os.cpu_count() or 1)


def device_for(backend: str) -> str:
    init_warp()
    if backend == "cuda":
        if not wp.is_cuda_available():
            raise GranwarpError("run.backend = 'cuda' but no CUDA device is available here (use 'cpu')")
        return "cuda:0"
    return "cpu"


def accumulators(scene: Scene, plan: Plan) -> dict:
    """The accumulator of every observable the plan builds in, in registry order."""
    acc = {}
    for o in REGISTRY:
        if o.enabled(plan):
            a = o.accumulator(scene)
            if a is not None:
                acc[o.name] = a
    return acc


# ---- the run -----------------------------------------------------------------------------------


def _pile_ids(scene: Scene, piles) -> np.ndarray:
    ids = np.arange(scene.runs) if piles is None else np.asarray(list(piles), dtype=np.int64)
    if ids.ndim != 1 or len(ids) == 0 or ids.min() < 0 or ids.max() >= 2**31:
        raise GranwarpError("piles must be a non-empty list of pile indices in 0 .. 2**31 - 1")
    return ids


def run_ensemble(
    scene: Scene,
    *,
    piles: np.ndarray | list[int] | range | None = None,
    networks: int | list[int] = 0,
    progress: Callable[[int, int], None] | None = None,
    recorder=None,
    workers: int | None = None,
    hook: Hook = PLAIN,
) -> Result:
    """Run a scene's piles and return their merged observables (see granwarp.simulate for the
    arguments); `hook` changes the kernels' plan and parameters and what each batch is given."""
    device = device_for(scene.backend)
    n_workers = workers_for(scene, device, workers)
    # before the pile list exists: 10**9 piles are 8 GB of indices alone
    n = scene.runs if piles is None else max(1, len(piles))
    kept = min(n, max(networks, scene.network_piles)) if isinstance(networks, int) else len(set(networks))
    kept += len(recorder.piles) if recorder is not None else 0
    check_memory(
        scene if (piles is None and hook.copies == 1) else replace(scene, runs=n * hook.copies),
        device,
        n_workers,
        networks=kept,
    )
    ids = _pile_ids(scene, piles)
    if isinstance(networks, int):
        networks = max(networks, scene.network_piles)
    keep = set(ids[:networks].tolist()) if isinstance(networks, int) else set(networks)
    recorded = set(recorder.piles) if recorder is not None else set()
    if recorded - set(ids.tolist()):
        raise GranwarpError(f"recorded piles {sorted(recorded - set(ids.tolist()))} are not in this run")
    if (keep or recorded) and hook.copies != 1:
        raise GranwarpError("networks and recordings are of plain runs (one solution per pile)")
    plan = hook.plan(scene, scene.plan())
    params = hook.params(scene, scene.params())
    for o in REGISTRY:
        refused = o.refusal(plan.model, plan.geometry) if o.enabled(plan) else None
        if refused:
            raise GranwarpError(f"observables.{o.flag}: {refused}")
    acc = accumulators(scene, plan)
    batch = auto_batch(scene, n_workers)
    if hook.copies > 1 and not scene.batch:
        batch = max(1, batch // hook.copies)
    net_piles = keep | recorded
    build_time = prepare(plan, device, scene.launch)
    if net_piles:
        build_time += prepare(replace(plan, network=True), device, scene.launch)
    t0 = time.perf_counter()
    net_group = np.array([p for p in ids.tolist() if p in net_piles], dtype=np.int64)
    groups = [net_group] if len(net_group) else []
    rest = ids[~np.isin(ids, net_group)]
    groups += [rest[i : i + batch] for i in range(0, len(rest), batch)]
    run = _Runner(scene, plan, params, hook, device, len(ids), progress, net_group, keep, recorder)
    with exact_device(device if device.startswith("cuda") else "cpu"):
        _run_groups(groups, run.group, lambda out: run.collect(out, acc), n_workers)
    wall = time.perf_counter() - t0
    return Result(scene, len(ids), run.sites, wall, device, acc, run.nets, build_time)


class _Runner:
    """One run's batches: what each is launched with, its progress and networks, and their collection."""

    def __init__(self, scene, plan, params, hook, device, n_piles, progress, net_group, keep, recorder):
        self.scene, self.plan, self.params, self.hook, self.device = scene, plan, params, hook, device
        self.progress, self.net_group, self.keep, self.recorder = progress, net_group, keep, recorder
        self.total = n_piles * scene.rows
        self.done = 0
        self.chunk = max(1, scene.rows // 20) if progress else None
        self.lock = threading.Lock()
        self.nets: dict[int, list[RowForces]] = {}
        self.sites = 0

    def stream(self, r0: int, r1: int, part: BatchOutput) -> None:
        # a batch whose row buffers had to grow is rerun from row 0: its rows repeat, identical
        for i, pid in enumerate(self.net_group.tolist()):
            rows = network_rows(part, i, first_row=r0)
            if pid in self.keep:
                have = self.nets.setdefault(pid, [])
                have.extend(rows[max(0, len(have) - r0) :])
            if self.recorder is not None and pid in self.recorder.piles:
                self.recorder.rows(pid, r0, rows)

    def group(self, gi: int, group: np.ndarray) -> BatchOutput:
        scene = self.scene
        want_net = gi == 0 and len(self.net_group) > 0
        gplan = replace(self.plan, network=True) if want_net else self.plan
        gchunk = self.chunk
        if want_net:
            # stream the network in chunks small enough to bound its buffers (~256 MiB)
            per_row = (
                len(group) * slots_per_row(scene.geometry, scene.rows, scene.layer_width, _widening(scene)) * 6 * 8
            )
            gchunk = max(1, min(self.chunk or scene.rows, (256 << 20) // per_row))

        n = len(group)

        def on_rows(r: int) -> None:
            with self.lock:
                self.done += r * n
                self.progress(self.done, self.total)

        entries = np.tile(group, self.hook.copies) if self.hook.copies > 1 else group
        return run_batch(
            gplan,
            self.params,
            entries,
            device=self.device,
            launch=scene.launch,
            capacity=scene.capacity or None,
            chunk_rows=gchunk,
            on_rows=on_rows if self.progress else None,
            on_network_rows=self.stream if want_net else None,
            **self.hook.batch_args(scene, group),
        )

    def collect(self, out: BatchOutput, acc: dict) -> None:
        self.sites += int(out.widths.sum())
        for a in acc.values():
            a.add(out)


def _run_groups(groups, run_group, collect, n_workers) -> None:
    if n_workers <= 1 or len(groups) <= 1:
        for gi, group in enumerate(groups):
            collect(run_group(gi, group))
    else:
        # Warp releases the GIL during a CPU launch, so batches run in parallel on threads; outputs are
        # merged in batch order, so the result does not depend on the number of workers
        with ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="granwarp") as pool:
            futures = [pool.submit(run_group, gi, g) for gi, g in enumerate(groups)]
            try:
                for f in futures:
                    collect(f.result())
            except BaseException:
                for f in futures:
                    f.cancel()
                raise


# ---- checkpointed runs in one process -----------------------------------------------------------


def default_shard_piles(scene: Scene) -> int:
    # a batch per worker as a run of many piles has it, not of this run's --runs: the shard size is in
    # the checkpoints' fingerprint, and a larger --runs must find the same shards
    workers = workers_for(scene, "cuda" if scene.backend == "cuda" else "cpu", None)
    return max(1, auto_batch(replace(scene, runs=1 << 30), workers) * workers)


def shard_expected(scene: Scene, plan: Plan, lo: int, hi: int, provenance: bool = False, copies: int = 1) -> Expected:
    """What a checkpoint's shard of piles lo .. hi - 1 of this scene and plan holds (shard_data.py):
    the accumulators of a fresh run, the scene's network piles among them, rows no wider than the run
    can make them."""
    return Expected(
        (lo, hi),
        scene.rows,
        widest_row(scene.geometry, scene.rows, scene.layer_width, scene.capacity),
        lambda: accumulators(scene, plan),
        tuple(p for p in range(min(scene.network_piles, scene.runs)) if lo <= p < hi),
        provenance,
        copies,
    )


def resume_shards(runs: int, size: int, finished=()) -> list[tuple[int, int]]:
    """Piles 0 .. runs - 1 as shards of `size`, a finished shard (lo, hi) taken as it is wherever it
    starts a stretch and ends within runs: the short last shard of an earlier, smaller run is reused
    and the shards after it solved, rather than all solved again on a new grid."""
    done = {lo: hi for lo, hi in finished if 0 <= lo < hi <= runs}
    starts = sorted(done)
    out, a = [], 0
    while a < runs:
        if a in done:
            out.append((a, done[a]))
            a = done[a]
            continue
        nxt = min([a + size, runs] + [lo for lo in starts if lo > a])
        out.append((a, nxt))
        a = nxt
    return out


def run_checkpointed(
    scene: Scene,
    *,
    folder: Path | None = None,
    shard_piles: int | None = None,
    progress=None,
    log=print,
    hook: Hook = PLAIN,
    warn=None,
):
    """Run a scene in one process, shard by shard, saving each finished shard (PileCheckpoints); an
    interrupted run started again resumes from the finished shards. Returns (Result, checkpoints,
    number of shards that were loaded rather than solved). The merged result is the same as a run
    over the same shards without checkpoints. warn(line): a truncated shard, solved again (default: log)."""
    size = shard_piles or default_shard_piles(scene)
    if size < 1:
        raise GranwarpError(f"--shard-piles: must be >= 1, got {size}")
    folder = folder or Path(scene.output_dir) / f"{scene.name}.shards" / "local"
    plan = hook.plan(scene, scene.plan())
    try:
        ck = PileCheckpoints(
            folder, scene, size, lambda lo, hi: shard_expected(scene, plan, lo, hi, copies=hook.copies)
        )
        ranges = resume_shards(scene.runs, size, ck.finished())
    except OSError as e:
        raise GranwarpError(f"--checkpoint: cannot write {folder}: {e.strerror or e}") from None
    keep = list(range(min(scene.network_piles, scene.runs)))
    total, loaded, t0 = None, 0, time.perf_counter()
    for i, (lo, hi) in enumerate(ranges):
        shard = ck.load(lo, hi, warn=warn or log)
        if shard is not None:
            res = Result.from_shard(scene, shard)
            loaded += 1
        else:
            tick = None
            if progress is not None:
                tick = lambda done, _n, lo=lo: progress(lo * scene.rows + done, scene.runs * scene.rows)  # noqa: E731
            res = run_ensemble(
                scene, piles=range(lo, hi), networks=[p for p in keep if lo <= p < hi], progress=tick, hook=hook
            )
            try:
                ck.save(lo, hi, res)
            except OSError as e:
                kept = len(ck.finished())
                notes = [] if kept else ck.remove()  # no folder of checkpoints that holds none
                raise GranwarpError(
                    f"--checkpoint: cannot save {ck.path(lo, hi)}: {e.strerror or e} ("
                    + (f"{kept} finished shards are kept" if kept else "nothing was kept")
                    + "".join(f"; {n}" for n in notes)
                    + ")"
                ) from None
            log(f"shard {i + 1}/{len(ranges)} (piles {lo}..{hi - 1}) saved, {time.perf_counter() - t0:.0f} s")
        if progress is not None:
            progress(hi * scene.rows, scene.runs * scene.rows)
        total = res if total is None else total.merge(res)
    return total, ck, loaded


def run_shard(scene: Scene, lo: int, hi: int, hook: Hook = PLAIN) -> Result:
    """Piles lo .. hi - 1 of a scene on one worker (a Ray task: Ray runs the shards in parallel). The
    scene's network_piles are its first piles, not each shard's first: a shard keeps those it holds."""
    keep = [p for p in range(min(scene.network_piles, scene.runs)) if lo <= p < hi]
    return run_ensemble(scene, piles=range(lo, hi), networks=keep, workers=1, hook=hook)
