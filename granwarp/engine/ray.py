"""Ensembles beyond one machine, on Ray: shards of piles as tasks, checkpoints, resume, sweeps.

A scene's piles are split into shards of consecutive pile indices (by default one batch each); each
shard runs as a Ray task (one GPU per task on the cuda backend) and returns its mergeable accumulators;
the driver merges them in shard order. Piles are pure functions of (seed, pile index), so the merged
result equals a single-process run of the scene (exactly per pile; the ensemble sums to round-off).

Checkpoints: every finished shard is saved atomically under <output>/<scene>.shards/ together with a
fingerprint of the scene and the shard layout; the same command started again loads the finished
shards and runs only the rest; a changed scene is refused. The folder is removed once the summary is
written.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import shutil
import socket
import time
from pathlib import Path

from ..core.errors import GranwarpError
from ..core.files import atomic_path
from ..scene import Scene, result_key, scene_from_dict, scene_to_dict, scene_to_toml
from ..workflows.simulate import auto_batch, simulate

RAY_HINT = "--ray needs Ray: pip install 'granwarp[ray]' (or pip install 'ray[default]')"


def _ray():
    try:
        import ray
    except ImportError:
        raise GranwarpError(RAY_HINT) from None
    return ray


def shard_ranges(scene: Scene, shards: int | None = None) -> list[tuple[int, int]]:
    n = scene.runs
    if shards is None:
        size = auto_batch(scene)
    else:
        if shards < 1:
            raise GranwarpError(f"--shards: must be >= 1, got {shards}")
        size = math.ceil(n / min(shards, n))
    return [(a, min(a + size, n)) for a in range(0, n, size)]


# the format of the pickled accumulators: checkpoints of another format are refused, not half-read
ACCUMULATOR_FORMAT = 2      # 2: exact sums (exact.ExactSum)


def fingerprint(scene: Scene, ranges) -> str:
    # what decides the result (not where it is written, nor how output.dir is spelled), and the layout
    text = result_key(scene) + json.dumps(ranges) + f"|format={ACCUMULATOR_FORMAT}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _run_shard(scene: Scene, lo: int, hi: int):
    # the scene's network_piles are its first piles, not each shard's first: a shard keeps those it holds
    keep = [p for p in range(min(scene.network_piles, scene.runs)) if lo <= p < hi]
    res = simulate(scene, piles=range(lo, hi), networks=keep, workers=1)   # Ray runs the shards in parallel
    return res, {"host": socket.gethostname(), "pid": os.getpid(), "piles": [lo, hi]}


def _claim_folder(folder: Path, key: str, payload: dict, mismatch: str) -> None:
    """A checkpoint folder belongs to one fingerprint: refuse another's, or a damaged fingerprint, with
    the folder named; claim a new folder."""
    meta = folder / "fingerprint.json"
    if meta.exists():
        try:
            have = json.loads(meta.read_text())["fingerprint"]
        except (ValueError, KeyError, TypeError):
            raise GranwarpError(f"{meta}: not a granwarp checkpoint fingerprint (empty or damaged); "
                                f"remove {folder} to start over") from None
        if have != key:
            raise GranwarpError(f"{folder}: {mismatch} (fingerprint {have}, this run {key}); remove the folder "
                                f"to start over, or run the scene that made them")
    else:
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(meta) as tmp:
            tmp.write_text(json.dumps({"fingerprint": key, **payload}))


class Checkpoints:
    def __init__(self, folder: Path, scene: Scene, ranges):
        self.folder = Path(folder)
        self.key = fingerprint(scene, ranges)
        _claim_folder(self.folder, self.key, {"scene_toml": scene_to_toml(scene), "shards": ranges},
                      "these checkpoints were made for a different scene or shard layout, or by an older granwarp")

    def path(self, i: int) -> Path:
        return self.folder / f"shard-{i:05d}.pkl"

    def load(self, i: int):
        p = self.path(i)
        if not p.exists():
            return None
        try:
            with open(p, "rb") as f:
                return pickle.load(f)
        except Exception:   # a damaged (truncated) shard is solved again
            return None

    def save(self, i: int, payload) -> None:
        with atomic_path(self.path(i)) as tmp:
            with open(tmp, "wb") as f:
                pickle.dump(payload, f)

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)
        try:
            self.folder.parent.rmdir()   # <scene>.shards, once its last run is gone
        except OSError:
            pass


def run_on_ray(scenes: list[tuple[str, Scene]], *, address: str | None = None, shards: int | None = None,
               checkpoint_root: Path | None = None, log=print, stop_after: int | None = None,
               num_cpus: int | None = None):
    """Run every (label, scene) as shards on Ray; returns [(label, Result, provenance)] in order.

    stop_after: stop (as if killed) once this many new shards have been saved (for tests of resume).
    """
    ray = _ray()
    # the checkpoint folders are claimed first: another run's checkpoints are refused before Ray starts
    claimed = []
    for label, scene in scenes:
        ranges = shard_ranges(scene, shards)
        folder = (checkpoint_root or Path(scene.output_dir)) / f"{scene.name}.shards" / label
        claimed.append((label, scene, ranges, Checkpoints(folder, scene, ranges)))
    started_here = False
    if not ray.is_initialized():
        kw = {"include_dashboard": False, "log_to_driver": False, "ignore_reinit_error": True}
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=num_cpus, **kw)
        started_here = True
    try:
        return _run(ray, claimed, log, stop_after, address)
    finally:
        if started_here:
            ray.shutdown()


def _run(ray, claimed, log, stop_after, address):
    task = ray.remote(_run_shard)
    plans = []
    pending = {}
    for label, scene, ranges, ck in claimed:
        done = {i: ck.load(i) for i in range(len(ranges))}
        done = {i: v for i, v in done.items() if v is not None}
        if done:
            log(f"{label}: resuming, {len(done)} of {len(ranges)} shards already finished")
        opts = {"num_gpus": 1} if scene.backend == "cuda" else {"num_cpus": 1}
        for i, (lo, hi) in enumerate(ranges):
            if i not in done:
                pending[task.options(**opts).remote(scene, lo, hi)] = (len(plans), i)
        plans.append((label, scene, ranges, ck, done))
    saved = 0
    t0 = time.perf_counter()
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        ref = ready[0]
        pi, i = pending.pop(ref)
        label, scene, ranges, ck, done = plans[pi]
        payload = ray.get(ref)
        ck.save(i, payload)
        done[i] = payload
        saved += 1
        log(f"{label}: shard {i + 1}/{len(ranges)} (piles {ranges[i][0]}..{ranges[i][1] - 1}) on "
            f"{payload[1]['host']} pid {payload[1]['pid']}, {time.perf_counter() - t0:.1f} s")
        if stop_after is not None and saved >= stop_after:
            for r in pending:
                ray.cancel(r, force=True)
            raise KeyboardInterrupt(f"stopped after {saved} shards (stop_after)")
    out = []
    for label, scene, ranges, ck, done in plans:
        total = None
        for i in range(len(ranges)):
            res = done[i][0]
            total = res if total is None else total.merge(res)
        workers = sorted({f"{done[i][1]['host']}:{done[i][1]['pid']}" for i in done})
        prov = {"ray_address": address or "local", "ray_shards": json.dumps(ranges),
                "ray_workers": ", ".join(workers), "ray_checkpoints": str(ck.folder)}
        out.append((label, total, prov, ck))
    return out


# ---- sweeps ------------------------------------------------------------------------------------

def sweep_scenes(scene: Scene) -> list[tuple[str, Scene, dict]]:
    """Every combination of the scene's [sweep] values as (group name, sub-scene, {key: value})."""
    if not scene.sweep:
        return [("run", scene, {})]
    import itertools

    keys = [k for k, _ in scene.sweep]
    combos = list(itertools.product(*[v for _, v in scene.sweep]))
    out = []
    for n, values in enumerate(combos):
        d = scene_to_dict(scene)
        d.pop("sweep", None)
        for key, value in zip(keys, values):
            section, _, name = key.rpartition(".")
            (d.setdefault(section, {}) if section else d)[name] = value
        sub = scene_from_dict(d, source=f"sweep {dict(zip(keys, values))}", text=scene.text)
        out.append((f"sweep_{n:03d}", sub, {f"sweep_{k}": v for k, v in zip(keys, values)}))
    return out


