"""The MC ratio's standard error on the bottom row: the file's (delta method) against a bootstrap over
the per-pile stresses, window by window, for 64 piles of 24 rows with windows of one site (the scene of
tests/test_per_pile.py): `python benchmarks/mc_error_axis.py`. Near the axis, where the ratio is within
a few errors of its minimum 0, the linear delta method underestimates the error."""

import numpy as np

import granwarp as gw

scene = gw.parse_scene("""
name = "mc-axis"
rows = 24
runs = 64
seed = 7
[observables]
per_pile = true
stress = true
window = 1
""")
ds = gw.simulate(scene, workers=1).to_xarray()
at = np.searchsorted(ds["pile_window"].values, ds["window"].values)
sig = np.stack([ds[f"pile_sigma_{c}"].values[:, -1][:, at] for c in ("xx", "yy", "xy")], axis=-1)


def mc(s):
    m = s.mean(axis=0)
    return ((m[..., 0] - m[..., 1]) ** 2 + 4 * m[..., 2] ** 2) / (m[..., 0] + m[..., 1]) ** 2


with np.errstate(divide="ignore", invalid="ignore"):
    bs = gw.bootstrap(mc, sig, resamples=2000, seed=1)
print(" x    mc_ratio   file se   bootstrap se   ratio")
for i, x in enumerate(ds["window"].values):
    v, se = float(ds["mc_ratio"][-1, i]), float(ds["mc_ratio_se"][-1, i])
    if np.isfinite(v) and abs(x) <= 6:
        print(f"{x:4.0f}  {v:9.4f}  {se:8.4f}  {bs.se[i]:12.4f}  {bs.se[i] / se:6.2f}")
