"""Pile widths: w(r), lambda(r) = (r + 1) / <w(r)>, and the angle of repose.

Host only: every kernel writes each row's width (Outputs.widths), which is also what counts the sites
solved, so this observable has no device part.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import plotting
from ..stats.moments import Moments
from ..stats.variables import Var
from .base import Observable


class WidthsObservable(Observable):
    name = "widths"

    flag = "widths"
    scene_keys = {"widths": (True, bool, None, "true or false")}
    written = True
    paper = True

    def refusal(self, model, geometry):
        return "only for geometry = 'pile' (a layer's rows have a fixed width)" if geometry == "layer" else None

    def scene_dict(self, scene):
        return super().scene_dict(scene) if scene.geometry == "pile" else {}

    def figures(self):
        return [(fig_lambda, ("lambda_row", "lambda", "alpha_deg"))]

    def accumulator(self, scene):
        return WidthStats(scene.rows, scene.theta_mean)


class WidthStats:
    """w(r), lambda(r) = (r + 1) / <w(r)> and the angle of repose tan(alpha) = lambda(M-1) tan(theta_mean)."""

    name = "widths"
    # what a checkpoint's shard saves (engine/shard_data.py); the other attributes come from the scene
    state_fields = ("w",)

    def __init__(self, rows: int, theta_mean: float):
        self.theta_mean = theta_mean
        self.w = Moments.zeros(rows)

    def add(self, out) -> None:
        self.w.add(out.widths)

    def merge(self, other: WidthStats) -> WidthStats:
        m = WidthStats(self.w.shape[0], self.theta_mean)
        m.w = self.w.merged(other.w)
        return m

    def lambda_row(self) -> tuple[np.ndarray, np.ndarray]:
        r1 = np.arange(1, self.w.shape[0] + 1)
        mean, se = self.w.mean(), self.w.stderr()
        lam = r1 / mean
        return lam, lam * se / mean

    @property
    def lambda_(self) -> tuple[float, float]:
        lam, se = self.lambda_row()
        return float(lam[-1]), float(se[-1])

    @property
    def alpha_deg(self) -> tuple[float, float]:
        lam, se = self.lambda_
        t = math.tan(self.theta_mean)
        alpha = math.atan(lam * t)
        return math.degrees(alpha), math.degrees(t * se / (1 + (lam * t) ** 2))

    def variables(self) -> dict[str, Var]:
        lam_r, lam_r_se = self.lambda_row()
        lam, lam_se = self.lambda_
        alpha, alpha_se = self.alpha_deg
        return {
            "width_mean": Var(("row",), self.w.mean()),
            "width_mean_se": Var(("row",), self.w.stderr()),
            "lambda_row": Var(("row",), lam_r),
            "lambda_row_se": Var(("row",), lam_r_se),
            "lambda": Var((), np.float64(lam)),
            "lambda_se": Var((), np.float64(lam_se)),
            "alpha_deg": Var((), np.float64(alpha)),
            "alpha_deg_se": Var((), np.float64(alpha_se)),
        }


# ---- its figure for `granwarp report` (report.py draws it where a summary has the variables it needs) ----


def fig_lambda(plt, v, attrs, out, fmt="png"):
    r = v["row"]
    fig, ax = plt.subplots(figsize=(7, 4))
    plotting.band(ax, r, v["lambda_row"], v.get("lambda_row_se"), r"$\lambda(r) = (r+1)/\langle w(r)\rangle$")
    if "rolling_fraction" in v:
        ax.plot(r, v["rolling_fraction"], label="fraction of sites that roll")
    ax.set_xlabel("row $r$")
    ax.set_ylabel(r"$\lambda(r)$; fraction of sites")
    ax.set_ylim(0, 1.05)
    ax.set_title(
        rf"$\lambda$ = {float(v['lambda']):.4f} $\pm$ {float(v['lambda_se']):.4f}, $\alpha$ = "
        f"{float(v['alpha_deg']):.2f} deg\n{plotting.title(attrs)}"
    )
    ax.legend()
    return plotting.save(fig, out / "lambda.png", fmt)