# ---- checkpointed runs in one process -----------------------------------------------------------

def _local_fingerprint(scene: Scene, size: int) -> str:
    # not runs: a later run may add piles
    text = result_key(scene, runs=False) + f"|shard={size}|format={ACCUMULATOR_FORMAT}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class PileCheckpoints:
    """A plain run's checkpoints: shards of `size` consecutive piles, each saved once solved and named
    by its pile range, under <output.dir>/<scene>.shards/local/. The fingerprint leaves out `runs`, so
    the same scene run again with more piles reuses every finished shard."""

    def __init__(self, folder: Path, scene: Scene, size: int):
        self.folder = Path(folder)
        self.size = size
        self.key = _local_fingerprint(scene, size)
        _claim_folder(self.folder, self.key, {"shard_piles": size, "scene_toml": scene_to_toml(scene)},
                      "these checkpoints were made for a different scene (or another --shard-piles, or by an older granwarp)")

    def path(self, lo: int, hi: int) -> Path:
        return self.folder / f"piles-{lo:08d}-{hi:08d}.pkl"

    def load(self, lo: int, hi: int, scene: Scene):
        p = self.path(lo, hi)
        if not p.exists():
            return None
        try:
            with open(p, "rb") as f:
                res = pickle.load(f)
        except Exception:   # a damaged shard is solved again
            return None
        res.scene = scene
        return res

    def save(self, lo: int, hi: int, res) -> None:
        with atomic_path(self.path(lo, hi)) as tmp:
            with open(tmp, "wb") as f:
                pickle.dump(res, f, protocol=pickle.HIGHEST_PROTOCOL)

    def finished(self) -> list[tuple[int, int]]:
        out = []
        for p in sorted(self.folder.glob("piles-*-*.pkl")):
            lo, hi = (int(x) for x in p.stem.split("-")[1:])
            out.append((lo, hi))
        return out


