"""The model's components: one module per kind of piece, their variants listed once here.

A component (base.Component says what it declares) is one interchangeable piece of the physics: the
angle field (angle_field.py: today's independent, constant and given fields; displaced.py), the contact
law (contact.py: horizontal links; tilted.py), the rollover rule (rollover.py). A Plan names one of each (Plan.field_mode,
Plan.contact, Plan.rollover_rule); `parts_of(plan)` gives the kernels their instances, and scene.py
reads, checks and writes back their keys generically. Adding a variant is its class and one line of
REGISTRY, or `register(ToyField())` from outside the package as tests/toy_field.py does
(docs/contributing.md, "Adding a model component").
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.plan import ContactMode, FieldMode, Params, RolloverMode
from .angle_field import ArrayField, ConstantField, IndependentField
from .base import AngleField, Component, ComponentKind, ContactLaw, RolloverRule
from .contact import HorizontalLink
from .displaced import DisplacedField, displacement_bound
from .reangle import ReangleRollover
from .rollover import StandardRollover
from .tilted import TiltedLink

REGISTRY: list[Component] = [
    IndependentField(),
    ConstantField(),
    ArrayField(),
    DisplacedField(),
    HorizontalLink(),
    TiltedLink(),
    StandardRollover(),
    ReangleRollover(),
]

# each kind's variant where a scene or plan names none: today's model
DEFAULTS = {
    ComponentKind.FIELD: FieldMode.INDEPENDENT,
    ComponentKind.CONTACT: ContactMode.HORIZONTAL,
    ComponentKind.ROLLOVER: RolloverMode.STANDARD,
}
# the scene key that names a kind's variant (a kind without one takes the variant whose keys are set)
SELECTORS = {ComponentKind.FIELD: "angles.field"}


def register(component: Component) -> Component:
    """Add a variant (or replace the registered one of the same kind and name); returns it."""
    for i, c in enumerate(REGISTRY):
        if c.kind == component.kind and c.name == component.name:
            REGISTRY[i] = component
            return component
    REGISTRY.append(component)
    return component


def variants(kind: ComponentKind) -> list[Component]:
    return [c for c in REGISTRY if c.kind == kind]


def component(kind: ComponentKind, name: str) -> Component:
    for c in REGISTRY:
        if c.kind == kind and c.name == name:
            return c
    names = ", ".join(repr(str(c.name)) for c in variants(kind))
    raise ValueError(f"no registered {kind} component {name!r} (registered: {names})")


class Parts(NamedTuple):
    """A plan's components, one of each kind (hashable: the kernel factories are cached on them)."""

    field: AngleField
    contact: ContactLaw
    rollover: RolloverRule


def parts_of(plan) -> Parts:
    """The registered components a plan names; a plan whose model refuses one is refused."""
    parts = Parts(
        component(ComponentKind.FIELD, plan.field_mode),
        component(ComponentKind.CONTACT, plan.contact),
        component(ComponentKind.ROLLOVER, plan.rollover_rule),
    )
    for c in parts:
        why = c.refusal(plan.model, plan.geometry)
        if why:
            raise ValueError(f"Plan.{_PLAN_FIELD[c.kind]} = {str(c.name)!r}: {why}")
    return parts


_PLAN_FIELD = {
    ComponentKind.FIELD: "field_mode",
    ComponentKind.CONTACT: "contact",
    ComponentKind.ROLLOVER: "rollover_rule",
}


def selector_key(kind: ComponentKind) -> dict:
    """A kind's selector key as a scene key: key -> (default, type, rule, allowed)."""
    key = SELECTORS[kind]
    names = [str(c.name) for c in variants(kind) if getattr(c, "from_scene", True)]
    allowed = " or ".join(repr(n) for n in names)
    return {key: (str(DEFAULTS[kind]), str, lambda v: v in names, allowed)}


def scene_keys() -> dict:
    """Every registered component's scene keys and the kinds' selectors: key -> (default, type, rule, allowed)."""
    keys = {}
    for kind in SELECTORS:
        keys.update(selector_key(kind))
    for c in REGISTRY:
        keys.update(c.scene_keys)
    return keys


def choose(values: dict, disorder: bool = True) -> dict:
    """kind -> the variant a scene with these key values asks for, and the problems of that choice.

    The field's "independent" without disorder (effects.disorder = false) is the perfect lattice."""
    chosen, problems = {}, []
    for kind in ComponentKind:
        if kind in SELECTORS:
            name = values.get(SELECTORS[kind], DEFAULTS[kind])
            if kind == ComponentKind.FIELD and name == FieldMode.INDEPENDENT and not disorder:
                name = FieldMode.CONSTANT
            c = component(kind, name)
        else:
            on = [c for c in variants(kind) if c.chosen(values)]
            if len(on) > 1:
                problems.append(f"{kind}: {', '.join(repr(str(c.name)) for c in on)} cannot be combined")
            c = on[0] if on else component(kind, DEFAULTS[kind])
        chosen[kind] = c
    for c in REGISTRY:
        if c is not chosen[c.kind]:
            for key, (default, *_) in c.scene_keys.items():
                if key in values and values[key] != default and not any(key in o.scene_keys for o in chosen.values()):
                    problems.append(f"{key}: belongs to the {c.kind} {str(c.name)!r}, which this scene does not use")
    return chosen, problems


def angles_numpy(seed: int, pile, r, k, theta_min: float, theta_max: float, field=FieldMode.INDEPENDENT, options=()):
    """theta1, theta2 (radians) of sites (r, k) of a pile, exactly as the kernels draw them with this field
    (a registered angle field's name; options: its keys' values, {"angles.displacement": 0.1})."""
    params = Params(rows=1, seed=seed, theta_min=theta_min, theta_max=theta_max, options=tuple(dict(options).items()))
    return component(ComponentKind.FIELD, field).numpy(seed, pile, r, k, params)


def pile_field(
    seed: int,
    pile: int,
    rows: int,
    half_width: int,
    theta_min: float,
    theta_max: float,
    field=FieldMode.INDEPENDENT,
    options=(),
):
    """theta1, theta2 of shape (rows, 2*half_width+1), column k + half_width, for `solve_pile`."""
    r, k = np.meshgrid(np.arange(rows), np.arange(-half_width, half_width + 1), indexing="ij")
    return angles_numpy(seed, pile, r, k, theta_min, theta_max, field, options)


__all__ = [
    "REGISTRY",
    "DEFAULTS",
    "SELECTORS",
    "Component",
    "ComponentKind",
    "AngleField",
    "ContactLaw",
    "RolloverRule",
    "Parts",
    "register",
    "component",
    "variants",
    "parts_of",
    "scene_keys",
    "choose",
    "angles_numpy",
    "pile_field",
    "displacement_bound",
]
