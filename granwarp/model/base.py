"""What every model component is built from: the Component interface.

A model component is one interchangeable piece of the physics (SPEC sections 2 and 3): the angle field
that gives a site its bond angles (and the q-model its q), the contact law of the link a rolled grain
makes with its neighbour, the rollover rule. Each kind (ComponentKind) has one default variant, today's
model; a variant is one class, one instance of which is listed in REGISTRY (model/__init__.py) or
given to `register`.

A component declares, once:
- kind, name: its place; the name is its value of Plan (Plan.field_mode, Plan.contact, Plan.rollover_rule);
- scene_keys: its keys in a scene, "section.key" -> (default, type, rule or None, what is allowed),
  read, checked and written back by scene.py as the observables' keys are; they reach the device side
  as runtime parameters through Params.options (`option` reads one);
- chosen(values): whether a scene with these values of the registered keys asks for it (a kind with a
  selector key, such as angles.field, chooses by that key instead);
- refusal(model, geometry): why it cannot run with this model and geometry (None: it can);
- problems(values, ctx): its checks across keys (ctx: the scene's other keys, its raw table);
- data_type(T) / fill(data, params, given, device, empty): its field of the kernels' Model struct
  (Model.<kind>) and how a batch sets it (given: the caller's angle arrays, for the array field);
- funcs(T, periodic): its @wp.funcs, a SimpleNamespace (each kind says which, below);
- for an angle field, numpy(seed, pile, r, k, params): its host twin, bit for bit.

A component at its default changes nothing: its keys are left out of scene_to_dict (so result_key and
checkpoint fingerprints stay), and what a plan does not choose is not in the generated code.
"""

from __future__ import annotations

from enum import StrEnum
from types import SimpleNamespace


class ComponentKind(StrEnum):
    FIELD = "field"  # the angle field (and the q-model's q)
    CONTACT = "contact"  # the link a rolled grain makes with its neighbour
    ROLLOVER = "rollover"  # the rollover rule


class Component:
    kind: ComponentKind
    name: str = ""
    scene_keys: dict = {}  # "section.key" -> (default, type, rule or None, allowed)

    def default(self, key: str):
        return self.scene_keys[key][0]

    def chosen(self, values: dict) -> bool:
        """Whether a scene with these values asks for this variant: any of its keys away from its default."""
        return any(values.get(k, d[0]) != d[0] for k, d in self.scene_keys.items())

    def refusal(self, model: str, geometry: str) -> str | None:
        return None

    def problems(self, values: dict, ctx) -> list[str]:
        return []

    def option(self, params, key: str):
        """Its runtime parameter `key` for a batch: from Params.options, else its scene default."""
        return params.option(key, self.default(key))

    def data_type(self, T):
        return None

    def fill(self, data, params, given, device, empty):
        return data

    def funcs(self, T, periodic: bool) -> SimpleNamespace:
        return SimpleNamespace()

    def __repr__(self) -> str:
        return f"<{self.kind} component {str(self.name)!r}>"


class AngleField(Component):
    """The bond angles of every site, a pure function of (seed, pile, r, k).

    funcs(T, periodic) gives
      draw_angles(f, seed, pid, r, k) -> (theta1, theta2, ok): float64 radians; ok = 0 where the field
          does not cover the site (the pile stops with ErrorCode.FIELD); f: its Model.field struct;
      draw_q(f, seed, pid, r, k) -> float64: the q-model's q (only a field with gives_q).
    numpy(seed, pile, r, k, params) -> (theta1, theta2): the same angles on the host, bit for bit.
    """

    kind = ComponentKind.FIELD
    gives_q: bool = False  # it gives the q-model its q (else a q-model scene refuses it)
    from_scene: bool = True  # a value of angles.field (else chosen by other means: effects.disorder, solve_pile)

    def refusal(self, model: str, geometry: str) -> str | None:
        if model == "q" and not self.gives_q:
            return f"the {str(self.name)!r} angle field gives no q, so it cannot drive the q-model (model = 'q')"
        return None

    def numpy(self, seed: int, pile, r, k, params):
        raise NotImplementedError(f"the {str(self.name)!r} angle field has no host twin")


class ContactLaw(Component):
    """The link between neighbours of a row, through which a site pushes (SPEC section 3).

    funcs(T, periodic) gives
      contact_pushes(u, v) -> (R, L): one contact solved exactly with its outer neighbours held;
      push_residual(R, L, Gx, hi, lo): how far (R, L) are from the rollover equations.
    A law whose links are not horizontal says so with `tilted` (model/tilted.py: its funcs say what it
    gives instead); the kernels build its seams (kernels/row_solver.py, row_setup.py) only where a plan's
    law has it.
    """

    kind = ComponentKind.CONTACT
    tilted: bool = False


class RolloverRule(Component):
    """What rollover does to a site's bonds (SPEC section 3).

    funcs(T, periodic) gives
      capacity(V, c, s) -> the x-load a bond at angle (cos c, sin s) carries without tension under load V;
      with `reangles`, also reangled(f, theta) -> the new angle of a rolled grain's unbroken bond (f: its
          Model.rollover struct).
    A variant that changes a rolled grain's bonds inside the fixpoint says so with `reangles`: the kernels
    build its phase in (kernels/fixpoint.py: once a row with its buttresses is solved, every site that rolls
    and has not turned in its row takes reangled(f, theta) for its unbroken bond and its capacity, and the
    row is solved again, until no new site rolls) only where a plan's rule has it.
    widening(value) -> how much wider than today's a pile's rows grow under the rule (value(key): its keys'
    values), for the row buffers' first size.
    """

    kind = ComponentKind.ROLLOVER
    reangles: bool = False

    def widening(self, value) -> float:
        return 1.0
