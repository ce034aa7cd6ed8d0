"""The model's components (granwarp/model/): a variant registered from outside the package runs from a
scene, today's model is the components' defaults, and a component that a model cannot take is refused."""

import numpy as np
import pytest

import granwarp as gw
from granwarp import model
from granwarp.core.plan import FieldMode, Plan
from granwarp.scene import result_key, scene_to_dict

SCENE = 'name = "toy"\nrows = 24\nruns = 2\nseed = 5\n'


@pytest.fixture
def toy():
    """tests/toy_field.py registered (it registers itself when imported), and the registry as it was after."""
    saved = list(model.REGISTRY)
    import toy_field

    model.register(toy_field.TOY)
    yield toy_field.TOY
    model.REGISTRY[:] = saved


def test_a_field_registered_from_outside_runs_a_pile_from_a_scene(toy):
    # catches: a scene key or a Plan value that does not reach the kernels (the pile would be the
    # independent field's), and a twin that is not the device's field
    scene = gw.parse_scene(SCENE + '[angles]\nfield = "toy"\ntoy_step = 0.15\n')
    assert scene.plan().field_mode == "toy"
    res = gw.simulate(scene, piles=[1], networks=1)
    opts = {"angles.toy_step": 0.15}
    t1, t2 = model.pile_field(scene.seed, 1, scene.rows, 2 * scene.rows, scene.theta_min, scene.theta_max, "toy", opts)
    assert t1[2, 0] == pytest.approx(scene.theta_min + 0.3)
    for a, b in zip(res.networks[1], gw.solve_pile(t1, t2)):
        for name in ("k", "V", "f1", "f2", "R", "L"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    # its key is checked as the package's own are, and belongs to it
    with pytest.raises(gw.SceneError, match=r"angles\.toy_step: must be a number of radians in 0 \.\. 0\.2"):
        gw.parse_scene(SCENE + '[angles]\nfield = "toy"\ntoy_step = 0.5\n')
    with pytest.raises(gw.SceneError, match=r"angles\.toy_step: belongs to the field 'toy'"):
        gw.parse_scene(SCENE + "[angles]\ntoy_step = 0.15\n")
    # it gives no q, so the q-model refuses it by its declaration
    with pytest.raises(gw.SceneError, match=r"angles\.field: the 'toy' angle field gives no q"):
        gw.parse_scene(SCENE + 'model = "q"\n[effects]\nrollover = false\n[angles]\nfield = "toy"\n')


def test_an_unknown_field_is_refused_with_the_registered_names():
    with pytest.raises(gw.SceneError, match=r"angles\.field: must be 'independent' or 'displaced', got 'toy'"):
        gw.parse_scene(SCENE + '[angles]\nfield = "toy"\n')
    with pytest.raises(ValueError, match=r"no registered field component 'toy' \(registered: 'independent'"):
        model.parts_of(Plan(field_mode="toy"))


def test_todays_model_is_every_components_default():
    # catches: a component key written at its default (every result_key and fingerprint would change)
    # or a default that is not today's field
    scene = gw.parse_scene(SCENE)
    d = scene_to_dict(scene)
    assert "field" not in d["angles"] and "displacement" not in d["angles"] and "rollover" not in d
    plan = scene.plan()
    assert (plan.field_mode, plan.contact, plan.rollover_rule) == ("independent", "horizontal", "standard")
    perfect = gw.parse_scene(SCENE + "[effects]\ndisorder = false\n")
    assert perfect.plan().field_mode == FieldMode.CONSTANT
    explicit = gw.parse_scene(SCENE + '[angles]\nfield = "independent"\n')
    assert result_key(explicit) == result_key(scene)


def test_the_q_model_takes_q_from_its_field():
    # catches the trap of a q-model whose field gives no q running with q = 1/2 everywhere
    with pytest.raises(ValueError, match=r"Plan\.field_mode = 'array': the 'array' angle field gives no q"):
        model.parts_of(Plan(model="q", rollover=False, field_mode=FieldMode.ARRAY))
    q = gw.simulate(gw.parse_scene(SCENE + 'model = "q"\n[effects]\nrollover = false\n'), piles=[0], networks=1)
    bottom = q.networks[0][-1]
    frac = bottom.f1 / bottom.V
    assert np.all((frac >= 0) & (frac < 1)) and np.std(frac) > 0.1  # q uniform on [0, 1), not 1/2


def test_a_field_the_plan_does_not_name_is_not_in_its_code():
    # catches a component built into every kernel (a runtime branch instead of a build-time choice)
    from test_specialisation import generated_source

    default = generated_source(Plan())
    displaced = generated_source(Plan(field_mode=FieldMode.DISPLACED))
    assert "IndependentField" in default and "DisplacedField" not in default
    assert "DisplacedField" in displaced and "IndependentField" not in displaced
