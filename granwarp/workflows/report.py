"""`granwarp report`: figures in the manner of the paper from an HDF5 summary.

Each figure is drawn only when the summary holds what it needs; matplotlib is an optional extra
(`pip install 'granwarp[plot]'`). Every figure file (PNG, PDF or SVG) is written atomically.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..core import plotting
from ..core.errors import GranwarpError
from ..core.text import SHOWN, cut, line
from ..io.summary import legacy_pf, load_summary
from ..io.sweep_grid import swept_values
from ..observables import REGISTRY, mohr_coulomb
from ..observables.piles import SUM_NAMES, tail_slope
from ..scene import MAX_SWEEP_RUNS
from ..stats.resample import bootstrap, jackknife

__all__ = ["compare_report", "errors_over_piles", "figures", "legacy_pf", "load_summary", "report"]


def figures() -> list:
    """(figure function, the variables it needs) of every registered observable, in registry order."""
    return [f for o in REGISTRY for f in o.figures()]


KINDS = ("summary", "sweep", "response", "study", "compare")


def file_kind(attrs: dict, v: dict) -> str:
    """Which command wrote a granwarp file: its `granwarp_file` attribute, else what it holds."""
    if attrs.get("granwarp_file") in KINDS:
        return attrs["granwarp_file"]
    if "sweep_groups" in attrs:
        return "sweep"
    if "comparison" in attrs:
        return "compare"
    if "response_forces" in attrs or "response_fy" in v:
        return "response"
    if "float32_speedup" in attrs:
        return "study"
    return "summary"


def errors_over_piles(v: dict, attrs: dict) -> dict:
    """The variables with the errors that the delta method or a count cannot give replaced by resampling
    the file's per-pile tables (observables.per_pile), where it has them: the tail slope's (s / sqrt(n)
    takes the sites of a pile as independent; a jackknife over piles) and the MC ratio's (linear in the
    mean stresses, it fails near the ratio's minimum 0 on the axis; a bootstrap over piles). Without
    the tables, v as it is."""
    out = dict(v)
    n = np.shape(v["pile"])[0] if "pile" in v else 0
    if n >= 2 and all(k in v for k in ("pile_v_histogram", "v_scale", "tail_slope", *(f"pile_{s}" for s in SUM_NAMES))):
        out["tail_slope_se"] = _tail_jackknife(v, attrs)
        out["tail_slope_se_over_piles"] = np.int64(n)
    if n >= 2 and all(k in v for k in ("pile_sigma_xx", "pile_sigma_yy", "pile_sigma_xy", "mc_ratio_se", "window")):
        out["mc_ratio_se"] = _mc_bootstrap(v)
        out["mc_ratio_se_over_piles"] = np.int64(n)
    return out if len(out) > len(v) else v


def _tail_jackknife(v: dict, attrs: dict) -> np.ndarray:
    import tomllib

    scene = tomllib.loads(str(attrs["scene_toml"]))
    f0 = float(scene["observables"]["tail_from"])
    weight = float(scene.get("weight", 1.0)) if scene.get("effects", {}).get("weight", True) else 0.0
    sums = np.stack([np.asarray(v[f"pile_{n}"], dtype=np.float64) for n in SUM_NAMES], axis=-1)
    hist = np.asarray(v["pile_v_histogram"])
    scale = np.asarray(v["v_scale"], dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return jackknife(lambda h, m: tail_slope(h, m, scale, weight, f0), hist, sums, groups=min(len(hist), 200)).se


def _mc_bootstrap(v: dict) -> np.ndarray:
    at = np.searchsorted(np.asarray(v["pile_window"]), np.asarray(v["window"]))
    sig = np.stack([np.asarray(v[f"pile_sigma_{c}"], dtype=np.float64)[..., at] for c in ("xx", "yy", "xy")], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        se = bootstrap(lambda s: mohr_coulomb(s.mean(axis=0)), sig, resamples=500, seed=0).se
    return np.where(np.isnan(v["mc_ratio_se"]), np.nan, se)


def _draw(figures, summary, out: Path, fmt: str, where) -> tuple[list[Path], list[str]]:
    v, attrs = errors_over_piles(summary["vars"], summary["attrs"]), summary["attrs"]
    todo = [(fig, needs) for fig, needs in figures if all(n in v for n in needs)]
    skipped = [fig.__name__[4:] for fig, needs in figures if (fig, needs) not in todo]
    if not todo:
        return [], skipped
    plt = plotting.pyplot()
    plotting.figure_dir(out)
    written = []
    for fig, _ in todo:
        with _drawing(where, fig.__name__[4:], written):
            written.append(fig(plt, v, attrs, out, fmt))
        plt.close("all")
    return written, skipped


# what a figure meets in a file it does not fit (a variable missing, of another shape or type): the
# file's fault, said in one line, never a traceback
DATA_ERRORS = (KeyError, IndexError, ValueError, TypeError, AttributeError, ZeroDivisionError, OverflowError)


@contextmanager
def _drawing(where, figure: str, written: list):
    """Drawing `figure` from the file `where`: a GranwarpError, or an error of the file's data, becomes one
    GranwarpError naming the file, the figure and what is wrong (and the figures drawn before it)."""
    try:
        yield
    except (GranwarpError, *DATA_ERRORS) as e:
        if isinstance(e, GranwarpError) and str(e).startswith(str(where)):
            raise
        n = len(written)
        done = (
            f"; {n} figure{'s' * (n > 1)} drawn before it {'are' if n > 1 else 'is'} in {written[0].parent}"
            if n
            else ""
        )
        raise GranwarpError(f"{where}: cannot draw {figure}: {_what(e)}{done}") from None


def _what(e: Exception) -> str:
    if isinstance(e, GranwarpError):
        return line(e, 2 * SHOWN)
    if isinstance(e, KeyError):
        return f"the file has no {cut(e.args[0] if e.args else '')!r}, which it needs"
    return f"the file's data do not fit it ({type(e).__name__}: {line(e)})"


def report(path, out_dir=None, fmt: str = "png") -> tuple[list[Path], list[str]]:
    """Draw every figure the file at `path` supports into out_dir (default: <stem>-report beside it), as
    PNG, PDF or SVG (`fmt`):
    a summary's figures, each sub-run's of a sweep (in a folder per sub-run, sweep_000, sweep_001, ...
    by its place in the sweep: no name read from the file is a path), a response's, a study's or
    a comparison's. Returns (written files, names of figures skipped for lack of data); a file with
    nothing to draw is a GranwarpError, and no folder is made; so is a file whose data a figure cannot
    use, in one line naming the file and the figure."""
    plotting.check_format(fmt)
    summary = load_summary(path)
    out = Path(out_dir) if out_dir is not None else plotting.figure_folder(path)
    kind = file_kind(summary["attrs"], summary["vars"])
    if kind == "sweep":
        written, skipped = _draw_sweep(path, summary, out, fmt)
    elif kind == "response":
        from .response import response_figure

        plotting.pyplot()
        with _drawing(path, "response", []):
            written, skipped = [response_figure(path, out / "response.png", fmt)], []
    elif kind == "study":
        from .study import load_study, study_figure

        plotting.pyplot()
        with _drawing(path, "accuracy", []):
            st = load_study(summary["vars"], summary["attrs"])
            written, skipped = [study_figure(st, out / "accuracy.png", fmt)], []
    else:
        written, skipped = _draw(COMPARE_FIGURES if kind == "compare" else figures(), summary, out, fmt, path)
    if not written:
        raise GranwarpError(
            f"{path}: a {kind} file with nothing granwarp report can draw (it draws the files of "
            f"simulate, sweeps, response, study and compare; skipped for lack of data: "
            f"{', '.join(skipped) or 'everything'})"
        )
    return written, skipped


def sub_run_folder(index: int) -> str:
    """The folder of a sweep's sub-run `index` among the figures: its place in the sweep, as granwarp names
    its groups (the names a file gives its groups are never used as paths)."""
    return f"sweep_{index:03d}"


def _draw_sweep(path, summary, out: Path, fmt: str) -> tuple[list[Path], list[str]]:
    names = summary["attrs"].get("sweep_groups", "").split(", ")
    if len(names) > MAX_SWEEP_RUNS:
        raise GranwarpError(f"{path}: names {len(names)} sweep groups; a granwarp sweep has at most {MAX_SWEEP_RUNS}")
    groups = [load_summary(path, name) for name in names]
    written, skipped = [], []
    for i, g in enumerate(groups):
        folder = sub_run_folder(i)
        w, s = _draw(figures(), g, out / folder, fmt, f"{path}, group {cut(names[i])!r}")
        written += w
        skipped += [f"{folder}/{n}" for n in s]
    if all("lambda" in g["vars"] for g in groups):
        with _drawing(path, "sweep", written):
            written.append(fig_sweep(plotting.pyplot(), summary, groups, out, fmt))
    return written, skipped


def fig_sweep(plt, root: dict, groups: list[dict], out: Path, fmt: str = "png") -> Path:
    """sweep.png: lambda and the angle of repose of every sub-run against the swept values."""
    swept = [swept_values(g["attrs"]) for g in groups]
    labels = [", ".join(f"{cut(k.removeprefix('sweep_'))} = {_text(v)}" for k, v in p.items()) for p in swept]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    at = np.arange(len(groups))
    for ax, name, lab in ((a, "lambda", r"$\lambda$ at the bottom row"), (b, "alpha_deg", "angle of repose (deg)")):
        if all(name in g["vars"] for g in groups):
            ax.errorbar(
                at,
                [float(g["vars"][name]) for g in groups],
                yerr=[float(g["vars"].get(name + "_se", np.nan)) for g in groups],
                fmt="o",
                capsize=3,
            )
        ax.set_xticks(at, labels, rotation=30, ha="right", fontsize=8)
        ax.set_xlabel("sub-run")
        ax.set_ylabel(lab)
    fig.suptitle(f"sweep of scene {cut(root['attrs']['scene_name'])}: {len(groups)} sub-runs")
    plotting.figure_dir(out)
    return plotting.save(fig, out / "sweep.png", fmt)


def _text(value) -> str:
    return cut(value) if isinstance(value, (bytes, str)) else f"{value:g}" if isinstance(value, float) else cut(value)


def _model(v: dict, name: str) -> int | None:
    """The index of model `name` along a comparison's model dimension (None: the file has none)."""
    models = [m.decode() if isinstance(m, bytes) else str(m) for m in v.get("model_name", v.get("model", []))]
    return models.index(name) if name in models else None


