"""The paper's findings under its own simplifications undone: measures and verdicts for docs/caveats.md.

Each configuration (today's model, and each variant at each strength) runs as G independent groups of
piles (group g has seed SEED + g, the same seeds for every configuration, so that groups pair up); a
group is one `granwarp simulate` of a built-in scene `caveat-*`, its summary written to
ROOT/<config>/g<g>/<scene>.h5. A group whose summary exists is skipped, so the same command resumes.

    python benchmarks/caveats.py run                 # every configuration whose scene exists, 8 groups
    python benchmarks/caveats.py analyse             # the measures, their errors and the verdicts
    python benchmarks/caveats.py analyse --markdown FILE    # and the tables as Markdown
    python benchmarks/caveats.py run --backend cuda --root DIR --configs ...   # on a GPU, to another root

Every measure is computed per group (its batch-means error: the spread of the G group values /
sqrt(G)) and once from the pooled groups (profiles and histograms averaged over the groups, which have
equal numbers of piles). A variant's difference from the baseline is the mean over groups of the paired
differences, with the error of that mean; the verdict rule is in `verdict`.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reproduction import coarse  # noqa: E402

from granwarp.io.summary import load_summary  # noqa: E402
from granwarp.workflows.fpa import wedge_for_lattice  # noqa: E402

ROOT = Path("/work/runs/caveats")
SEED = 3601
GROUPS = 8
WINDOW = 20  # sites per stress window and per floor-profile window
DIP_WINDOW = 100  # grain diameters per window of the dip measure (5 stress windows)


@dataclass(frozen=True)
class Config:
    name: str  # the folder under ROOT
    scene: str  # the built-in scene
    variant: str  # "baseline", "displaced" or "reangle"
    strength: str  # as the page prints it

    @property
    def label(self) -> str:
        return self.variant if self.variant == "baseline" else f"{self.variant} {self.strength}"


CONFIGS = [
    Config("baseline", "caveat-baseline", "baseline", "-"),
    Config("displaced-0.065", "caveat-displaced-065", "displaced", "a = 0.065"),
    Config("displaced-0.131", "caveat-displaced-131", "displaced", "a = 0.131"),
    Config("displaced-0.200", "caveat-displaced-200", "displaced", "a = 0.200"),
    Config("reangle-0.15", "caveat-reangle-15", "reangle", "epsilon = 0.15"),
    Config("reangle-0.30", "caveat-reangle-30", "reangle", "epsilon = 0.30"),
    Config("reangle-0.50", "caveat-reangle-50", "reangle", "epsilon = 0.50"),
]
BY_NAME = {c.name: c for c in CONFIGS}

# (key, what the page calls it, the paper's finding it tests, the smallest change that would matter
# to that finding (the verdict's resolution), whether a value shows the finding (None: no finding))
MEASURES = [
    ("alpha_deg", "angle of repose alpha (deg), from lambda", "a well defined slope", 0.5, None),
    ("sin2_alpha", "sin^2(alpha)", "-", 0.01, None),
    ("mc_inner", "mean MC ratio, inner windows", "-", 0.02, None),
    ("mc_inner_excess", "MC - sin^2(alpha), inner windows", "-", 0.02, None),
    ("mc_outer", "mean MC ratio, outer windows", "-", 0.02, None),
    (
        "mc_outer_excess",
        "MC - sin^2(alpha), outer windows",
        "Mohr-Coulomb violated outside: > 0",
        0.02,
        lambda v, e, m: v > 3 * e,
    ),
    (
        "fy_flatness",
        "f_y: largest deviation from its inner mean (20-site windows)",
        "flat within +-5%",
        0.02,
        lambda v, e, m: v < 0.05,
    ),
    (
        "fy_flatness_80",
        "the same over the central 80% of the inner region",
        "flat within +-5%",
        0.02,
        lambda v, e, m: v < 0.05,
    ),
    ("fx_r2", "f_x: R^2 of a line across the inner region", "linear: R^2 > 0.98", 0.005, lambda v, e, m: v > 0.98),
    ("p_f_below_0.1", "P(f < 0.1)", "P(f -> 0) != 0: > 0", 0.005, lambda v, e, m: v > 3 * e),
    ("p_v_eq_w", "P(V = W)", "a peak at V = W (arching): > 0", 0.001, lambda v, e, m: v > 3 * e),
    ("tail_slope", "tail slope s of P(f) ~ exp(-s f), f > 1.5 (maximum likelihood)", "exponential tail", 0.1, None),
    ("tail_bend", "tail bend: log-slope on [1.5, 2.5] minus on [2.5, 3.5]", "straight: 0", 0.2, None),
    (
        "adjacent_corr",
        "adjacent correlation of V (inner bottom row)",
        "a few percent: |c| < 0.05",
        0.01,
        lambda v, e, m: abs(v) < 0.05,
    ),
    (
        "chain_outer_share",
        "share of chain bonds (> 4x row mean) in the outer region",
        "chains inner: share < the outer region's share of sites",
        0.01,
        lambda v, e, m: v + 3 * e < m["outer_site_share"],
    ),
    ("outer_site_share", "share of sites in the outer region", "-", 0.01, None),
    (
        "dip_mean",
        "apex dip: 1 - sigma_yy(|x| < 50) / its inner mean",
        "no dip (the paper: flat; FPA: a dip): not > 3 errors",
        0.02,
        lambda v, e, m: v <= 3 * e,
    ),
    ("dip_mean_fpa", "the FPA wedge's, at phi = alpha, same windows", "-", 0.02, None),
    ("dip", "apex dip: 1 - sigma_yy(|x| < 50) / its largest window", "-", 0.02, None),
    ("dip_fpa", "the FPA wedge's, at phi = alpha, same windows", "-", 0.02, None),
]


def group_dir(root: Path, config: Config, g: int) -> Path:
    return root / config.name / f"g{g}"


def summary_path(root: Path, config: Config, g: int) -> Path:
    return group_dir(root, config, g) / f"{config.scene}.h5"


def scene_exists(config: Config) -> bool:
    import granwarp as gw

    return config.scene in gw.builtin_scene_names()


def granwarp_command() -> str:
    beside = Path(sys.executable).parent / "granwarp"
    return str(beside) if beside.exists() else "granwarp"


def run(
    root: Path, configs: list[Config], groups: int, rows: int | None, runs: int | None, backend: str | None = None
) -> None:
    """Solve every missing group, one after the other (one heavy run at a time), with a line per group."""
    for c in configs:
        if not scene_exists(c):
            print(f"{c.name}: no built-in scene {c.scene} yet (the variant is not on this branch): skipped", flush=True)
            continue
        for g in range(groups):
            target = summary_path(root, c, g)
            if target.exists():
                print(f"{c.name} g{g}: {target} exists, skipped", flush=True)
                continue
            cmd = [granwarp_command(), "simulate", c.scene, "--seed", str(SEED + g)]
            cmd += ["--out", str(group_dir(root, c, g)), "--quiet"]
            if rows is not None:
                cmd += ["--rows", str(rows), "--depths", str(rows)]
            if runs is not None:
                cmd += ["--runs", str(runs)]
            if backend is not None:
                cmd += ["--backend", backend]
            t0 = time.monotonic()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            print(f"{c.name} g{g}: {time.monotonic() - t0:.0f} s, {' '.join(cmd[1:])}", flush=True)


# ---- the measures ---------------------------------------------------------------------------------


def mc_ratio(sxx, syy, sxy):
    """SPEC section 5, from ensemble-mean stresses."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return ((sxx - syy) ** 2 + 4 * sxy**2) / (sxx + syy) ** 2


