"""Bytes per pile that `observables.per_pile = true` adds to a summary file (gzip-compressed as written)
and to a run's memory (uncompressed, observables.piles.pile_bytes), for a 400-row pile with the stress
and force distribution at two depths (windows of 20 sites): `python benchmarks/per_pile_bytes.py`."""

import sys
import tempfile
from pathlib import Path

import granwarp as gw
from granwarp.observables.piles import pile_bytes

RUNS = int(sys.argv[1]) if len(sys.argv) > 1 else 64
TEXT = f"""name = "bytes"
rows = 400
runs = {RUNS}
[observables]
stress = true
force_distribution = true
depths = [200, 400]
per_pile = PER_PILE
"""

with tempfile.TemporaryDirectory() as tmp:
    size = {}
    for on in ("false", "true"):
        res = gw.simulate(gw.parse_scene(TEXT.replace("PER_PILE", on)), workers=1)
        size[on] = gw.write_summary(Path(tmp) / f"{on}.h5", res).stat().st_size
    table = res.stats("piles")
    windows = table.n_windows
    print(f"{RUNS} piles: file {size['false']} B without, {size['true']} B with per-pile tables")
    print(
        f"file: {(size['true'] - size['false']) / RUNS:.0f} B per pile (gzip); memory: "
        f"{pile_bytes(res.scene.plan(), 400, 2, windows)} B per pile ({windows} windows)"
    )
