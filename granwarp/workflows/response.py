"""`granwarp response`: every pile solved with and without a point force, the response at its depths.

The observable (device hooks and accumulator) is observables/response.py; this is the workflow around it:
the plan and parameters of a scene's [response] (a Hook on the ensemble runner), the file and the figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..core import plotting
from ..core.errors import GranwarpError
from ..core.plan import only
from ..core.text import cut
from ..engine.batch import run_batch
from ..engine.dataset import coord_attrs
from ..engine.ensemble import Hook, device_for, run_ensemble
from ..engine.networks import network_rows
from ..io.summary import datasets_table, load_summary, provenance, write_datasets
from ..observables import response_derived as rd
from ..observables.response import ResponseObservable, ResponseStats
from ..scene import Scene, load_scene
from ..stats.variables import Var

DEFAULT_RESPONSE_SCENE = "response-vector"


@dataclass
class ResponseResult:
    scene: Scene
    stats: ResponseStats
    n_piles: int
    sites: int
    wall_time: float
    device: str
    build_time: float = 0.0

    def variables(self) -> dict[str, Var]:
        return self.stats.variables()

    def to_xarray(self, command_line: str | None = None):
        """The response as one xarray Dataset: what write_response writes. Needs xarray."""
        return datasets_table(*_response_parts(self, command_line)).to_xarray()

    def coords(self) -> dict[str, tuple]:
        s = self.stats
        return {
            "force": (s.forces, coord_attrs("force")),
            "depth": (np.asarray(s.depths), coord_attrs("depth")),
            "x": (s.x, coord_attrs("x")),
        }


class ResponseHook(Hook):
    """The runner's batches for a scene's [response]: every pile as J + 1 entries (unperturbed, then one
    per force), the response and what it needs the only observables on, and the force's row, site and
    direction in the parameters, measured at every measured depth."""

    def __init__(self, scene: Scene):
        self.forces = np.concatenate([[0.0], scene.option("response.forces")])
        self.copies = len(self.forces)

    def plan(self, scene, plan):
        return only(plan, {ResponseObservable.flag, *ResponseObservable.needs})

    def params(self, scene, params):
        phi = math.radians(scene.option("response.angle_deg"))
        force = (
            ("force_row", scene.option("response.depth") - 1),
            ("force_k", int(round(2 * scene.option("response.x")))),
            ("force_ux", math.sin(phi)),
            ("force_uy", math.cos(phi)),
        )
        return replace(params, depths=tuple(d - 1 for d in scene.measured_depths), options=params.options + force)

    def batch_args(self, scene, piles):
        return {"force_scale": np.repeat(self.forces, len(piles))}


def response_plan(scene: Scene):
    """The plan and parameters of a scene's response run."""
    hook = ResponseHook(scene)
    return hook.plan(scene, scene.plan()), hook.params(scene, scene.params())


def simulate_response(
    scene: Scene | str | None = None, *, progress=None, workers: int | None = None, **overrides
) -> ResponseResult:
    """Run a scene's [response]: every pile unperturbed and with each force, the response at its depths.

    progress(done, total) in pile-rows of the unperturbed piles; overrides as simulate's."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene or DEFAULT_RESPONSE_SCENE)
    if overrides:
        scene = scene.with_overrides(**overrides)
    if not scene.option("response.forces"):
        raise GranwarpError(f"scene {scene.name!r} has no [response] section (response.forces, angle_deg, depth, x)")
    res = run_ensemble(scene, progress=progress, workers=workers, hook=ResponseHook(scene))
    return ResponseResult(
        scene, res.stats("response"), res.n_piles, res.sites, res.wall_time, res.device, res.build_time
    )


def record_response(path, result: ResponseResult, pile: int = 0):
    """<name>-response.rrd: pile `pile` with the smallest force of the scene's [response], its site marked,
    and the response dV / dF of every row below it (the same pile solved without the force), with the
    ensemble's mean response at the measured depths; written to a temporary file and renamed."""
    from ..io.recording import Recorder

    scene = result.scene
    force = float(min(scene.option("response.forces")))
    plan, params = response_plan(scene)
    out = run_batch(
        replace(plan, network=True),
        params,
        np.array([pile, pile]),
        device=device_for(scene.backend),
        launch=scene.launch,
        capacity=scene.capacity or None,
        force_scale=np.array([0.0, force]),
    )
    plain, forced = network_rows(out, 0), network_rows(out, 1)
    phi = math.radians(scene.option("response.angle_deg"))
    marked = {
        "force": force,
        "row": scene.option("response.depth") - 1,
        "k": round(2 * scene.option("response.x")),
        "ux": math.sin(phi),
        "uy": math.cos(phi),
    }
    rec = Recorder(scene, path, piles=[pile], max_sites=scene.recording_max_sites, response=marked)
    try:
        rec.rows(pile, 0, forced)
        rec.response_rows(pile, plain, forced)
        rec.finish(result)
    except BaseException:
        rec.abort()
        raise
    return rec