def tail_bend(f, P, Pse) -> float:
    """Local slopes of log P(f) (weighted least squares, weights P / se) on [1.5, 2.5] and [2.5, 3.5]:
    the first minus the second (0 for a straight exponential tail)."""
    slopes = []
    for lo, hi in ((1.5, 2.5), (2.5, 3.5)):
        m = (f > lo) & (f < hi) & (P > 0) & (Pse > 0)
        if m.sum() < 4:
            return float("nan")
        slopes.append(-np.polyfit(f[m], np.log(P[m]), 1, w=P[m] / Pse[m])[0])
    return slopes[0] - slopes[1]


def dips(x, syy, depth: int) -> tuple[float, float]:
    """1 - (sigma_yy in the window at the apex) / (its mean over the inner region's other windows), and
    1 - (the same) / (its largest window), in windows of DIP_WINDOW."""
    xc, s = coarse(x, syy, DIP_WINDOW)
    centre = s[xc == 0][0]
    inner = (np.abs(xc) <= (depth - 1) / 2 - DIP_WINDOW / 2) & (xc != 0)
    by_mean = float(1 - centre / np.mean(s[inner])) if inner.any() else float("nan")
    return by_mean, float(1 - centre / np.max(s))


def measures(v: dict, rows: int, theta_mean: float) -> dict[str, float]:
    """Every measure of MEASURES from one summary's variables (a group's, or the pooled groups')."""
    out = {}
    alpha = math.atan(float(v["lambda"]) * math.tan(theta_mean))
    out["alpha_deg"] = math.degrees(alpha)
    s2 = math.sin(alpha) ** 2
    out["sin2_alpha"] = s2
    d = len(v["depth"]) - 1
    depth = int(v["depth"][d])
    x = np.asarray(v["window"], dtype=np.float64)
    syy, sxx, sxy = (np.asarray(v[k][d], dtype=np.float64) for k in ("sigma_yy", "sigma_xx", "sigma_xy"))
    mc = mc_ratio(sxx, syy, sxy)
    ok = np.isfinite(mc) & (syy > 0)
    inner = ok & (np.abs(x) <= (depth - 1) / 2 - WINDOW)
    outer = ok & (np.abs(x) > depth / 2 + WINDOW)
    out["mc_inner"], out["mc_outer"] = float(np.mean(mc[inner])), float(np.mean(mc[outer]))
    out["mc_inner_excess"], out["mc_outer_excess"] = out["mc_inner"] - s2, out["mc_outer"] - s2
    # the floor profiles, as benchmarks/reproduction.py measures them
    fxw, fy = coarse(v["x"], v["floor_fy"], WINDOW)
    _, fx = coarse(v["x"], v["floor_fx"], WINDOW)
    fin = np.abs(fxw) <= (rows - 1) / 2 - WINDOW
    out["fy_flatness"] = float(np.max(np.abs(fy[fin] / fy[fin].mean() - 1)))
    c80 = np.abs(fxw) <= 0.8 * (rows - 1) / 2
    out["fy_flatness_80"] = float(np.max(np.abs(fy[c80] / fy[c80].mean() - 1)))
    A = np.vstack([fxw[fin], np.ones(fin.sum())]).T
    _, res, *_ = np.linalg.lstsq(A, fx[fin], rcond=None)
    out["fx_r2"] = float(1 - res[0] / np.sum((fx[fin] - fx[fin].mean()) ** 2)) if len(res) else float("nan")
    # P(f): the first linear bin [0, 0.1) as a probability (the arching point mass lies inside it)
    lo, hi = v["f_linear_bounds"][0]
    out["p_f_below_0.1"] = float(v["pf_linear"][d][0] * (hi - lo))
    out["p_v_eq_w"] = float(v["arching_weight"][d])
    out["tail_slope"] = float(v["tail_slope"][d])
    out["tail_bend"] = tail_bend(
        np.asarray(v["f_linear"]), np.asarray(v["pf_linear"][d]), np.asarray(v["pf_linear_se"][d])
    )
    out["adjacent_corr"] = float(v["adjacent_correlation"][d])
    out["chain_outer_share"] = 1 - float(v["chain_inner_fraction"])
    out["outer_site_share"] = 1 - float(v["inner_site_fraction"])
    out["dip_mean"], out["dip"] = dips(x, syy, depth)
    integral = float(np.nansum(syy) * WINDOW)
    fyy, _, _ = wedge_for_lattice(x, depth, theta_mean, alpha, integral)
    out["dip_mean_fpa"], out["dip_fpa"] = dips(x, fyy, depth)
    return out


