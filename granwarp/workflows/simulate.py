"""`simulate`: run a scene's ensemble in batches and collect its observables."""

from __future__ import annotations

import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..core.errors import GranwarpError
from ..core.plan import slots_per_row
from ..core.runtime import init_warp
from ..engine.batch import BatchOutput, prepare, run_batch
from ..observables import (
    REGISTRY,
    ChainStats,
    DiagnosticStats,
    FloorStats,
    ForceStats,
    StressStats,
    WidthStats,
)
from ..scene import Scene, load_scene
from ..stats.exact import exact_device
from ..stats.variables import Var
from .solve import RowForces, network_rows


@dataclass
class Result:
    """What a run gives back: the scene, merged accumulators, and (on request) full networks."""

    scene: Scene
    n_piles: int
    sites: int                                # site solves, buttresses included
    wall_time: float
    device: str
    observables: dict = field(default_factory=dict)     # name -> accumulator
    networks: dict[int, list[RowForces]] = field(default_factory=dict)   # pile index -> rows
    build_time: float = 0.0                   # seconds spent building kernels (not in wall_time)

    @property
    def widths(self) -> WidthStats | None:
        return self.observables.get("widths")

    @property
    def floor(self) -> FloorStats | None:
        return self.observables.get("floor")

    @property
    def diagnostics(self) -> DiagnosticStats | None:
        return self.observables.get("diagnostics")

    @property
    def stress(self) -> StressStats | None:
        return self.observables.get("stress")

    @property
    def forces(self) -> ForceStats | None:
        return self.observables.get("forces")

    @property
    def chains(self) -> ChainStats | None:
        return self.observables.get("chains")

    @property
    def lambda_(self) -> float:
        return self.widths.lambda_[0] if self.widths else math.nan

    @property
    def alpha_deg(self) -> float:
        return self.widths.alpha_deg[0] if self.widths else math.nan

    @property
    def sites_per_second(self) -> float:
        return self.sites / self.wall_time if self.wall_time > 0 else math.nan

    def variables(self) -> dict[str, Var]:
        out: dict[str, Var] = {}
        for acc in self.observables.values():
            out.update(acc.variables())
        return out

    def merge(self, other: "Result") -> "Result":
        """Combine two results of the same scene over disjoint piles."""
        if other.scene != self.scene:
            raise GranwarpError("can only merge results of the same scene")
        obs = {k: v.merge(other.observables[k]) for k, v in self.observables.items()}
        return Result(self.scene, self.n_piles + other.n_piles, self.sites + other.sites,
                      self.wall_time + other.wall_time, self.device, obs, {**self.networks, **other.networks},
                      self.build_time + other.build_time)


def _accumulators(scene: Scene) -> dict:
    """The accumulator of every observable the scene's plan builds in, in registry order."""
    plan = scene.plan()
    acc = {}
    for o in REGISTRY:
        if o.enabled(plan):
            a = o.accumulator(scene)
            if a is not None:
                acc[o.name] = a
    return acc


