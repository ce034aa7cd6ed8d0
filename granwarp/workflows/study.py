"""What accuracy costs in time: `granwarp study accuracy` and runs to a target error.

`target_run` runs batches of piles until an observable's relative standard error is below a target
(or a budget of piles or seconds runs out); `accuracy_study` measures, for a scene, the error that
each knob buys and its cost: ensemble size, precision, fixpoint tolerance and pile depth.

Scalar observables (each a value and its standard error from a Result):
    lambda        lambda at the bottom row
    sigma_yy      mean sigma_yy over the inner windows of the deepest measured row (needs stress)
    mc_outer      mean Mohr-Coulomb ratio over the outer windows (needs stress and widths)
    tail_slope    P(f) tail slope at the deepest measured row (needs force_distribution)
    v_mean        mean load <V> of the inner sites (needs force_distribution)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core import plotting
from ..core.errors import GranwarpError
from ..io.summary import write_datasets
from ..scene import Scene, scene_to_toml
from ..stats.variables import Var
from .simulate import Result, auto_batch, simulate

OBSERVABLES = ("lambda", "sigma_yy", "mc_outer", "tail_slope", "v_mean")


def scalar(result: Result, name: str) -> tuple[float, float]:
    """(value, standard error) of a scalar observable; see the module docstring."""
    s = result.scene
    if name == "lambda":
        if result.stats("widths") is None:
            raise GranwarpError("observable 'lambda' needs observables.widths (a pile)")
        return result.stats("widths").lambda_
    if name in ("sigma_yy", "mc_outer"):
        st = result.stats("stress")
        if st is None:
            raise GranwarpError(f"observable {name!r} needs observables.stress = true")
        depth = s.measured_depths[-1]
        x = st.x
        m = st.m.mean()[-1]
        cov = st.m.cov_of_mean()[-1]
        if name == "sigma_yy":
            sel = np.abs(x) <= depth / 2 - s.option("window")
            if not sel.any():
                raise GranwarpError("observable 'sigma_yy': no window lies inside the inner region")
            # the mean over windows is linear in the window means: its variance sums their covariances
            # only where the windows' own errors are known; windows are treated as independent here
            vals, var = m[sel, 1], np.diagonal(cov[sel], axis1=-2, axis2=-1)[:, 1]
            return float(vals.mean()), float(math.sqrt(var.sum()) / sel.sum())
        mc, mc_se = st.mc()
        sel = (np.abs(x) >= depth / 2 + s.option("window")) & np.isfinite(mc[-1])
        if not sel.any():
            raise GranwarpError("observable 'mc_outer': no window lies in the outer region")
        return float(mc[-1][sel].mean()), float(math.sqrt(np.sum(mc_se[-1][sel] ** 2)) / sel.sum())
    if name in ("tail_slope", "v_mean"):
        forces = result.stats("forces")
        if forces is None:
            raise GranwarpError(f"observable {name!r} needs observables.force_distribution = true")
        if name == "tail_slope":
            sl, se, _ = forces.tail_slope()
            return float(sl[-1]), float(se[-1])
        m, se = forces.mean_v()
        return float(m[-1]), float(se[-1])
    raise GranwarpError(f"--observable: {name!r} is not one of {', '.join(OBSERVABLES)}")


@dataclass
class TargetRun:
    result: Result
    observable: str
    value: float
    stderr: float
    reached: bool
    reason: str
    history: list = field(default_factory=list)  # (piles, value, stderr, seconds)


def check_target_options(target: float, observable: str, max_piles: int, max_seconds: float) -> None:
    """target_run's options, checked before any work (the CLI checks them before the output's): a
    GranwarpError naming the first bad one."""
    if not (0 < target < 1):
        raise GranwarpError(f"--target-error: must be between 0 and 1 (a relative error), got {target!r}")
    if observable not in OBSERVABLES:
        raise GranwarpError(f"--observable: {observable!r} is not one of {', '.join(OBSERVABLES)}")
    if not (isinstance(max_piles, int) and max_piles >= 1):
        raise GranwarpError(f"--max-piles: must be an integer >= 1, got {max_piles!r}")
    if not (max_seconds > 0):  # also refuses nan
        raise GranwarpError(f"--max-seconds: must be a number of seconds > 0 (or inf), got {max_seconds!r}")


def target_run(
    scene: Scene,
    target: float,
    observable: str,
    *,
    max_piles: int = 100_000,
    max_seconds: float = math.inf,
    batch: int | None = None,
    progress=None,
) -> TargetRun:
    """Run batches of piles 0, 1, 2, ... until the observable's relative standard error is below
    `target`; the result is the same as a fixed run of that many piles with the same batch size."""
    check_target_options(target, observable, max_piles, max_seconds)
    b = batch or auto_batch(scene)
    scene = replace(scene, batch=b)
    total = None
    t0 = time.perf_counter()
    history = []
    start = 0
    while True:
        stop = min(start + b, max_piles)
        # the scene's network piles are its first piles, kept from the batch that holds them only
        part = simulate(
            scene,
            piles=range(start, stop),
            workers=1,
            networks=[p for p in range(scene.network_piles) if start <= p < stop],
        )
        total = part if total is None else total.merge(part)
        start = stop
        value, se = scalar(total, observable)
        rel = abs(se / value) if value else math.inf
        elapsed = time.perf_counter() - t0
        history.append((total.n_piles, value, se, elapsed))
        if progress:
            progress(total.n_piles, rel)
        if total.n_piles >= 2 and rel < target:
            return TargetRun(
                total,
                observable,
                value,
                se,
                True,
                f"relative error {rel:.3g} < {target:g} after {total.n_piles} piles",
                history,
            )
        if start >= max_piles:
            return TargetRun(
                total,
                observable,
                value,
                se,
                False,
                f"budget of {max_piles} piles spent with relative error {rel:.3g} (target {target:g})",
                history,
            )
        if elapsed >= max_seconds:
            return TargetRun(
                total,
                observable,
                value,
                se,
                False,
                f"time budget of {max_seconds:g} s spent after {total.n_piles} piles with relative "
                f"error {rel:.3g} (target {target:g})",
                history,
            )


# ---- the study ---------------------------------------------------------------------------------


@dataclass
class Study:
    scene: Scene
    observables: list[str]
    sizes: list[dict]  # piles, seconds, and per observable value and stderr
    precision: dict  # float32 against float64 on the same piles
    tolerance: list[dict]  # per tolerance: iterations, seconds, deviation of each observable
    depth: list[dict]  # per depth: lambda, tail slope, MC excess, seconds per pile
    fit: dict  # per observable: A in stderr = A / sqrt(N), and seconds per pile


def _available(result: Result) -> list[str]:
    out = []
    for name in OBSERVABLES:
        try:
            v, se = scalar(result, name)
            if math.isfinite(v) and math.isfinite(se):
                out.append(name)
        except GranwarpError:
            pass
    return out


def _timed_precisions(f64s: Scene, f32s: Scene, n: int, repeats: int = 3):
    """The same n piles in float64 and in float32, each with its kernels (those that keep networks too)
    built and loaded before any timing, timed `repeats` times in turn; returns the first results and the
    shortest time of each, the least disturbed by other work on the machine."""
    for s in (f64s, f32s):
        simulate(s, piles=range(1), networks=1, workers=1)
    f64 = f32 = None
    t64 = t32 = math.inf
    for _ in range(repeats):
        a = simulate(f64s, piles=range(n), networks=2, workers=1)
        b = simulate(f32s, piles=range(n), networks=2, workers=1)
        f64, f32 = (a, b) if f64 is None else (f64, f32)
        t64, t32 = min(t64, a.wall_time), min(t32, b.wall_time)
    return f64, f32, t64, t32


def accuracy_study(
    scene: Scene,
    sizes=(8, 16, 32, 64),
    tolerances=(1e-12, 1e-9, 1e-6, 1e-3),
    depth_fractions=(0.25, 0.5, 1.0),
    log=lambda m: None,
) -> Study:
    sizes = sorted(set(int(n) for n in sizes if n >= 2))
    if not sizes:
        raise GranwarpError("study: needs ensemble sizes >= 2")
    b = min(sizes[0], auto_batch(scene))
    base = replace(scene, batch=b, precision="float64", tolerance=None)
    simulate(base, runs=1)  # build kernels outside the timings
    # 1. ensemble size: batches of piles merged as they come, so each size reuses the smaller ones
    rows, total, start, elapsed = [], None, 0, 0.0
    for n in sizes:
        part = simulate(base, piles=range(start, n), workers=1)
        elapsed += part.wall_time
        total = part if total is None else total.merge(part)
        start = n
        entry = {"piles": n, "seconds": elapsed}
        names = _available(total)
        for name in names:
            entry[name] = scalar(total, name)
        rows.append(entry)
        log(f"size {n}: {elapsed:.2f} s")
    names = [n for n in _available(total)]
    fit = {}
    for name in names:
        N = np.array([r["piles"] for r in rows if name in r], float)
        se = np.array([r[name][1] for r in rows if name in r])
        ok = se > 0
        A = float(np.exp(np.mean(np.log(se[ok] * np.sqrt(N[ok]))))) if ok.any() else float("nan")
        fit[name] = {"A": A, "relative_A": A / abs(rows[-1][name][0]) if rows[-1][name][0] else float("nan")}
    fit["seconds_per_pile"] = rows[-1]["seconds"] / rows[-1]["piles"]
    # 2. precision, on the same piles
    n_prec = min(sizes[-1], 16)
    f32s = replace(base, precision="float32")
    f64, f32, t64, t32 = _timed_precisions(base, f32s, n_prec)
    bond, same_rows = 0.0, 0
    for p in f64.networks:
        for a, c in zip(f64.networks[p], f32.networks[p]):
            if np.array_equal(a.k, c.k):
                same_rows += 1
                bond = max(bond, float(np.max(np.abs(np.concatenate([a.f1 - c.f1, a.f2 - c.f2]))) / a.V.max()))
    prec = {
        "piles": n_prec,
        "speedup": t64 / t32,
        "bond_force_deviation": bond,
        "rows_alike": same_rows,
        "rows_compared": sum(len(v) for v in f64.networks.values()),
        "floor_balance_float32": f32.stats("floor").balance_max if f32.stats("floor") else float("nan"),
        "floor_balance_float64": f64.stats("floor").balance_max if f64.stats("floor") else float("nan"),
    }
    for name in names:
        a, c = scalar(f64, name)[0], scalar(f32, name)[0]
        prec[name] = abs(c - a) / abs(a) if a else float("nan")
        prec[name + "_stderr_relative"] = scalar(f64, name)[1] / abs(a) if a else float("nan")
    log(f"precision: float32 {prec['speedup']:.2f}x")
    # 3. fixpoint tolerance
    n_tol = min(sizes[-1], 16)
    tol_rows, ref = [], None
    for tol in sorted(tolerances):
        s = replace(base, tolerance=float(tol))
        res = simulate(s, piles=range(n_tol), workers=1)
        d = res.stats("diagnostics")
        entry = {
            "tolerance": float(tol),
            "seconds": res.wall_time,
            "iterations_mean": float(d.iters.mean().mean()) if d else float("nan"),
        }
        if ref is None:
            ref = res
        for name in names:
            a = scalar(ref, name)[0]
            entry[name] = abs(scalar(res, name)[0] - a) / abs(a) if a else float("nan")
        tol_rows.append(entry)
        log(f"tolerance {tol:g}: {res.wall_time:.2f} s")
    # 4. depth
    depth_rows = []
    n_depth = min(sizes[-1], 16)
    for frac in depth_fractions:
        M = max(10, int(round(scene.rows * frac)))
        s = replace(base, rows=M, depths=tuple(d for d in base.depths if d <= M) or (M,))
        simulate(s, runs=1)
        res = simulate(s, piles=range(n_depth), workers=1)
        entry = {"rows": M, "seconds_per_pile": res.wall_time / n_depth}
        for name in ("lambda", "tail_slope", "mc_outer"):
            try:
                entry[name] = scalar(res, name)
            except GranwarpError:
                pass
        if "mc_outer" in entry and res.stats("widths") is not None:
            s2 = math.sin(math.radians(res.alpha_deg)) ** 2
            entry["mc_excess"] = (entry["mc_outer"][0] - s2, entry["mc_outer"][1])
        depth_rows.append(entry)
        log(f"depth {M}: {res.wall_time:.2f} s")
    return Study(scene, names, rows, prec, tol_rows, depth_rows, fit)


def study_table(st: Study) -> str:
    where = "CPU, one worker" if st.scene.backend == "cpu" else st.scene.backend.upper()
    L = [f"# accuracy and cost for scene {st.scene.name} ({st.scene.rows} rows), this machine, {where}"]
    L.append("## ensemble size: standard error against wall time (fit: stderr = A / sqrt(N))")
    L.append("piles  seconds  " + "  ".join(f"{n + ' rel.err':>18s}" for n in st.observables))
    for r in st.sizes:
        L.append(
            f"{r['piles']:5d} {r['seconds']:8.3f}  "
            + "  ".join(
                f"{abs(r[n][1] / r[n][0]) if n in r and r[n][0] else float('nan'):18.3e}" for n in st.observables
            )
        )
    L.append(
        "fit A/|value|: "
        + ", ".join(f"{n} {st.fit[n]['relative_A']:.3g}" for n in st.observables)
        + f"; {st.fit['seconds_per_pile']:.4f} s per pile"
    )
    p = st.precision
    L.append(f"## float32 against float64 on the same {p['piles']} piles: {p['speedup']:.2f}x faster")
    L.append(
        f"bond forces: largest deviation {p['bond_force_deviation']:.2e} of the row's max V over the "
        f"{p['rows_alike']} of {p['rows_compared']} rows that grew alike; floor balance "
        f"{p['floor_balance_float32']:.1e} (float64 {p['floor_balance_float64']:.1e})"
    )
    L.append(
        "observables, relative deviation (and float64's own relative standard error): "
        + ", ".join(f"{n} {p[n]:.2e} ({p[n + '_stderr_relative']:.1e})" for n in st.observables)
    )
    L.append("## fixpoint tolerance: sweeps, time, and change of each observable against the tightest")
    L.append("tolerance  sweeps/row  seconds  " + "  ".join(f"{n:>12s}" for n in st.observables))
    for r in st.tolerance:
        L.append(
            f"{r['tolerance']:9.0e} {r['iterations_mean']:11.3f} {r['seconds']:8.3f}  "
            + "  ".join(f"{r[n]:12.2e}" for n in st.observables)
        )
    L.append("## depth: finite-size trends and cost")
    L.append("rows  s/pile   lambda            tail slope        MC excess")
    for r in st.depth:

        def f(k, r=r):
            return f"{r[k][0]:.4f} +- {r[k][1]:.4f}" if k in r else "-"

        L.append(
            f"{r['rows']:5d} {r['seconds_per_pile']:.4f}  {f('lambda'):17s} {f('tail_slope'):17s} {f('mc_excess')}"
        )
    return "\n".join(L)


def write_study(st: Study, out_dir, fmt: str = "png", figure: bool = True) -> tuple[list, list[str]]:
    """<out_dir>/<scene>-accuracy.h5 and, with matplotlib (and figure), its figure
    <out_dir>/<scene>-accuracy-report/accuracy.<fmt>; returns (files written, why a figure was not)."""
    plotting.check_format(fmt)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = st.observables
    coords = {
        "piles": (np.array([r["piles"] for r in st.sizes]), "1", "ensemble size"),
        "tolerance": (np.array([r["tolerance"] for r in st.tolerance]), "1", "fixpoint tolerance (of a row's max V)"),
        # a pile's number of rows (not a summary's depth, a measured row within one pile)
        "rows": (np.array([r["rows"] for r in st.depth]), "1", "rows of the pile"),
    }
    v = {"seconds": Var(("piles",), np.array([r["seconds"] for r in st.sizes]))}
    for n in names:
        v[n] = Var(("piles",), np.array([r[n][0] for r in st.sizes]))
        v[f"{n}_se"] = Var(("piles",), np.array([r[n][1] for r in st.sizes]))
        v[f"{n}_fit_A"] = Var((), np.float64(st.fit[n]["A"]))
        v[f"{n}_float32_deviation"] = Var(
            (),
            np.float64(st.precision[n]),
        )
        v[f"{n}_tolerance_deviation"] = Var(
            ("tolerance",),
            np.array([r[n] for r in st.tolerance]),
        )
    v["tolerance_seconds"] = Var(("tolerance",), np.array([r["seconds"] for r in st.tolerance]))
    v["tolerance_sweeps"] = Var(
        ("tolerance",),
        np.array([r["iterations_mean"] for r in st.tolerance]),
    )
    v["rows_seconds_per_pile"] = Var(("rows",), np.array([r["seconds_per_pile"] for r in st.depth]))
    for k in ("lambda", "tail_slope", "mc_excess"):
        if all(k in r for r in st.depth):
            v[f"rows_{k}"] = Var(("rows",), np.array([r[k][0] for r in st.depth]))
            v[f"rows_{k}_se"] = Var(("rows",), np.array([r[k][1] for r in st.depth]))
    for n in names:
        v[f"{n}_float64_se_relative"] = Var(
            (),
            np.float64(st.precision[n + "_stderr_relative"]),
        )
    p = st.precision
    attrs = {
        "title": f"granwarp accuracy study of scene {st.scene.name}",
        "granwarp_file": "study",
        "scene_name": st.scene.name,
        "scene_toml": scene_to_toml(st.scene),
        "float32_speedup": np.float64(p["speedup"]),
        "float32_piles": np.int64(p["piles"]),
        "float32_bond_force_deviation": np.float64(p["bond_force_deviation"]),
        "float32_rows_alike": np.int64(p["rows_alike"]),
        "float32_rows_compared": np.int64(p["rows_compared"]),
        "floor_balance_float32": np.float64(p["floor_balance_float32"]),
        "floor_balance_float64": np.float64(p["floor_balance_float64"]),
        "seconds_per_pile": np.float64(st.fit["seconds_per_pile"]),
        "table": study_table(st),
    }
    path = write_datasets(out / f"{st.scene.name}-accuracy.h5", coords, v, attrs)
    if not figure:
        return [path], []
    try:
        return [path, study_figure(st, plotting.figure_folder(path) / "accuracy.png", fmt)], []
    except GranwarpError as e:
        return [path], [str(e)]


def load_study(v: dict, attrs: dict) -> Study:
    """The Study a study file holds (its variables and attributes, as report.load_summary reads them)."""
    from ..scene import parse_scene

    names = [n[: -len("_fit_A")] for n in v if n.endswith("_fit_A")]
    sizes = [
        {
            "piles": int(N),
            "seconds": float(v["seconds"][i]),
            **{n: (float(v[n][i]), float(v[f"{n}_se"][i])) for n in names},
        }
        for i, N in enumerate(v["piles"])
    ]
    precision = {
        "speedup": float(attrs["float32_speedup"]),
        "piles": int(attrs.get("float32_piles", 0)),
        "bond_force_deviation": float(attrs["float32_bond_force_deviation"]),
        **{n: float(v[f"{n}_float32_deviation"]) for n in names},
        **{n + "_stderr_relative": float(v.get(f"{n}_float64_se_relative", np.nan)) for n in names},
    }
    tolerance = [
        {
            "tolerance": float(t),
            "seconds": float(v["tolerance_seconds"][i]),
            "iterations_mean": float(v["tolerance_sweeps"][i]),
            **{n: float(v[f"{n}_tolerance_deviation"][i]) for n in names},
        }
        for i, t in enumerate(v["tolerance"])
    ]
    depth = [
        {
            "rows": int(M),
            "seconds_per_pile": float(v["rows_seconds_per_pile"][i]),
            **{
                k: (float(v[f"rows_{k}"][i]), float(v[f"rows_{k}_se"][i]))
                for k in ("lambda", "tail_slope", "mc_excess")
                if f"rows_{k}" in v
            },
        }
        for i, M in enumerate(v["rows"])
    ]
    last = sizes[-1]
    fit = {
        n: {
            "A": float(v[f"{n}_fit_A"]),
            "relative_A": float(v[f"{n}_fit_A"]) / abs(last[n][0]) if last[n][0] else float("nan"),
        }
        for n in names
    }
    fit["seconds_per_pile"] = float(attrs["seconds_per_pile"])
    return Study(parse_scene(str(attrs["scene_toml"])), names, sizes, precision, tolerance, depth, fit)


def study_figure(st: Study, path: Path, fmt: str = "png") -> Path:
    """The study's four panels (error against time per knob) at `path` (its suffix: `fmt`'s)."""
    plt = plotting.pyplot()
    names = st.observables
    fig, ax = plt.subplots(2, 2, figsize=(12, 9))
    secs = np.array([r["seconds"] for r in st.sizes])
    N = np.array([r["piles"] for r in st.sizes])
    for n in names:
        rel = np.array([abs(r[n][1] / r[n][0]) for r in st.sizes])
        line = ax[0, 0].loglog(secs, rel, "o", label=n)[0]
        ax[0, 0].loglog(secs, st.fit[n]["relative_A"] / np.sqrt(N), "-", color=line.get_color(), lw=0.8)
    from matplotlib.ticker import NullLocator

    # the sizes span less than a decade of time, where a log axis has no major tick to label: the ticks
    # are the measured times themselves, each with its ensemble size
    ax[0, 0].xaxis.set_minor_locator(NullLocator())
    ax[0, 0].set_xticks(secs, [f"{t:.2g}\nN = {n}" for t, n in zip(secs, N)], fontsize=8)
    ax[0, 0].set_xlabel("wall time (s)")
    ax[0, 0].set_ylabel("relative standard error")
    ax[0, 0].set_title(r"(a) ensemble size: error $\propto 1/\sqrt{N}$, time $\propto N$")
    ax[0, 0].legend(fontsize=8)
    dev = [st.precision[n] for n in names]
    err = [st.precision[n + "_stderr_relative"] for n in names]
    xs = np.arange(len(names))
    ax[0, 1].bar(xs - 0.2, dev, 0.4, label="float32 - float64 (relative)")
    ax[0, 1].bar(xs + 0.2, err, 0.4, label="float64 standard error (relative)")
    ax[0, 1].set_xticks(xs, names, fontsize=8, rotation=20)
    ax[0, 1].set_ylabel("relative size")
    ax[0, 1].set_yscale("log")
    ax[0, 1].set_title(f"(b) precision: float32 is {st.precision['speedup']:.2f}x faster")
    ax[0, 1].legend(fontsize=8)
    tsec = np.array([r["seconds"] for r in st.tolerance])
    tols = np.array([r["tolerance"] for r in st.tolerance])
    zero_at = set()
    for n in names:
        # an exact zero (the same result as the tightest tolerance) has no place on a log axis: it is
        # left out of the curve and said in the title, not drawn at an invented 1e-17
        d = np.array([r[n] for r in st.tolerance], dtype=float)
        ok = d > 0
        zero_at.update(tols[~ok].tolist())
        if ok.any():
            ax[1, 0].loglog(tols[ok], d[ok], "o-", label=n)
    ax[1, 0].set_xlabel("fixpoint tolerance")
    ax[1, 0].set_ylabel("relative change against the tightest")
    zeros = ", ".join(f"{t:g}" for t in sorted(zero_at))
    ax[1, 0].set_title(
        f"(c) tolerance: {tsec.min():.2f} to {tsec.max():.2f} s"
        + (f"\n(no change at all at {zeros}: not drawn)" if zeros else ""),
        fontsize=10,
    )
    if ax[1, 0].get_legend_handles_labels()[0]:
        ax[1, 0].legend(fontsize=8)
    rows = np.array([r["rows"] for r in st.depth])
    for k, lab in (("lambda", r"$\lambda$"), ("tail_slope", "tail slope"), ("mc_excess", "MC excess")):
        if all(k in r for r in st.depth):
            ax[1, 1].errorbar(rows, [r[k][0] for r in st.depth], yerr=[r[k][1] for r in st.depth], fmt="o-", label=lab)
    t2 = ax[1, 1].twinx()
    t2.plot(rows, [r["seconds_per_pile"] for r in st.depth], "k:", label="seconds per pile (right axis)")
    t2.set_ylabel("seconds per pile (dotted)")
    ax[1, 1].set_xlabel("rows")
    ax[1, 1].set_ylabel(r"value ($\lambda$, tail slope, MC excess)")
    ax[1, 1].set_title("(d) depth: finite-size trends and cost")
    # below the axes: the curves fill the panel, and the right axis's line belongs in the same legend
    h = [a.get_legend_handles_labels() for a in (ax[1, 1], t2)]
    ax[1, 1].legend(
        h[0][0] + h[1][0], h[0][1] + h[1][1], fontsize=8, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.14)
    )
    fig.suptitle(f"what accuracy costs: scene {st.scene.name}")
    fig.tight_layout()
    saved = plotting.save(fig, path, fmt)
    plt.close("all")
    return saved
