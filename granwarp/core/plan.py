"""A Plan says which effects and observables a kernel is built with.

It is the compile-time half of a scene: every field is a `wp.static` switch in the kernel
factory, so what a scene does not ask for is not in the generated code at all. Runtime
parameters (seed, angles, weight, tolerance, sizes) travel separately, in `Params`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import IntEnum, StrEnum


class ModelKind(StrEnum):
    VECTOR = "vector"  # Narayan's model
    Q = "q"  # the scalar q-model


class Geometry(StrEnum):
    PILE = "pile"  # open rows that grow buttresses
    LAYER = "layer"  # a periodic strip


class Precision(StrEnum):
    FLOAT64 = "float64"
    FLOAT32 = "float32"


class FieldMode(StrEnum):
    """The registered angle fields of the package (model/; a variant registered from outside has its own name)."""

    INDEPENDENT = "independent"  # independent uniform angles (SPEC section 2)
    CONSTANT = "constant"  # the perfect lattice
    ARRAY = "array"  # angles given by the caller
    DISPLACED = "displaced"  # angles from randomly displaced grains


class ContactMode(StrEnum):
    HORIZONTAL = "horizontal"  # the horizontal link of SPEC section 3
    TILTED = "tilted"  # links at random angles (model/tilted.py)


class RolloverMode(StrEnum):
    STANDARD = "standard"  # the rollover rule of SPEC section 3
    REANGLE = "reangle"  # rolled grains' unbroken bonds turn towards the vertical (model/reangle.py)


class TopLoad(StrEnum):
    NONE = "none"
    UNIFORM = "uniform"
    POINT = "point"


class Strategy(StrEnum):
    THREAD = "thread"  # one thread per pile (the CPU's)
    BLOCK = "block"  # a block of threads per pile, parallel within rows (CUDA's)


class ErrorCode(IntEnum):
    """What stops a pile, as a kernel records it (the engine turns it into a SolverError)."""

    OK = 0
    NOT_CONVERGED = 1
    NONFINITE = 2
    CAPACITY = 3
    FIELD = 4
    FORCE_SITE = 5


# the codes as plain ints, for kernels (a Warp kernel captures ints, not enum members)
ERR_NOT_CONVERGED = int(ErrorCode.NOT_CONVERGED)
ERR_NONFINITE = int(ErrorCode.NONFINITE)
ERR_CAPACITY = int(ErrorCode.CAPACITY)
ERR_FIELD = int(ErrorCode.FIELD)
ERR_FORCE_SITE = int(ErrorCode.FORCE_SITE)


@dataclass(frozen=True)
class Launch:
    """How a batch's piles map to threads: the strategy, and the block strategy's threads per pile and
    register cap (0: the compiler's choice)."""

    strategy: Strategy = Strategy.THREAD
    block_dim: int = 128
    max_registers: int = 0

    def __post_init__(self):
        object.__setattr__(self, "strategy", Strategy(self.strategy))


# the observables a Plan builds in when it is not told (every scene's defaults, and the default Plan())
DEFAULT_OBSERVABLES = frozenset({"widths", "floor", "diagnostics"})


@dataclass(frozen=True)
class Plan:
    model: str = "vector"  # "vector" (Narayan's model) | "q" (the scalar q-model)
    geometry: str = "pile"  # "pile" (open rows that grow buttresses) | "layer" (periodic strip)
    precision: str = "float64"  # "float64" | "float32"
    # the model's components (model/): a registered angle field, contact law and rollover rule by name
    field_mode: str = FieldMode.INDEPENDENT
    contact: str = ContactMode.HORIZONTAL
    rollover_rule: str = RolloverMode.STANDARD
    rollover: bool = True  # the rollover fixpoint; off: linear model, bonds may pull
    weight: bool = True  # grains weigh W
    top_load: str = "none"  # layer only: "none" | "uniform" | "point"
    network: bool = False  # every row's forces, for small piles and for solve_pile
    # the flags (Observable.flag) of the registered observables built in; the registry's order, not
    # this set's, orders their hooks
    observables: frozenset = DEFAULT_OBSERVABLES

    def __post_init__(self):
        enums = {
            "model": ModelKind,
            "geometry": Geometry,
            "precision": Precision,
            "top_load": TopLoad,
        }
        for name, enum in enums.items():
            value = getattr(self, name)
            if value not in set(enum):
                raise ValueError(f"Plan.{name} must be one of {tuple(e.value for e in enum)}, got {value!r}")
            object.__setattr__(self, name, enum(value))
        # a component's name: the package's own as its enum member, one registered from outside as given
        # (model.parts_of checks that it is registered and that the model takes it)
        for name, enum in {"field_mode": FieldMode, "contact": ContactMode, "rollover_rule": RolloverMode}.items():
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ValueError(f"Plan.{name} must be a registered component's name, got {value!r}")
            object.__setattr__(self, name, enum(value) if value in set(enum) else str(value))
        object.__setattr__(self, "observables", frozenset(self.observables))
        if self.top_load != TopLoad.NONE and self.geometry != Geometry.LAYER:
            raise ValueError("a top load needs the layer geometry")
        if self.model == ModelKind.Q and self.rollover:
            raise ValueError("the q-model has no rollover")
        if self.rollover_rule != RolloverMode.STANDARD and not self.rollover:
            raise ValueError(f"the rollover rule {str(self.rollover_rule)!r} needs the rollover (Plan.rollover)")

    def has(self, flag: str) -> bool:
        return flag in self.observables


def with_flags(plan: Plan, **flags: bool) -> Plan:
    """The plan with these observables' flags set on (True) or off (False), the others as they were."""
    on = set(plan.observables)
    for k, v in flags.items():
        (on.add if v else on.discard)(k)
    return replace(plan, observables=frozenset(on))


def only(plan: Plan, flags) -> Plan:
    """The plan with exactly these observables on."""
    return replace(plan, observables=frozenset(flags))


@dataclass(frozen=True)
class Params:
    """Runtime parameters shared by every pile of a run."""

    rows: int
    seed: int = 0
    theta_min: float = 0.5235987755982988  # radians
    theta_max: float = 1.0471975511965976
    weight: float = 1.0
    tolerance: float = 1e-12
    max_iterations: int = 10_000
    layer_width: int = 0  # sites per row of a layer
    top_load: float = 0.0  # force on each top site (uniform) or on one (point)
    top_load_site: int = 0
    depths: tuple[int, ...] = ()  # row indices where the measured observables measure
    # ((key, value), ...): the observables' parameters (their scene keys, and what a workflow adds,
    # such as the response's force); an observable reads its own with `option`
    options: tuple = ()

    def option(self, key: str, default=None):
        for k, v in self.options:
            if k == key:
                return v
        return default


def slots_per_row(geometry: str, rows: int, layer_width: int = 0, widening: float = 1.0) -> int:
    """Slots per row buffer: a pile's rows are about 1.75 (r + 1) wide, centred; a layer's are fixed. A
    rollover rule under which rows grow wider asks for `widening` times the pile's buffer
    (RolloverRule.widening), so that a run rarely reruns a batch in a doubled buffer."""
    if geometry == "layer":
        return layer_width
    if widening != 1.0:
        return int(2 * rows * widening) + 32
    return 2 * rows + 32


def widest_row(geometry: str, rows: int, layer_width: int = 0, capacity: int = 0) -> int:
    """The most slots a run's row buffer can reach: its run.capacity where set, else twice
    growth_limit(rows), since a buffer (of any starting width, widened or not) is doubled
    (engine.batch.run_batch) only while it is at most growth_limit(rows) wide."""
    if capacity or geometry == "layer":
        return capacity or layer_width
    return 2 * growth_limit(rows)


def growth_limit(rows: int) -> int:
    """A row buffer that overflows is doubled while it is at most this wide (engine.batch.run_batch)."""
    return 64 * rows + 64


def row_capacity(plan: Plan, params: Params, widening: float = 1.0) -> int:
    return slots_per_row(plan.geometry, params.rows, params.layer_width, widening)


def v_scale_for(plan: Plan, params: Params, r: int) -> float:
    """A load scale of row r, near its mean V (the perfect lattice's (r + 2) W / 2 in a pile)."""
    W = params.weight if plan.weight else 0.0
    if plan.geometry == "layer":
        top = params.top_load * (1.0 if plan.top_load == "uniform" else 1.0 / params.layer_width)
        return (r + 1) * W + (top if plan.top_load != "none" else 0.0)
    return (r + 2) * W / 2