def default_shard_piles(scene: Scene) -> int:
    from ..workflows.simulate import workers_for

    workers = workers_for(scene, "cuda" if scene.backend == "cuda" else "cpu", None)
    return max(1, auto_batch(scene, workers) * workers)


def run_checkpointed(scene: Scene, *, folder: Path | None = None, shard_piles: int | None = None,
                     progress=None, log=print):
    """Run a scene in one process, shard by shard, saving each finished shard (PileCheckpoints); an
    interrupted run started again resumes from the finished shards. Returns (Result, checkpoints,
    number of shards that were loaded rather than solved). The merged result is the same as a run
    over the same shards without checkpoints."""
    size = shard_piles or default_shard_piles(scene)
    if size < 1:
        raise GranwarpError(f"--shard-piles: must be >= 1, got {size}")
    folder = folder or Path(scene.output_dir) / f"{scene.name}.shards" / "local"
    ck = PileCheckpoints(folder, scene, size)
    ranges = [(a, min(a + size, scene.runs)) for a in range(0, scene.runs, size)]
    keep = list(range(min(scene.network_piles, scene.runs)))
    total, loaded, t0 = None, 0, time.perf_counter()
    for i, (lo, hi) in enumerate(ranges):
        res = ck.load(lo, hi, scene)
        if res is not None:
            loaded += 1
        else:
            tick = None
            if progress is not None:
                tick = lambda done, _n, lo=lo: progress(lo * scene.rows + done, scene.runs * scene.rows)  # noqa: E731
            res = simulate(scene, piles=range(lo, hi), networks=[p for p in keep if lo <= p < hi],
                           progress=tick)
            ck.save(lo, hi, res)
            log(f"shard {i + 1}/{len(ranges)} (piles {lo}..{hi - 1}) saved, {time.perf_counter() - t0:.0f} s")
        if progress is not None:
            progress(hi * scene.rows, scene.runs * scene.rows)
        total = res if total is None else total.merge(res)
    return total, ck, loaded