def write_response(path, result: ResponseResult, command_line: str | None = None):
    """<name>-response.h5: the response variables on (force, depth, x), netCDF-4 compatible, atomically."""
    return write_datasets(path, *_response_parts(result, command_line))


def _response_parts(result: ResponseResult, command_line: str | None) -> tuple[dict, dict, dict]:
    """The coordinates, variables and attributes of a response file (write_response, to_xarray)."""
    coords = {name: (values, a["granwarp_units"], a["long_name"]) for name, (values, a) in result.coords().items()}
    attrs = provenance(result, command_line)
    attrs["title"] = f"granwarp response of scene {result.scene.name}"
    attrs["granwarp_file"] = "response"
    attrs.update(
        {
            "response_forces": np.asarray(result.scene.option("response.forces")),
            "response_angle_deg": np.float64(result.scene.option("response.angle_deg")),
            "response_depth": np.int64(result.scene.option("response.depth")),
            "response_x": np.float64(result.scene.option("response.x")),
        }
    )
    return coords, result.variables(), attrs


def _judged(
    what: str, value: float, se: float, n: int, signal: float | None = None, unit: str = ""
) -> tuple[bool, str]:
    """(resolved, text) of one number: resolved when |signal| (the value itself unless given) stands
    MARGIN of its errors over runs above zero; otherwise the text says so, and about how many runs would
    resolve it (the error falls as 1/sqrt(N))."""
    signal = value if signal is None else signal
    if not (np.isfinite(value) and np.isfinite(se)):
        return False, f"{what}: not found at {n} runs"
    text = f"{what} {value:.4g}{unit} +- {se:.2g}"
    if rd.resolved(np.float64(signal), np.float64(se)):
        return True, text
    m = rd.runs_to_resolve(np.float64(signal), np.float64(se), n)
    more = f"; about {int(m)} runs would resolve it" if np.isfinite(m) else ""
    return False, f"{text} (not resolved at {n} runs{more})"


def peaks_resolved(v: dict, j: int, x0: float) -> tuple[np.ndarray, np.ndarray]:
    """Per depth, for force j: (both peaks resolved, their height resolved too). A peak is resolved when
    its distance from x0 stands MARGIN errors over runs above zero; a height counts only where both
    peaks do (the height of a noise spike is no peak's height)."""
    g = lambda name: np.asarray(v[name].data if hasattr(v[name], "data") else v[name])  # noqa: E731
    pos = np.ones(g("response_peak_left").shape[1], dtype=bool)
    for side in ("left", "right"):
        pos &= rd.resolved(g(f"response_peak_{side}")[j] - x0, g(f"response_peak_{side}_se")[j])
    return pos, pos & rd.resolved(g("response_peak_height")[j], g("response_peak_height_runs_se")[j])


def resolution_lines(v: dict, depths, forces, j: int, n: int, x0: float, d0: int) -> list[str]:
    """What a response's printout says of force j at the deepest depth: the peaks, their separation and
    height, the peak height's fit and the nonlinearity, each with its error over runs (bootstrap over
    groups of piles) and whether it is resolved (response_derived.MARGIN errors from zero)."""
    g = lambda name: np.asarray(v[name].data if hasattr(v[name], "data") else v[name])  # noqa: E731
    depths, forces = np.asarray(depths), np.asarray(forces)
    left, right = float(g("response_peak_left")[j, -1]), float(g("response_peak_right")[j, -1])
    pos_ok, heights_ok = peaks_resolved(v, j, x0)
    h = _judged(
        "peak height",
        float(g("response_peak_height")[j, -1]),
        float(g("response_peak_height_runs_se")[j, -1]),
        n,
        unit=" dF",
    )
    if not pos_ok[-1]:
        h = (False, f"{h[1]} (no resolved peaks: not a peak's height)")
    items = [
        _judged("left peak, x - x0 =", left - x0, float(g("response_peak_left_se")[j, -1]), n),
        _judged("right peak, x - x0 =", right - x0, float(g("response_peak_right_se")[j, -1]), n),
        _judged("separation", right - left, float(g("response_peak_separation_se")[j, -1]), n),
        h,
    ]
    b, b_se = float(g("response_peak_height_exponent")[j]), float(g("response_peak_height_exponent_runs_se")[j])
    ok_b, text_b = _judged("peak height ~ t^b: b =", b, b_se, n)
    if not heights_ok.all():
        ok_b = False
        bad = ", ".join(str(int(x)) for x in depths[~heights_ok])
        text_b += f" (through unresolved peak heights at depths {bad}: not resolved)"
    r2, r2_se, r2_bias = (float(g(f"response_peak_height_r2{q}")[j]) for q in ("", "_se", "_bias"))
    items.append((ok_b, f"{text_b}; R^2 {r2:.3f} +- {r2_se:.2g} (bias from noise at {n} runs {r2_bias:+.2g})"))
    if j != int(np.argmin(forces)):
        nl, nl_se, nl_bias = (float(g(f"response_nonlinearity{q}")[j, -1]) for q in ("", "_se", "_bias"))
        ok, text = _judged("nonlinearity", nl, nl_se, n)
        items.append((ok, f"{text}; its bias from noise at {n} runs (bootstrap estimate) {nl_bias:+.2g}"))
    groups = int(g("response_bootstrap_groups"))
    lines = [f"    at t = {int(depths[-1]) - d0} (errors over runs, bootstrap over {groups} groups of piles):"]
    return lines + [f"      {'resolved' if ok else 'NOT RESOLVED'}: {text}" for ok, text in items]


