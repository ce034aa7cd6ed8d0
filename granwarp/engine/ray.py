"""Ensembles beyond one machine, on Ray: shards of piles as tasks, checkpoints, resume, sweeps.

A scene's piles are split into shards of consecutive pile indices (by default one batch each); each
shard runs as a Ray task (one GPU per task on the cuda backend) and returns its mergeable accumulators;
the driver merges them in shard order. Piles are pure functions of (seed, pile index), so the merged
result equals a single-process run of the scene (exactly per pile; the ensemble sums to round-off).

Checkpoints: every finished shard is saved atomically under <output>/<scene>.shards/ together with a
fingerprint of the scene and the shard layout; the same command started again loads the finished
shards and runs only the rest; a changed scene is refused. Once the summary is written, the shards are
removed, and the folders with them where granwarp made them and they hold nothing else
(checkpoints.py).
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from pathlib import Path

from ..core.errors import GranwarpError
from ..scene import Scene, scene_from_dict, scene_to_dict, sweep_name
from .checkpoints import ACCUMULATOR_FORMAT, Checkpoints, fingerprint
from .ensemble import Result, auto_batch, run_shard, shard_expected

__all__ = ["ACCUMULATOR_FORMAT", "Checkpoints", "fingerprint", "ray_shards", "run_on_ray", "sweep_scenes"]

RAY_HINT = "--ray needs Ray: pip install 'granwarp[ray]' (or pip install 'ray[default]')"


def _ray():
    try:
        import ray
    except ImportError:
        raise GranwarpError(RAY_HINT) from None
    return ray


def ray_shards(scene: Scene, shards: int | None = None) -> list[tuple[int, int]]:
    n = scene.runs
    if shards is None:
        size = auto_batch(scene)
    else:
        if shards < 1:
            raise GranwarpError(f"--shards: must be >= 1, got {shards}")
        size = math.ceil(n / min(shards, n))
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def check_address(address: str, timeout: float = 5.0) -> None:
    """A cluster's address answers (Ray itself retries a dead one for minutes before it gives up)."""
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise GranwarpError(f"--ray-address: {address!r} is not HOST:PORT (or ray://HOST:PORT, or 'auto')")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise GranwarpError(
            f"--ray-address: nothing answers at {hostport} ({e.strerror or e}); start the "
            f"cluster's head (`ray start --head`) or leave out --ray-address for a local Ray"
        ) from None


def _run_shard(scene: Scene, lo: int, hi: int):
    res = run_shard(scene, lo, hi)
    return res, {"host": socket.gethostname(), "pid": os.getpid(), "piles": [lo, hi]}


def run_on_ray(
    scenes: list[tuple[str, Scene]],
    *,
    address: str | None = None,
    shards: int | None = None,
    checkpoint_root: Path | None = None,
    log=print,
    stop_after: int | None = None,
    num_cpus: int | None = None,
):
    """Run every (label, scene) as shards on Ray; returns [(label, Result, provenance)] in order.

    stop_after: stop (as if killed) once this many new shards have been saved (for tests of resume).
    """
    ray = _ray()
    if address:
        check_address(address)
    # the checkpoint folders are claimed first: another run's checkpoints are refused before Ray starts
    claimed = []
    for label, scene in scenes:
        ranges = ray_shards(scene, shards)
        folder = (checkpoint_root or Path(scene.output_dir)) / f"{scene.name}.shards" / label
        expected = lambda lo, hi, scene=scene: shard_expected(scene, scene.plan(), lo, hi, provenance=True)  # noqa: E731
        claimed.append((label, scene, ranges, Checkpoints(folder, scene, ranges, expected)))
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
        done = {}
        for i in range(len(ranges)):
            shard = ck.load(i, warn=log)
            if shard is not None:
                done[i] = (Result.from_shard(scene, shard), shard.provenance)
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
        try:
            payload = ray.get(ref)
        except Exception as e:
            # a shard's own error (a row that did not converge, ...) reaches the driver wrapped in Ray's
            cause = getattr(e, "cause", e)
            if not isinstance(cause, GranwarpError):
                raise
            for r in pending:
                ray.cancel(r, force=True)
            raise cause from None
        ck.save(i, *payload)
        done[i] = payload
        saved += 1
        log(
            f"{label}: shard {i + 1}/{len(ranges)} (piles {ranges[i][0]}..{ranges[i][1] - 1}) on "
            f"{payload[1]['host']} pid {payload[1]['pid']}, {time.perf_counter() - t0:.1f} s"
        )
        if stop_after is not None and saved >= stop_after:
            for r in pending:
                ray.cancel(r, force=True)
            raise KeyboardInterrupt(f"stopped after {saved} shards (stop_after)")
    out = []
    for label, _scene, ranges, ck, done in plans:
        total = None
        for i in range(len(ranges)):
            res = done[i][0]
            total = res if total is None else total.merge(res)
        workers = sorted({f"{done[i][1]['host']}:{done[i][1]['pid']}" for i in done})
        prov = {
            "ray_address": address or "local",
            "ray_shards": json.dumps(ranges),
            "ray_workers": ", ".join(workers),
            "ray_checkpoints": str(ck.folder),
        }
        out.append((label, total, prov, ck))
    return out


# ---- sweeps ------------------------------------------------------------------------------------


def sweep_scenes(scene: Scene) -> list[tuple[str, Scene, dict]]:
    """Every combination of the scene's [sweep] values, in the order of itertools.product over its keys
    as the scene gives them, as (group name, sub-scene, {sweep_name(key): value})."""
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
        out.append((f"sweep_{n:03d}", sub, {sweep_name(k): v for k, v in zip(keys, values)}))
    return out
