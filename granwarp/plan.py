"""A Plan says which effects and observables a kernel is built with.

It is the compile-time half of a scene: every field is a `wp.static` switch in the kernel
factory, so what a scene does not ask for is not in the generated code at all. Runtime
parameters (seed, angles, weight, tolerance, sizes) travel separately, in `Params`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

ERR_OK = 0
ERR_NOT_CONVERGED = 1
ERR_NONFINITE = 2
ERR_CAPACITY = 3
ERR_FIELD = 4
ERR_FORCE_SITE = 5


@dataclass(frozen=True)
class Plan:
    model: str = "vector"           # "vector" (Narayan's model) | "q" (the scalar q-model)
    geometry: str = "pile"          # "pile" (open rows that grow buttresses) | "layer" (periodic strip)
    precision: str = "float64"      # "float64" | "float32"
    field: str = "hash"             # "hash" (random field), "constant" (perfect lattice), "array" (given angles)
    rollover: bool = True           # the rollover fixpoint; off: linear model, bonds may pull
    weight: bool = True             # grains weigh W
    top_load: str = "none"          # layer only: "none" | "uniform" | "point"
    widths: bool = True             # per-row widths w(r)
    floor: bool = True              # bottom-row floor forces
    diagnostics: bool = True        # rolling sites and fixpoint iterations per row, largest residual
    network: bool = False           # every row's forces, for small piles and for solve_pile
    stress: bool = False            # coarse-grained stress in windows, at the measured depths
    forces: bool = False            # P(f) histogram, arching and adjacent-load sums, at the measured depths
    chains: bool = False            # force chains per row (bonds above c x their row's mean)
    response: bool = False          # an extra force on one site (scaled per pile entry); loads kept at the depths
    extra: frozenset = frozenset()  # the flags of registered observables that have no field here, turned on

    def __post_init__(self):
        checks = {
            "model": ("vector", "q"),
            "geometry": ("pile", "layer"),
            "precision": ("float64", "float32"),
            "field": ("hash", "constant", "array"),
            "top_load": ("none", "uniform", "point"),
        }
        for name, allowed in checks.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"Plan.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.top_load != "none" and self.geometry != "layer":
            raise ValueError("a top load needs the layer geometry")
        if self.model == "q" and (self.rollover or self.stress or self.field == "array"):
            raise ValueError("the q-model has no rollover, no stress tensor and no angle field")


def with_flags(plan: Plan, **flags: bool) -> Plan:
    """The plan with observables' flags set: a Plan field, or a name in Plan.extra."""
    fields = {k: v for k, v in flags.items() if k in Plan.__dataclass_fields__}
    extra = set(plan.extra)
    for k, v in flags.items():
        if k not in fields:
            (extra.add if v else extra.discard)(k)
    return replace(plan, **fields, extra=frozenset(extra))


@dataclass(frozen=True)
class Params:
    """Runtime parameters shared by every pile of a run."""

    rows: int
    seed: int = 0
    theta_min: float = 0.5235987755982988    # radians
    theta_max: float = 1.0471975511965976
    weight: float = 1.0
    tolerance: float = 1e-12
    max_iterations: int = 10_000
    layer_width: int = 0                     # sites per row of a layer
    top_load: float = 0.0                    # force on each top site (uniform) or on one (point)
    top_load_site: int = 0
    depths: tuple[int, ...] = ()             # row indices where stress and P(f) are measured
    window: int = 20                         # sites per stress window
    chain_factor: float = 4.0                # chains: bonds above chain_factor x their row's mean
    force_row: int = -1                      # response: the row of the site that gets the extra force
    force_k: int = 0                         # its k (x = k / 2)
    force_ux: float = 0.0                    # the force's direction: (sin phi, cos phi), phi from the vertical
    force_uy: float = 1.0
    extras: tuple = ()                       # ((key, value), ...): registered observables' scene keys