# ---- granwarp compare --------------------------------------------------------------------------


def fig_compare_stress(plt, v, attrs, out: Path, fmt="png"):
    x, d = v["window"], len(v["depth"]) - 1
    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 4.8))
    a.errorbar(x, v["sigma_yy"][d], yerr=v["sigma_yy_se"][d], fmt="o", ms=3, capsize=2, label=r"lattice $\sigma_{yy}$")
    a.plot(x, v["fpa_sigma_yy"], "k-", label=rf"FPA $\sigma_{{yy}}$, $\phi$ = {float(attrs['fpa_phi_deg']):.1f} deg")
    qi = _model(v, "q")
    if qi is not None and np.ndim(v.get("floor_fy")) == 2:
        # the q-model's floor on the joined x: NaN where its pile has no site
        qx, qy = v["x"], v["floor_fy"][qi]
        qx, qy = qx[np.isfinite(qy)], qy[np.isfinite(qy)]
        n = float(np.diff(x[:2])[0]) if len(x) > 1 else 1.0
        # q-model mean load per site, in windows like the lattice's stress
        w = np.floor((qx + n / 2) / n)
        uw = np.unique(w)
        qm = np.array([qy[w == u].sum() / n for u in uw])
        a.plot(uw * n, qm, "s-", ms=3, color="C2", label="q-model mean load per site")
    a.set_xlabel("x (grain diameters)")
    a.set_ylabel("W per grain")
    a.set_title(r"(a) vertical stress across the base")
    a.legend(fontsize=8)
    ratio, rse = v["stress_ratio"][d], v["stress_ratio_se"][d]
    b.errorbar(x, ratio, yerr=rse, fmt="o", ms=3, capsize=2, label="lattice")
    with np.errstate(invalid="ignore", divide="ignore"):
        b.plot(x, v["fpa_sigma_xx"] / v["fpa_sigma_yy"], "k-", label="FPA")
        syy, sxy = v["sigma_yy"][d], v["sigma_xy"][d]
        b.plot(
            x,
            np.where(np.isfinite(ratio), float(v["bcc_c0_squared"]), np.nan),
            "--",
            color="C1",
            label=f"BCC fit (rms misfit {100 * float(v['bcc_rms_residual']):.1f}%)",
        )
        b.plot(
            x,
            np.where(np.isfinite(ratio), float(v["osl_k1"]) + float(v["osl_k2"]) * np.abs(sxy) / syy, np.nan),
            ":",
            color="C3",
            label=f"OSL fit (rms misfit {100 * float(v['osl_rms_residual']):.1f}%)",
        )
    b.set_ylim(0, max(2.0, np.nanmax(ratio) * 1.1))
    b.set_xlabel("x (grain diameters)")
    b.set_ylabel(r"$\sigma_{xx}/\sigma_{yy}$")
    b.set_title("(b) stress ratio: lattice, FPA and fitted closures")
    b.legend(fontsize=8)
    fig.suptitle(f"vector lattice vs FPA vs q-model: {plotting.title(attrs)}")
    return plotting.save(fig, out / "compare_stress.png", fmt)


