"""The block strategy (a block of threads per pile, for CUDA) gives the CPU strategy's piles.

It runs here on Warp's cooperative CPU blocks; benchmarks/gpu_check.py runs the same comparison on a GPU.
"""

import numpy as np
import pytest

import granwarp as gw
from granwarp.engine import run_batch
from granwarp.plan import Params, Plan
from granwarp.solve import network_rows

BASE = """name = "blk"
rows = 80
runs = 5
seed = 12
[observables]
stress = true
window = 7
force_distribution = true
depths = [40, 80]
chains = true
"""


def compare_piles(a, b, tol):
    worst = 0.0
    for pid in a.networks:
        for x, y in zip(a.networks[pid], b.networks[pid]):
            assert np.array_equal(x.k, y.k), f"pile {pid}: rows differ"
            for f in ("V", "Ax", "f1", "f2", "R", "L"):
                worst = max(worst, np.abs(getattr(x, f) - getattr(y, f)).max() / x.V.max())
    assert worst <= tol, worst
    return worst


@pytest.mark.parametrize("block_dim", [4, 16])
@pytest.mark.parametrize("extra", ["", "[angles]\nmin_deg = 0.6\nmax_deg = 89.4\n",
                                   "[effects]\nrollover = false\n", '[run]\nprecision = "float32"\n'])
def test_block_strategy_matches_thread_strategy(extra, block_dim):
    text = BASE + extra
    if "[run]" in extra:
        text = text.replace('[run]\nprecision = "float32"\n', f'[run]\nprecision = "float32"\nblock_dim = {block_dim}\nstrategy = "block"\n')
    else:
        text += f'[run]\nstrategy = "block"\nblock_dim = {block_dim}\n'
    block = gw.simulate(gw.parse_scene(text), networks=5)
    thread = gw.simulate(gw.parse_scene(text.replace('strategy = "block"', 'strategy = "thread"')), networks=5)
    compare_piles(thread, block, 1e-9 if "float32" not in extra else 1e-5)
    va, vb = thread.variables(), block.variables()
    for name in va:
        if name.startswith("iterations"):
            continue  # sweep counts belong to the strategy, not to the pile
        rtol = 1e-9 if "float32" not in extra else 1e-4
        scale = max(1.0, float(np.nanmax(np.abs(va[name].data))))
        if name.endswith("_se"):
            # delta-method errors carry the round-off of a numerical gradient of their base quantity
            base = va.get(name[:-3]) or va.get(name[:-3] + "_mean")
            rtol, scale = max(rtol, 1e-6), max(scale, float(np.nanmax(np.abs(base.data))) * 1e3)
        np.testing.assert_allclose(vb[name].data, va[name].data, rtol=rtol, atol=1e-9 * scale, err_msg=name)


def test_block_strategy_on_a_layer_and_the_slow_field():
    text = ('name = "l"\ngeometry = "layer"\nrows = 120\nruns = 4\n[layer]\nwidth = 24\n'
            '[observables]\nforce_distribution = true\nchains = true\n')
    a = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "thread"\n'), networks=4)
    b = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "block"\nblock_dim = 8\n'), networks=4)
    compare_piles(a, b, 1e-12)
    from pathlib import Path

    data = np.load(Path(__file__).parent / "data" / "slow_pushes.npz")
    plan = Plan(field="array", widths=True, floor=False, diagnostics=True, network=True)
    params = Params(rows=data["theta1"].shape[0])
    field = (data["theta1"], data["theta2"])
    x = run_batch(plan, params, np.array([0]), capacity=data["theta1"].shape[1] + 1, field=field)
    y = run_batch(plan, params, np.array([0]), capacity=data["theta1"].shape[1] + 1, field=field,
                  strategy="block", block_dim=4)
    for rx, ry in zip(network_rows(x), network_rows(y)):
        np.testing.assert_allclose(ry.f1, rx.f1, rtol=0, atol=1e-12 * rx.V.max())
        np.testing.assert_allclose(ry.L, rx.L, rtol=0, atol=1e-12 * rx.V.max())


def test_block_strategy_reports_unconverged_rows():
    text = BASE + '[solver]\nmax_iterations = 1\n[run]\nstrategy = "block"\nblock_dim = 4\n'
    with pytest.raises(gw.SolverError, match=r"pile \d+, row \d+: rollover fixpoint did not converge"):
        gw.simulate(gw.parse_scene(text))


@pytest.mark.parametrize("sweep", ["lean", "carry"])
@pytest.mark.parametrize("body", [
    'rows = 90\n[angles]\nmin_deg = 10\nmax_deg = 80\n',
    'geometry = "layer"\nrows = 60\n[layer]\nwidth = 37\n',
])
def test_every_sweep_variant_gives_the_same_bits(monkeypatch, sweep, body):
    # the variants differ only in what a lane's run keeps in registers and which dead stores it skips
    import granwarp.block_strategy as bs

    text = f'name = "sw"\nruns = 3\nseed = 4\n{body}[run]\nstrategy = "block"\nblock_dim = 4\n'
    runs = {}
    for v in (sweep, "reload"):
        monkeypatch.setattr(bs, "SWEEP", v)
        runs[v] = gw.simulate(gw.parse_scene(text), networks=3)
    a, b = runs[sweep], runs["reload"]
    for pid in b.networks:
        for x, y in zip(a.networks[pid], b.networks[pid]):
            for f in ("V", "Ax", "f1", "f2", "R", "L"):
                assert getattr(x, f).tobytes() == getattr(y, f).tobytes(), (pid, f)
    va, vb = a.variables(), b.variables()
    assert all(va[k].data.tobytes() == vb[k].data.tobytes() for k in vb)
