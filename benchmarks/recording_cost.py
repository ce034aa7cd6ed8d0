"""What a recording costs: the default scene (pile-400) with and without its one-pile recording.

    python benchmarks/recording_cost.py [--repeats 5]

Prints the recording's size and chunks, without and with its detail ([recording] detail: grains, bonds,
pushes, rolled grains), then, as medians: the simulation's wall time, the seconds spent recording, and
the wall time of the whole `granwarp simulate` command with --record and --no-record (fresh processes,
kernels cached).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from rerun.chunk import RrdReader

import granwarp as gw
from granwarp.io.recording import Recorder


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--scene", default="pile-400")
    a = ap.parse_args()
    scene = gw.load_scene(a.scene)
    gw.simulate(scene, runs=1)
    rec_s = []
    with tempfile.TemporaryDirectory() as d:
        for detail in (False, True):
            path = os.path.join(d, f"size-{detail}.rrd")
            rec = Recorder(scene, path, piles=[0], detail=detail)
            rec.finish(gw.simulate(scene.with_overrides(runs=1), recorder=rec))
            chunks = sum(1 for _ in RrdReader(path).stream())
            print(f"recording, detail={detail!s:5}: {os.path.getsize(path) / 1e6:6.3f} MB, {chunks} chunks")
        for _ in range(a.repeats):
            rec = Recorder(scene, os.path.join(d, "r.rrd"), piles=[0])
            res = gw.simulate(scene, recorder=rec)
            t0 = time.perf_counter()
            rec.finish(res)
            rec.seconds += time.perf_counter() - t0
            rec_s.append(rec.seconds)
        bare = [gw.simulate(scene).wall_time for _ in range(a.repeats)]
        cli = {}
        for flag in ("--record", "--no-record"):
            times = []
            for _ in range(a.repeats):
                t0 = time.perf_counter()
                subprocess.run(
                    [sys.executable, "-m", "granwarp.cli.main", "simulate", a.scene, "--out", d, "-q", flag],
                    check=True,
                    capture_output=True,
                )
                times.append(time.perf_counter() - t0)
            cli[flag] = statistics.median(times)
    m = statistics.median
    print(f"# {a.scene}: {scene.runs} piles x {scene.rows} rows, one pile recorded; medians of {a.repeats}")
    print(f"simulation without recording      {m(bare):8.3f} s")
    print(f"recording (init, rows, finish)    {m(rec_s):8.3f} s  = {m(rec_s) / m(bare):.2f} x the simulation")
    print(f"granwarp simulate --no-record     {cli['--no-record']:8.3f} s")
    print(
        f"granwarp simulate --record        {cli['--record']:8.3f} s  "
        f"(recording = {m(rec_s) / cli['--record']:.2f} of the command's wall time)"
    )


if __name__ == "__main__":
    main()
