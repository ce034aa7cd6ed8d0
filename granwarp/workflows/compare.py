"""`granwarp compare`: the vector model, the scalar q-model and the FPA wedge on the same lattice.

The vector and q models run on the same scene (same geometry, seed and random-field keys); the FPA wedge
is evaluated at the vector pile's measured angle of repose, scaled to carry the pile's weight; the BCC
and OSL closures are fitted to the lattice's stress profile. Everything goes into one HDF5 file: the
variables both models have along a `model` dimension ("vector", "q"), the vector model's own (stress,
widths) under their usual names, the wedge's with `fpa_`, and the fits as `bcc_*` and `osl_*`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..engine.dataset import result_coords
from ..observables import paper_observables
from ..scene import Scene
from ..stats.variables import Var
from .fpa import fit_bcc, fit_osl, wedge_for_lattice, wedge_mc
from .simulate import Result, simulate


def comparison_scenes(scene: Scene) -> tuple[Scene, Scene]:
    """The scene as the vector model with the observables the comparison needs, and its q-model twin."""
    vec = _paper_observables(replace(scene, model="vector"))
    q = _paper_observables(replace(vec, model="q", name=f"{scene.name}-q"))
    return vec, q


def _paper_observables(scene: Scene) -> Scene:
    """The scene with every one of the paper's observables (Observable.paper) that its model and
    geometry allow, the others as they were."""
    return scene.with_observables(**paper_observables(scene.model, scene.geometry))


def by_model(results: dict[str, Result]) -> tuple[dict[str, Var], dict[str, np.ndarray]]:
    """The results' variables along a `model` dimension (in the order given, `model_name` naming each), the first result's
    own ones beside them; coordinates whose values differ between the models (a pile's x) are joined,
    a model's value NaN (counts 0) where it has no site."""
    models = list(results)
    coords = {m: result_coords(r) for m, r in results.items()}
    found = {m: r.variables() for m, r in results.items()}
    first = found[models[0]]
    joined = {
        d: np.union1d(*[coords[m][d] for m in models])
        for d in coords[models[0]]
        if all(d in coords[m] for m in models)
        and not all(np.array_equal(coords[m][d], coords[models[0]][d]) for m in models)
    }

    def on_joined(m, var):
        data = np.asarray(var.data)
        for i, d in enumerate(var.dims):
            if d in joined:
                fill = 0 if data.dtype.kind in "iub" else np.nan
                full = np.full(data.shape[:i] + (len(joined[d]),) + data.shape[i + 1 :], fill, dtype=data.dtype)
                idx = np.searchsorted(joined[d], coords[m][d])
                full[(slice(None),) * i + (idx,)] = data
                data = full
        return data

    out = {}
    for name, var in first.items():
        # a bin's bounds are the coordinate's, the same for every model (CF bounds have no extra dimension)
        if not name.endswith("_bounds") and all(name in found[m] and found[m][name].dims == var.dims for m in models):
            data = np.stack([on_joined(m, found[m][name]) for m in models])
            out[name] = Var(("model", *var.dims), data, dict(var.attrs))
        elif any(d in joined for d in var.dims):
            out[name] = Var(var.dims, on_joined(models[0], var), dict(var.attrs))
    # the model dimension is an index; its names are a label (CF keeps coordinate variables numeric)
    out["model_name"] = Var(("model",), np.array(models))
    return out, {**joined, "model": np.arange(len(models))}


def principal_angle_deg(sxx, syy, sxy) -> np.ndarray:
    """Angle of the major principal stress axis from the vertical, in degrees (y up)."""
    return np.degrees(0.5 * np.arctan2(2 * sxy, syy - sxx))


def compare(scene: Scene, progress=None) -> tuple[Result, Result, dict[str, Var], dict[str, np.ndarray], dict]:
    vec_scene, q_scene = comparison_scenes(scene)
    vec = simulate(vec_scene, progress=progress)
    q = simulate(q_scene, progress=progress)
    extra, coords = by_model({"vector": vec, "q": q})
    attrs = {}
    if vec.stats("stress") is not None and vec.stats("widths") is not None:
        v = vec.variables()
        x = vec.stats("stress").x
        d = -1
        syy, sxx, sxy = v["sigma_yy"].data[d], v["sigma_xx"].data[d], v["sigma_xy"].data[d]
        alpha = math.radians(vec.alpha_deg)
        depth = vec_scene.measured_depths[d]
        integral = float(np.nansum(syy) * vec_scene.option("window"))
        fyy, fxx, fxy = wedge_for_lattice(x, depth, vec_scene.theta_mean, alpha, integral)
        H = depth * math.tan(vec_scene.theta_mean) / 2
        W = ("window",)
        extra["fpa_sigma_yy"] = Var(W, fyy)
        extra["fpa_sigma_xx"] = Var(W, fxx)
        extra["fpa_sigma_xy"] = Var(W, fxy)
        extra["fpa_mc_ratio"] = Var(W, wedge_mc(x, H, alpha))
        extra["fpa_principal_angle_deg"] = Var(W, principal_angle_deg(fxx, fyy, fxy))
        extra["principal_angle_deg"] = Var(
            W,
            principal_angle_deg(sxx, syy, sxy),
        )
        ok = np.isfinite(v["stress_ratio"].data[d]) & (syy > 0)
        se = v["sigma_xx_se"].data[d][ok]
        se = se if np.all(se > 0) else None
        bcc = fit_bcc(sxx[ok], syy[ok], se)
        osl = fit_osl(sxx[ok], syy[ok], sxy[ok], se)
        for fit in (bcc, osl):
            key = fit.name.lower()
            for cname, value in fit.constants.items():
                extra[f"{key}_{cname}"] = Var((), np.float64(value))
            extra[f"{key}_rms_residual"] = Var(
                (),
                np.float64(fit.rms_residual),
            )
            extra[f"{key}_chi2_per_dof"] = Var(
                (),
                np.float64(fit.chi2_per_dof),
            )
        attrs["fpa_phi_deg"] = np.float64(vec.alpha_deg)
        attrs["fpa_depth_rows"] = np.int64(depth)
    attrs["comparison"] = (
        "vector model and q-model along the model dimension (the variables both have), the "
        "vector model's own variables, FPA wedge (fpa_ prefix), closure fits (bcc_, osl_ prefixes)"
    )
    attrs["granwarp_file"] = "compare"
    return vec, q, extra, coords, attrs