def response_figure(path, out_path, fmt: str = "png"):
    """response.<fmt> from a response file: (a) the mean response dV / dF against x - x0 at each depth
    (smallest force), (b) its width and its halves' distance from x0 against depth below the force,
    log-log, with the fitted exponents and the diffusive (1/2) and propagative (1) slopes, (c) the peaks'
    height (a fraction of dF) against depth for every force, (d) the peaks' distance from x0 over depth,
    (e) dV / dF at the deepest depth for every force and (f) the nonlinearity against depth (where the
    linear regime ends)."""
    plotting.check_format(fmt)
    plt = plotting.pyplot()
    loaded = load_summary(path)
    v, attrs = loaded["vars"], loaded["attrs"]
    forces = v["force"]
    x0 = float(attrs.get("response_x", 0.0))
    d0 = int(attrs.get("response_depth", 1))
    j0 = int(np.argmin(forces))
    fig, axs = plt.subplots(2, 3, figsize=(17, 9.5))
    _profiles(axs[0, 0], plt, v, x0, d0, j0)
    _lengths(axs[0, 1], v, d0, j0)
    _heights(axs[0, 2], v, d0)
    _peaks(axs[1, 0], v, x0, d0, j0)
    _linearity(axs[1, 1], axs[1, 2], v, x0, d0)
    s = cut(attrs.get("scene_name", ""))
    fig.suptitle(
        f"response to a point force: scene {s}, {attrs.get('piles', '?')} piles, "
        rf"force at depth {d0}, $x_0$ = {x0:g}, angle {float(attrs.get('response_angle_deg', 0)):g} deg",
        fontsize=11,
    )
    fig.tight_layout()
    out = plotting.save(fig, out_path, fmt)
    plt.close(fig)
    return out


def _fit_label(what: str, a, a_se) -> str:
    return rf"{what}: $\propto t^{{{a:.3f} \pm {a_se:.3f}}}$" if np.isfinite(a) else what


def _below(ax, ncol: int = 2) -> None:
    """The legend under the axes, where it hides no point."""
    ax.legend(fontsize=7.5, ncol=ncol, loc="upper center", bbox_to_anchor=(0.5, -0.13))


def _profiles(ax, plt, v, x0: float, d0: int, j0: int) -> None:
    forces, depths, x = v["force"], v["depth"], v["x"]
    cmap = plt.get_cmap("viridis")
    for d, depth in enumerate(depths):
        # scaled by the depth t below the force: propagation along the diagonals puts peaks at +-1/2
        t_d = depth - d0
        y = v["response_fy"][j0, d] / forces[j0] * t_d
        se = v["response_fy_se"][j0, d] / forces[j0] * t_d
        ok = np.abs(y) + se > 0
        col = cmap(d / max(len(depths) - 1, 1))
        ax.plot((x[ok] - x0) / t_d, y[ok], color=col, lw=1.0, label=f"depth {depth}")
        ax.fill_between((x[ok] - x0) / t_d, (y - se)[ok], (y + se)[ok], color=col, alpha=0.25, lw=0)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel(r"$(x - x_0)/t$, $t$ = depth below the force")
    ax.set_ylabel(r"$t \times$ mean response $dV/dF$")
    ax.set_title(rf"(a) vertical response, $dF$ = {forces[j0]:g} W")
    ax.legend(fontsize=8)