# ---- groups, pooling and errors ---------------------------------------------------------------------


def on_grid(v: dict, coord: str, names: list[str], grid: np.ndarray) -> dict:
    """The variables `names` (last axis along `coord`) on a common grid, zero where the group has none:
    an absent site or window carries no force."""
    idx = np.searchsorted(grid, np.asarray(v[coord], dtype=np.float64))
    out = {}
    for n in names:
        a = np.asarray(v[n], dtype=np.float64)
        full = np.zeros(a.shape[:-1] + (len(grid),))
        full[..., idx] = a
        out[n] = full
    return out


def pooled(vs: list[dict]) -> dict:
    """One summary's variables from G groups of equal numbers of piles: means averaged over the groups;
    lambda from the pooled mean width, the tail slope from the pooled samples and excess, the chain
    fraction from the pooled chain counts."""
    out = {k: vs[0][k] for k in ("depth", "f_linear", "f_linear_bounds")}
    for coord, names in (
        ("window", ["sigma_yy", "sigma_xx", "sigma_xy"]),
        ("x", ["floor_fx", "floor_fy"]),
    ):
        grid = np.unique(np.concatenate([np.asarray(v[coord], dtype=np.float64) for v in vs]))
        parts = [on_grid(v, coord, names, grid) for v in vs]
        out[coord] = grid
        for n in names:
            out[n] = np.mean([p[n] for p in parts], axis=0)
    mean = lambda k: np.mean([np.asarray(v[k], dtype=np.float64) for v in vs], axis=0)  # noqa: E731
    for k in ("pf_linear", "arching_weight", "adjacent_correlation", "inner_site_fraction"):
        out[k] = mean(k)
    # pf_linear_se of the mean of G independent histograms
    out["pf_linear_se"] = np.sqrt(np.sum([np.asarray(v["pf_linear_se"]) ** 2 for v in vs], axis=0)) / len(vs)
    width = mean("width_mean")
    out["lambda"] = len(width) / width[-1]
    n = np.sum([np.asarray(v["tail_samples"], dtype=np.float64) for v in vs], axis=0)
    excess = np.sum([np.asarray(v["tail_samples"]) / np.asarray(v["tail_slope"]) for v in vs], axis=0)
    out["tail_slope"] = n / excess
    out["chain_inner_fraction"] = mean("chain_bonds_inner").sum() / mean("chain_bonds").sum()
    return out


