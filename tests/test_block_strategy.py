"""The block strategy (a block of threads per pile, for CUDA) gives the CPU strategy's piles.

It runs here on Warp's cooperative CPU blocks; benchmarks/gpu_check.py runs the same comparison on a GPU.
"""

import numpy as np
import pytest

import granwarp as gw
from granwarp.core.plan import FieldMode, Launch, Params, Plan
from granwarp.engine.batch import run_batch
from granwarp.workflows.solve import network_rows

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
@pytest.mark.parametrize(
    "extra",
    [
        "",
        "[angles]\nmin_deg = 0.6\nmax_deg = 89.4\n",
        "[effects]\nrollover = false\n",
        '[run]\nprecision = "float32"\n',
    ],
)
def test_block_strategy_matches_thread_strategy(extra, block_dim):
    text = BASE + extra
    if "[run]" in extra:
        text = text.replace(
            '[run]\nprecision = "float32"\n',
            f'[run]\nprecision = "float32"\nblock_dim = {block_dim}\nstrategy = "block"\n',
        )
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
    text = (
        'name = "l"\ngeometry = "layer"\nrows = 120\nruns = 4\n[layer]\nwidth = 24\n'
        "[observables]\nforce_distribution = true\nchains = true\n"
    )
    a = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "thread"\n'), networks=4)
    b = gw.simulate(gw.parse_scene(text + '[run]\nstrategy = "block"\nblock_dim = 8\n'), networks=4)
    compare_piles(a, b, 1e-12)
    from pathlib import Path

    data = np.load(Path(__file__).parent / "data" / "slow_pushes.npz")
    plan = Plan(field_mode=FieldMode.ARRAY, observables={"widths", "diagnostics"}, network=True)
    params = Params(rows=data["theta1"].shape[0])
    angles = (data["theta1"], data["theta2"])
    x = run_batch(plan, params, np.array([0]), capacity=data["theta1"].shape[1] + 1, angles=angles)
    y = run_batch(
        plan, params, np.array([0]), capacity=data["theta1"].shape[1] + 1, angles=angles, launch=Launch("block", 4)
    )
    for rx, ry in zip(network_rows(x), network_rows(y)):
        np.testing.assert_allclose(ry.f1, rx.f1, rtol=0, atol=1e-12 * rx.V.max())
        np.testing.assert_allclose(ry.L, rx.L, rtol=0, atol=1e-12 * rx.V.max())


def test_block_strategy_reports_unconverged_rows():
    text = BASE + '[solver]\nmax_iterations = 1\n[run]\nstrategy = "block"\nblock_dim = 4\n'
    with pytest.raises(gw.SolverError, match=r"pile \d+, row \d+: rollover fixpoint did not converge"):
        gw.simulate(gw.parse_scene(text))


def _lane_run_kernel(periodic):
    import warp as wp

    from granwarp.core.plan import ContactMode
    from granwarp.kernels.row_solver import make_row_solver
    from granwarp.model import ComponentKind, component

    contact = component(ComponentKind.CONTACT, ContactMode.HORIZONTAL)
    push_residual = contact.funcs(wp.float64, periodic).push_residual
    sv = make_row_solver(wp.float64, periodic, contact)
    zero = wp.float64(0.0)

    @wp.func
    def owned(
        p: int,
        t: int,
        a: int,
        b: int,
        rb: wp.float64,
        lb: wp.float64,
        s0: int,
        n: int,
        Ax: wp.array2d(dtype=wp.float64),
        hi: wp.array2d(dtype=wp.float64),
        lo: wp.array2d(dtype=wp.float64),
        R: wp.array2d(dtype=wp.float64),
        L: wp.array2d(dtype=wp.float64),
    ):
        Rl = rb
        if t > a:
            Rl = sv.push_left_of(p, t, s0, n, R)
        Lr = lb
        if t < b - 1:
            Lr = sv.push_right_of(p, t, s0, n, L)
        sv.update_contact(p, t, s0, n, 0, Rl, Lr, Ax, hi, lo, R, L)

    @wp.kernel(module="unique")
    def lane_runs(
        c_lo: wp.array(dtype=int),
        c_hi: wp.array(dtype=int),
        s0: int,
        n: int,
        Ax: wp.array2d(dtype=wp.float64),
        hi: wp.array2d(dtype=wp.float64),
        lo: wp.array2d(dtype=wp.float64),
        R1: wp.array2d(dtype=wp.float64),
        L1: wp.array2d(dtype=wp.float64),
        R2: wp.array2d(dtype=wp.float64),
        L2: wp.array2d(dtype=wp.float64),
        fused: wp.array(dtype=wp.float64),
        direct: wp.array(dtype=wp.float64),
        pair: int,
    ):
        p = wp.tid()
        a = c_lo[p]
        b = c_hi[p]
        rb = sv.push_left_of(p, a, s0, n, R1)
        lb = sv.push_right_of(p, b - 1, s0, n, L1)
        # contact by contact, every input read from the buffers (the block strategy's "reload")
        for t in range(a, b * pair + a * (1 - pair)):
            owned(p, t, a, b, rb, lb, s0, n, Ax, hi, lo, R1, L1)
        for i in range(b - a):
            owned(p, b - 1 - i, a, b, rb, lb, s0, n, Ax, hi, lo, R1, L1)
        # the register-carrying runs, and the residual their backward sweep takes on the way
        if pair == 1:
            sv.run_forward(p, a, b, rb, lb, s0, n, 0, Ax, hi, lo, R2, L2)
        loc, chk = sv.run_backward(p, a, b, rb, lb, s0, n, 0, Ax, hi, lo, R2, L2)
        fused[p] = loc
        res = zero
        for j in range(a + 1, b):
            g = sv.received_x(p, j, s0, n, 0, Ax, R2, L2)
            res = wp.max(res, push_residual(R2[p, s0 + j], L2[p, s0 + j], g, hi[p, s0 + j], lo[p, s0 + j]))
        direct[p] = res

    return lane_runs