def auto_batch(scene: Scene, workers: int = 1) -> int:
    """Piles per launch: enough to amortise a launch, few enough to bound memory (~256 MiB of buffers),
    and on the CPU small enough that every worker gets batches."""
    if scene.batch:
        return scene.batch
    width = slots_per_row(scene.geometry, scene.rows, scene.layer_width)
    per_pile = width * 8 * (4 + 8) + scene.rows * 12
    if scene.backend == "cuda":
        per_pile += width * 8 * 2 + scene.rows * 8  # the block strategy's forces, chains per row
        return int(max(1, min(scene.runs, (8 << 30) // per_pile, 4096)))
    share = -(-scene.runs // max(1, workers))    # ceil(runs / workers)
    return int(max(1, min(share, (256 << 20) // per_pile, 8)))


def memory_needed(scene: Scene, n_workers: int) -> int:
    """Bytes a run holds at once, roughly: the row buffers of the batches in flight (auto_batch's
    per-pile estimate), their per-row outputs, and the accumulators (per row and per floor slot)."""
    width = slots_per_row(scene.geometry, scene.rows, scene.layer_width)
    per_pile = width * 8 * (4 + 8) + scene.rows * 12
    if scene.backend == "cuda":
        per_pile += width * 8 * 2 + scene.rows * 8
    batch = auto_batch(scene, n_workers)
    in_flight = batch * (n_workers if scene.backend == "cpu" else 1)
    outputs = in_flight * scene.rows * (4 * 3 + 8 * 2)
    accumulators = scene.rows * 8 * 12 + width * 8 * 12
    pile_lists = scene.runs * 8 * 3          # the pile indices and their batches, as int64 arrays
    return int(in_flight * per_pile + outputs + accumulators + pile_lists)


def memory_available(device: str) -> int | None:
    """Bytes free for a run: the host's MemAvailable, or the CUDA device's free memory."""
    if device != "cpu":
        import warp as wp

        try:
            return int(wp.get_device(device).free_memory)
        except Exception:
            return None
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(scene: Scene, device: str, n_workers: int) -> None:
    need, have = memory_needed(scene, n_workers), memory_available(device)
    if have is not None and need > 0.8 * have:
        where = "on the GPU" if device != "cpu" else "on this machine"
        raise GranwarpError(
            f"this run needs about {need / 2**30:.1f} GiB of memory ({scene.rows} rows, rows up to "
            f"{slots_per_row(scene.geometry, scene.rows, scene.layer_width):,} slots wide, "
            f"{auto_batch(scene, n_workers)} piles per batch x {n_workers} worker(s), {scene.runs:,} piles); "
            f"{have / 2**30:.1f} GiB are "
            f"available {where}. Use fewer rows or piles, or a smaller run.batch")


def workers_for(scene: Scene, device: str, workers: int | None) -> int:
    # Warp's cooperative CPU blocks (the block strategy on the CPU) are not safe to launch from two
    # threads at once: that strategy runs on one worker here (it is for checking the CUDA kernel)
    if device != "cpu" or scene.resolved_strategy == "block":
        return 1
    n = workers if workers is not None else scene.workers
    return n if n > 0 else (os.cpu_count() or 1)


def device_for(backend: str) -> str:
    init_warp()
    import warp as wp

    if backend == "cuda":
        if not wp.is_cuda_available():
            raise GranwarpError("run.backend = 'cuda' but no CUDA device is available here (use 'cpu')")
        return "cuda:0"
    return "cpu"


def simulate(
    scene: Scene | str | os.PathLike | None = None,
    *,
    piles: np.ndarray | list[int] | range | None = None,
    networks: int | list[int] = 0,
    progress: Callable[[int, int], None] | None = None,
    recorder=None,
    workers: int | None = None,
    **overrides,
) -> Result:
    """Run a scene and return its merged observables.

    scene: a Scene, a built-in scene name or a TOML path (None: the default scene).
    piles: the pile indices to run (default range(scene.runs)); a pile is a pure function of
        (seed, pile index), so any subset or order gives the same piles.
    networks: keep the full force network (every row) of the first N piles run, or of the listed
        pile indices; returned in Result.networks. Costs memory of rows x width per pile kept.
    progress: called as progress(done, total) in units of pile-rows.
    recorder: a recording.Recorder; the rows of its piles are streamed to it while they are solved.
    workers: CPU threads that run batches at once (default: run.workers, 0 there meaning all cores).
    overrides: rows, runs, seed, backend, precision, batch (validated like the scene file).
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if overrides:
        scene = scene.with_overrides(**overrides)
    device = device_for(scene.backend)
    n_workers = workers_for(scene, device, workers)
    # before the pile list exists: 10**9 piles are 8 GB of indices alone
    check_memory(scene if piles is None else replace(scene, runs=max(1, len(piles))), device, n_workers)
    ids = np.arange(scene.runs) if piles is None else np.asarray(list(piles), dtype=np.int64)
    if ids.ndim != 1 or len(ids) == 0 or ids.min() < 0 or ids.max() >= 2**31:
        raise GranwarpError("piles must be a non-empty list of pile indices in 0 .. 2**31 - 1")
    if isinstance(networks, int):
        networks = max(networks, scene.network_piles)
    keep = set(ids[:networks].tolist()) if isinstance(networks, int) else set(networks)
    recorded = set(recorder.piles) if recorder is not None else set()
    if recorded - set(ids.tolist()):
        raise GranwarpError(f"recorded piles {sorted(recorded - set(ids.tolist()))} are not in this run")
    plan, params = scene.plan(), scene.params()
    acc = _accumulators(scene)
    batch = auto_batch(scene, n_workers)
    total = len(ids) * scene.rows
    done = 0
    chunk = max(1, scene.rows // 20) if progress else None

    def tick(rows_done: int, n: int) -> None:
        nonlocal done
        done += rows_done * n
        progress(done, total)

    nets: dict[int, list[RowForces]] = {}
    sites = 0
    net_piles = keep | recorded
    build_time = prepare(plan, device, scene.launch)
    if net_piles:
        build_time += prepare(replace(plan, network=True), device, scene.launch)
    t0 = time.perf_counter()
    net_group = np.array([p for p in ids.tolist() if p in net_piles], dtype=np.int64)
    groups = [net_group] if len(net_group) else []
    rest = ids[~np.isin(ids, net_group)]
    groups += [rest[i:i + batch] for i in range(0, len(rest), batch)]

    def stream(r0: int, r1: int, part: BatchOutput) -> None:
        # a batch whose row buffers had to grow is rerun from row 0: its rows repeat, identical
        for i, pid in enumerate(net_group.tolist()):
            rows = network_rows(part, i, first_row=r0)
            if pid in keep:
                have = nets.setdefault(pid, [])
                have.extend(rows[max(0, len(have) - r0):])
            if pid in recorded:
                recorder.rows(pid, r0, rows)

    lock = threading.Lock()

    def run_group(gi: int, group: np.ndarray) -> BatchOutput:
        want_net = gi == 0 and len(net_group) > 0
        gplan = plan if not want_net else type(plan)(**{**plan.__dict__, "network": True})
        gchunk = chunk
        if want_net:
            # stream the network in chunks small enough to bound its buffers (~256 MiB)
            per_row = len(group) * slots_per_row(scene.geometry, scene.rows, scene.layer_width) * 6 * 8
            gchunk = max(1, min(chunk or scene.rows, (256 << 20) // per_row))

        def on_rows(r: int, n=len(group)) -> None:
            with lock:
                tick(r, n)

        return run_batch(
            gplan, params, group, device=device, launch=scene.launch,
            capacity=scene.capacity or None, chunk_rows=gchunk,
            on_rows=on_rows if progress else None, on_network_rows=stream if want_net else None,
        )

    def collect(out: BatchOutput) -> None:
        nonlocal sites
        sites += int(out.widths.sum())
        for a in acc.values():
            a.add(out)

    with exact_device(device if device.startswith("cuda") else "cpu"):
        _run_groups(groups, run_group, collect, n_workers)
    wall = time.perf_counter() - t0
    return Result(scene, len(ids), sites, wall, device, acc, nets, build_time)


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