def _lengths(ax, v, d0: int, j0: int) -> None:
    t = v["depth"] - d0
    for name, mk, what in (("width", "o", "width"), ("half_distance", "s", "halves' distance from $x_0$")):
        y, se = v[f"response_{name}"][j0], v[f"response_{name}_se"][j0]
        lab = _fit_label(what, v[f"response_{name}_exponent"][j0], v[f"response_{name}_exponent_se"][j0])
        plotting.log_errorbar(ax, t, y, se, marker=mk, ms=4, capsize=2, lw=1.0, label=lab)
    ref = np.array([t.min(), t.max()], dtype=float)
    w = v["response_width"][j0]
    wmid = np.nanmax(w) if np.any(np.isfinite(w)) else 1.0
    for slope, ls in ((0.5, ":"), (1.0, "--")):
        ax.plot(ref, wmid * (ref / ref[-1]) ** slope, color="0.4", ls=ls, lw=0.9, label=rf"$\propto t^{{{slope:g}}}$")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("$t$ = depth below the force (rows)")
    ax.set_ylabel("grain diameters")
    ax.set_title(rf"(b) width of $dV$ and its halves' distance, $dF$ = {v['force'][j0]:g} W")
    _below(ax)


def _heights(ax, v, d0: int) -> None:
    t = v["depth"] - d0
    for j, F in enumerate(v["force"]):
        # the error over runs (bootstrap: the peak's position moves too) where the file has it
        y, se = v["response_peak_height"][j], v.get("response_peak_height_runs_se", v["response_peak_height_se"])[j]
        lab = _fit_label(
            f"$dF$ = {F:g}", v["response_peak_height_exponent"][j], v["response_peak_height_exponent_se"][j]
        )
        plotting.log_errorbar(ax, t, y, se, marker="^", ms=4, capsize=2, lw=1.0, label=lab)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("$t$ = depth below the force (rows)")
    ax.set_ylabel(r"peak height $dV/dF$ (fraction of $dF$)")
    ax.set_title("(c) the peaks' height")
    _below(ax)


def _peaks(ax, v, x0: float, d0: int, j0: int) -> None:
    # distance over depth, so that the peaks of different forces, which lie within a grain or two of
    # each other, stay apart; each force has its own line style and the larger open markers
    forces = v["force"]
    t = v["depth"] - d0
    # error bars: the bootstrap over runs; a peak not resolved (closer to x0 than MARGIN errors) is grey
    for j, style in ((j0, {"ls": "-", "ms": 5}), (int(np.argmax(forces)), {"ls": "--", "ms": 9, "mfc": "none"})):
        for side, mk, col in (("left", "<", "C0"), ("right", ">", "C3")):
            y = np.abs(v[f"response_peak_{side}"][j] - x0) / t
            se = v.get(f"response_peak_{side}_se", np.full((len(forces), len(t)), np.nan))[j] / t
            ax.errorbar(
                t,
                y,
                yerr=np.where(np.isfinite(se), se, 0.0),
                marker=mk,
                lw=0.9,
                capsize=2,
                color=col,
                label=f"$dF$ = {forces[j]:g}, {side} peak",
                **style,
            )
            bad = ~rd.resolved(y, se)
            if bad.any():
                ax.plot(t[bad], y[bad], marker="o", ls="none", ms=style["ms"] + 9, mew=1.5, color="0.55", mfc="none")
    ax.plot([], [], "o", color="0.6", mfc="none", label=f"not resolved (within {rd.MARGIN:g} errors of $x_0$)")
    ax.axhline(0.5, color="0.5", ls=":", lw=0.9, label=r"$|x - x_0| = t/2$ (the lattice's diagonals)")
    ax.set_xlabel("$t$ = depth below the force (rows)")
    ax.set_ylabel(r"peak distance $|x - x_0|\,/\,t$")
    ax.set_title("(d) peaks of the mean response, errors over runs")
    _below(ax)


def _linearity(ax, ax_n, v, x0: float, d0: int) -> None:
    forces, depths, x = v["force"], v["depth"], v["x"]
    none = np.full(v["response_nonlinearity"].shape, np.nan)
    for j, F in enumerate(forces):
        y = v["response_fy"][j, -1] / F
        se = v["response_fy_se"][j, -1] / F
        ok = np.abs(y) > 0
        lab = f"$dF$ = {F:g} (nonlinearity {v['response_nonlinearity'][j, -1]:.2g})"
        plotting.band(ax, x[ok] - x0, y[ok], se[ok], lab, lw=1.0)
        # the nonlinearity with its error over runs (bootstrap)
        nl, nl_se = v["response_nonlinearity"][j], v.get("response_nonlinearity_se", none)[j]
        ax_n.errorbar(
            depths - d0,
            nl,
            yerr=np.where(np.isfinite(nl_se), nl_se, 0.0),
            fmt="o-",
            ms=4,
            lw=1.0,
            capsize=2,
            label=f"$dF$ = {F:g}",
        )
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel("$x - x_0$ (grain diameters)")
    ax.set_ylabel("$dV/dF$")
    ax.set_title(f"(e) linearity at depth {depths[-1]}")
    _below(ax)
    ax_n.set_xlabel("$t$ = depth below the force (rows)")
    ax_n.set_ylabel("nonlinearity (0: linear)")
    ax_n.set_title("(f) departure from the smallest force's $dV/dF$")
    _below(ax_n)
