"""One small file of every kind granwarp writes, each written by the function its command calls:
a summary with every observable on and a stored network, its networks analysed again (`granwarp
analyse`), a summary of the re-angling rollover (its
diagnostics), a response, a comparison, a sweep (its root, one over a text key, and a sub-run's group as
a file of its own, written by the same writer) and an accuracy study."""

from pathlib import Path

import granwarp as gw

ALL = """name = "all"
rows = 12
runs = 2
[observables]
stress = true
window = 5
force_distribution = true
chains = true
fabric = true
network_piles = 1
"""
REANGLE = """name = "reangle"
rows = 12
runs = 2
[rollover]
reangle = 0.15
"""
RESPONSE = """name = "response"
rows = 12
runs = 2
[observables]
depths = [6, 12]
[response]
forces = [0.1, 1.0]
depth = 3
"""
KINDS = ("summary", "analysed", "reangle", "response", "compare", "sweep", "sweep_text", "sweep_group", "study")


def write_every_kind(folder: Path) -> dict[str, Path]:
    """kind -> the file written into `folder`."""
    import h5py

    from granwarp.engine.dataset import result_table
    from granwarp.engine.ray import sweep_scenes
    from granwarp.io.summary import write_sweep, write_table
    from granwarp.workflows.compare import compare
    from granwarp.workflows.study import accuracy_study, write_study

    folder = Path(folder)
    out = {k: folder / f"{k}.h5" for k in KINDS}
    res = gw.simulate(gw.parse_scene(ALL), workers=1)
    gw.write_summary(out["summary"], res)
    gw.write_summary(out["analysed"], gw.analyse(out["summary"], chain_factor=3.0, window=10))
    gw.write_summary(out["reangle"], gw.simulate(gw.parse_scene(REANGLE), workers=1))
    gw.write_response(out["response"], gw.simulate_response(gw.parse_scene(RESPONSE), workers=1))
    scene = gw.load_scene("compare-quick").with_overrides(rows=12, runs=2, workers=1)
    vec, _q, extra, coords, attrs = compare(scene)
    gw.write_summary(out["compare"], vec, extra=extra, extra_coords=coords, extra_attrs=attrs)
    write_sweep(out["sweep"], [("sweep_000", res, {"sweep_rows": 10}), ("sweep_001", res, {"sweep_rows": 12})])
    # a swept text key: its dimension an index, the text its label
    text = gw.parse_scene(ALL + '[sweep]\n"run.precision" = ["float64", "float32"]\n')
    write_sweep(out["sweep_text"], [(label, gw.simulate(sub, workers=1), p) for label, sub, p in sweep_scenes(text)])
    # a sub-run's group, as write_sweep writes it, at the root of a file of its own
    with h5py.File(out["sweep_group"], "w") as f:
        write_table(f, result_table(res, extra_attrs={"sweep_rows": 12}))
    # 100 rows: stress windows inside and outside the inner region, so every study observable
    study_scene = gw.load_scene("study-quick").with_overrides(rows=100, workers=1)
    study = accuracy_study(study_scene, sizes=(2, 4), tolerances=(1e-12, 1e-6))
    [out["study"], *_] = write_study(study, folder / "study", figure=False)[0]
    return out