@dataclass
class Measured:
    config: Config
    groups: int
    piles: int
    rows: int
    per_group: dict[str, np.ndarray]  # measure -> its G group values
    pooled: dict[str, float]

    def error(self, key: str) -> float:
        a = self.per_group[key]
        return float(np.std(a, ddof=1) / math.sqrt(len(a))) if len(a) > 1 else float("nan")


def measure_config(root: Path, config: Config) -> Measured | None:
    paths = sorted(group_dir(root, config, 0).parent.glob(f"g*/{config.scene}.h5"))
    if not paths:
        return None
    summaries = [load_summary(str(p)) for p in sorted(paths, key=lambda p: int(p.parent.name[1:]))]
    a = summaries[0]["attrs"]
    rows, theta = int(a["rows"]), float(a["theta_mean_rad"])
    vs = [s["vars"] for s in summaries]
    each = [measures(v, rows, theta) for v in vs]
    per_group = {k: np.array([m[k] for m in each]) for k in each[0]}
    piles = sum(int(s["attrs"]["piles"]) for s in summaries)
    return Measured(config, len(vs), piles, rows, per_group, measures(pooled(vs), rows, theta))


def verdict(var: Measured, base: Measured, key: str, resolution: float) -> tuple[float, float, str]:
    """(difference, its error, verdict) of a variant against the baseline for one measure, from the
        paired group differences (group g of both has the same seed): the mean difference and the spread
        of the differences / sqrt(G). The rule: "changes" when the difference exceeds 3 errors (saying so
    when it is less than the resolution); "survives"
        when it does not and 3 errors are within the measure's resolution (a change that would matter is
        excluded); otherwise, or when unmeasured or with fewer than 3 paired groups, "not shown"."""
    g = min(var.groups, base.groups)
    if g < 3:
        return float("nan"), float("nan"), "not shown (fewer than 3 groups)"
    diff = var.per_group[key][:g] - base.per_group[key][:g]
    d, e = float(np.mean(diff)), float(np.std(diff, ddof=1) / math.sqrt(g))
    if not (np.isfinite(d) and np.isfinite(e)):
        return d, e, "not shown (not measured)"
    if abs(d) > 3 * e:
        small = f", less than the resolution {resolution:g}" if abs(d) < resolution else ""
        return d, e, f"changes by {d:+.2g} ({d / e:+.0f} errors{small})"
    if 3 * e > resolution:
        return d, e, f"not shown (3 errors {3 * e:.2g} > resolution {resolution:g})"
    return d, e, "survives"


def fmt(value: float, err: float) -> str:
    if not np.isfinite(value):
        return "-"
    if not np.isfinite(err) or err <= 0:
        return f"{value:.4g}"
    digits = max(0, 1 - int(math.floor(math.log10(err))))
    return f"{value:.{digits}f} +- {err:.{digits}f}"


