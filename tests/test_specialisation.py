"""Only what a scene asks for is computed: disabled effects are not in the generated code."""

import glob
import os

import pytest
import warp as wp

from granwarp.core.plan import FieldMode, Plan, with_flags
from granwarp.engine.batch import prepare
from granwarp.kernels.thread import thread_kernel
from granwarp.observables import REGISTRY


def generated_source(plan: Plan) -> str:
    prepare(plan)
    sweep = thread_kernel(plan, REGISTRY)
    files = glob.glob(os.path.join(wp.config.kernel_cache_dir, f"wp_{sweep.module.name}_*", "*.cpp"))
    assert files, f"no generated source for {sweep.module.name}"
    with open(files[0]) as f:
        return f.read()


def test_no_rollover_kernel_has_no_fixpoint_loop():
    with_rollover = generated_source(Plan())
    without = generated_source(Plan(rollover=False))
    for name in ("run_forward", "run_backward", "row_residual", "contact_pushes"):
        assert name in with_rollover
        assert name not in without
    layer = generated_source(Plan(geometry="layer"))  # a ring sweeps its contacts one by one
    assert "sweep_pair" in layer and "solve_contact" in layer


def test_perfect_lattice_kernel_draws_no_random_numbers():
    assert "site_uniform" in generated_source(Plan())
    src = generated_source(Plan(field_mode=FieldMode.CONSTANT))
    assert "site_uniform" not in src and "site_key" not in src


def test_unrequested_observables_are_not_written():
    full = generated_source(Plan())
    bare = generated_source(with_flags(Plan(), floor=False, diagnostics=False))
    # the buffers stay in the Outputs struct, but no store to them is generated (Warp writes each
    # statement it generates code for as a comment above that code)
    for store in (
        "out.floor.fx[c.row.p, c.s] =",
        "out.floor.v[c.row.p, c.s] =",
        "out.diagnostics.rolled[rc.p, rc.r] =",
        "out.diagnostics.iters[rc.p, rc.r] =",
    ):
        assert f"// {store}" in full
        assert f"// {store}" not in bare


@pytest.mark.parametrize("name", [o.name for o in REGISTRY if o.data_type(wp.float64) is not None])
def test_each_observable_is_in_the_code_only_when_its_plan_flag_is_on(name):
    """Registry-wide: an observable's device code (every access to its Outputs struct) is generated
    only in a kernel whose plan turns it on."""
    o = next(o for o in REGISTRY if o.name == name)
    off = with_flags(Plan(), **{x.flag: False for x in REGISTRY})
    on = generated_source(with_flags(off, **{o.flag: True}))
    assert f"out.{name}." in on
    others = [x.name for x in REGISTRY if x.name != name and x.data_type(wp.float64) is not None]
    for other in others:
        assert f"out.{other}." not in on, other
    assert f"out.{name}." not in generated_source(off)