def fig_compare_mc(plt, v, attrs, out: Path, fmt="png"):
    x, d = v["window"], len(v["depth"]) - 1
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.errorbar(x, v["mc_ratio"][d], yerr=v["mc_ratio_se"][d], fmt="o", ms=3, capsize=2, label="lattice")
    ax.plot(x, v["fpa_mc_ratio"], "k-", label="FPA wedge")
    s2 = math.sin(math.radians(float(attrs["fpa_phi_deg"]))) ** 2
    ax.axhline(s2, color="gray", ls="--", label=rf"$\sin^2\alpha$ = {s2:.3f}")
    ax.set_xlabel("x (grain diameters)")
    ax.set_ylabel("Mohr-Coulomb ratio")
    ax.set_title(
        rf"MC ratio: the lattice exceeds $\sin^2\alpha$, FPA saturates it outside" f"\n{plotting.title(attrs)}"
    )
    ax.legend()
    return plotting.save(fig, out / "compare_mc.png", fmt)


def fig_compare_pf(plt, v, attrs, out: Path, fmt="png"):
    d = len(v["depth"]) - 1
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    f = v["f_linear"]
    fexp = np.linspace(1e-3, f.max(), 300)
    for model, lab, col in (("vector", "vector model", "C0"), ("q", "q-model", "C2")):
        i = _model(v, model)
        P, se = v["pf_linear"][i, d], v["pf_linear_se"][i, d]
        ok = P > 0
        plotting.log_errorbar(a, f[ok], P[ok], se[ok], fmt="o-", ms=3, capsize=2, color=col, label=lab)
        Pl = v["pf_log"][i, d]
        b.plot(v["f_log"][Pl > 0], Pl[Pl > 0], "o-", ms=3, color=col, label=lab)
    for ax in (a, b):
        ax.plot(fexp, 4 * fexp * np.exp(-2 * fexp), "k:", label=r"$4 f e^{-2f}$")
        ax.set_yscale("log")
        ax.set_xlabel(r"$f = V / \langle V \rangle$")
        ax.set_ylabel("$P(f)$")
        ax.legend(fontsize=8)
    b.set_xscale("log")
    a.set_title(f"(a) the tail, depth {int(v['depth'][d])}")
    # in lines no wider than the panel: on one line the q-model's note runs past it
    small = "arching (vector model);\n" + (
        r"the q-model follows $4 f e^{-2f} \to 0$"
        if 'geometry = "layer"' in str(attrs.get("scene_toml", ""))
        else "the q-model's pile mixes loads of different means\n"
        r"(triangular profile), so its $P(f \to 0) \neq 0$"
    )
    b.set_title(f"(b) small $f$: {small}", fontsize=9)
    fig.suptitle(plotting.title(attrs))
    fig.tight_layout()
    return plotting.save(fig, out / "compare_pf.png", fmt)


COMPARE_FIGURES = [
    (fig_compare_stress, ("sigma_yy", "fpa_sigma_yy", "bcc_c0_squared", "osl_k1")),
    (fig_compare_mc, ("mc_ratio", "fpa_mc_ratio")),
    (fig_compare_pf, ("pf_linear", "model")),
]


def compare_report(path, out_dir=None, fmt="png") -> tuple[list[Path], list[str]]:
    """The comparison figures of a `granwarp compare` file (report draws the same)."""
    return report(path, out_dir, fmt)