def shows(m: Measured, key: str, holds) -> str:
    if holds is None:
        return ""
    v, e = m.pooled[key], m.error(key) if m.groups > 1 else 0.0
    return "yes" if holds(v, e, m.pooled) else "**no**"


def cell(text: str) -> str:
    """Text for a Markdown table cell (a bare | would end the cell)."""
    return text.replace("|", "\\|")


def table(m: Measured, base: Measured | None) -> list[str]:
    head = f"{m.config.name} ({m.config.strength}): {m.groups} groups, {m.piles} piles x {m.rows} rows"
    if base is None or m is base:
        lines = [f"### {head}", "", "| measure | value | paper's finding | shown |", "| --- | --- | --- | --- |"]
        for key, label, claim, _, holds in MEASURES:
            lines.append(
                f"| {cell(label)} | {fmt(m.pooled[key], m.error(key))} | {cell(claim)} | {shows(m, key, holds)} |"
            )
        return lines
    lines = [
        f"### {head}",
        "",
        "| measure | variant | baseline | difference (paired) | verdict | finding shown by the variant |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for key, label, claim, resolution, holds in MEASURES:
        d, e, say = verdict(m, base, key, resolution)
        lines.append(
            f"| {cell(label)} | {fmt(m.pooled[key], m.error(key))} | {fmt(base.pooled[key], base.error(key))} "
            f"| {fmt(d, e)} | {say} | {cell(shows(m, key, holds) and claim + ': ' + shows(m, key, holds))} |"
        )
    return lines


def short(d: float, e: float, say: str) -> str:
    """A verdict in a few words, for the overview."""
    if say.startswith("changes"):
        return f"changes {d:+.2g} ({abs(d / e):.0f} err{', small' if 'resolution' in say else ''})"
    return say.split(" (")[0]


def overview(found: list[Measured], base: Measured) -> list[str]:
    """One row per measure, one column per variant and strength: the verdict alone."""
    variants = [m for m in found if m is not base]
    lines = [
        "| measure | " + " | ".join(m.config.label for m in variants) + " |",
        "| --- |" + " --- |" * len(variants),
    ]
    for key, label, _, resolution, _ in MEASURES:
        says = [short(*verdict(m, base, key, resolution)) for m in variants]
        lines.append(f"| {cell(label)} | " + " | ".join(says) + " |")
    lines += [
        "",
        "| the paper's finding (rule) | " + " | ".join(m.config.label for m in found) + " |",
        "| --- |" + " --- |" * len(found),
    ]
    for key, _, claim, _, holds in MEASURES:
        if holds is not None:
            lines.append(f"| {cell(claim)} ({key}) | " + " | ".join(shows(m, key, holds) for m in found) + " |")
    return lines


def analyse(root: Path, configs: list[Config], markdown: Path | None) -> list[Measured]:
    found = [m for m in (measure_config(root, c) for c in configs) if m is not None]
    base = next((m for m in found if m.config.variant == "baseline"), None)
    lines = overview(found, base) + [""] if base is not None and len(found) > 1 else []
    for m in found:
        lines += table(m, base) + [""]
    text = "\n".join(lines)
    print(text)
    if markdown is not None:
        markdown.write_text(text)
    return found


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=["run", "analyse"])
    ap.add_argument("--root", type=Path, default=ROOT, help=f"where the groups' summaries go (default {ROOT})")
    ap.add_argument("--configs", nargs="+", default=[c.name for c in CONFIGS], choices=list(BY_NAME))
    ap.add_argument("--groups", type=int, default=GROUPS, help=f"groups per configuration (default {GROUPS})")
    ap.add_argument("--rows", type=int, help="override the scenes' rows (and measure at the bottom row)")
    ap.add_argument("--runs", type=int, help="override the scenes' piles per group")
    ap.add_argument("--backend", choices=["cpu", "cuda"], help="run: the scenes' backend (default: the scenes')")
    ap.add_argument("--markdown", type=Path, help="analyse: also write the tables to this file")
    a = ap.parse_args(argv)
    configs = [BY_NAME[n] for n in a.configs]
    if a.step == "run":
        run(a.root, configs, a.groups, a.rows, a.runs, a.backend)
    else:
        analyse(a.root, configs, a.markdown)


if __name__ == "__main__":
    main()