@pytest.mark.parametrize("pair", [1, 0])
@pytest.mark.parametrize("periodic", [False, True])
def test_lane_runs_match_contact_by_contact_on_random_rows(periodic, pair):
    # far from converged rows (random loads and pushes), so that the pushes move: the carried runs must
    # give the contact-by-contact bits, and the residual the backward sweep takes must be the SPEC's
    # residual of the sites it leaves final. After a whole pair that residual is zero inside all but a
    # few runs in a thousand (what keeps a row from converging is mostly at the runs' and the row's
    # ends); after a backward sweep alone (pair = 0) it is not, which tests the residual itself.
    import warp as wp

    from granwarp.core.runtime import init_warp

    init_warp()
    n, s0, cap = 12, 3, 20
    runs = (
        [(0, 4), (3, 9), (0, 12), (9, 12), (5, 6), (2, 4)]
        if periodic
        else [(-1, 3), (2, 7), (5, 12), (-1, 12), (4, 5), (11, 12), (-1, 0), (-1, 1)]
    )
    P = len(runs) * 400
    rng = np.random.default_rng(5)
    arr = {k: rng.uniform(-1, 1, (P, cap)) for k in ("Ax",)}
    arr.update({k: rng.uniform(0.2, 1.5, (P, cap)) for k in ("hi", "lo")})
    arr.update({k: rng.uniform(0.0, 1.0, (P, cap)) * (rng.random((P, cap)) < 0.6) for k in ("R", "L")})
    c_lo = np.array([r[0] for r in runs] * 400, dtype=np.int32)
    c_hi = np.array([r[1] for r in runs] * 400, dtype=np.int32)
    f64 = lambda x: wp.array(np.ascontiguousarray(x), dtype=wp.float64, device="cpu")  # noqa: E731
    R1, L1, R2, L2 = f64(arr["R"]), f64(arr["L"]), f64(arr["R"]), f64(arr["L"])
    fused, direct = wp.zeros(P, dtype=wp.float64, device="cpu"), wp.zeros(P, dtype=wp.float64, device="cpu")
    wp.launch(
        _lane_run_kernel(periodic),
        dim=P,
        device="cpu",
        inputs=[
            wp.array(c_lo, dtype=int, device="cpu"),
            wp.array(c_hi, dtype=int, device="cpu"),
            s0,
            n,
            f64(arr["Ax"]),
            f64(arr["hi"]),
            f64(arr["lo"]),
            R1,
            L1,
            R2,
            L2,
            fused,
            direct,
            pair,
        ],
    )
    assert R1.numpy().tobytes() == R2.numpy().tobytes()
    assert L1.numpy().tobytes() == L2.numpy().tobytes()
    assert not np.array_equal(R1.numpy(), arr["R"])  # the sweeps did move the pushes
    d, f = direct.numpy(), fused.numpy()
    if pair == 0:
        assert (d[c_hi - c_lo >= 3] > 1e-3).mean() > 0.5  # interior residual left to find
    else:
        assert (d == 0).mean() > 0.99  # a pair leaves nearly every run exact inside
    assert f.tobytes() == d.tobytes()
