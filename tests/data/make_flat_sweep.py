"""Writes tests/data/flat-sweep.h5.gz, a sweep in granwarp's flat layout (a `sweep` dimension at the
root with `sweep_group` and one coordinate per swept key along it; each group's swept values in
attributes named with the key's dots, `sweep_angles.max_deg`), as granwarp at commit 9e1b67d writes it.
Run with that commit's package installed, from the repository root; tests/test_sweep_grid.py reads it."""

import gzip
import shutil
import tempfile
from pathlib import Path

import granwarp as gw
from granwarp.engine.ray import sweep_scenes
from granwarp.io.summary import write_sweep

s = gw.parse_scene('name = "legacy"\nrows = 6\nruns = 2\n[sweep]\nseed = [1, 2, 3]\n"angles.max_deg" = [50.0, 60.0]\n')
runs = [(label, gw.simulate(sub), p) for label, sub, p in sweep_scenes(s)]
with tempfile.TemporaryDirectory() as tmp:
    path = write_sweep(Path(tmp) / "legacy-sweep.h5", runs, command_line="granwarp simulate legacy.toml")
    with open(path, "rb") as src, gzip.GzipFile("tests/data/flat-sweep.h5.gz", "wb", mtime=0) as out:
        shutil.copyfileobj(src, out)
