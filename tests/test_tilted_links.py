"""Non-horizontal links (`contact.tilt_deg`, docs/model.md, "Non-horizontal links"): the link from a site
to its right neighbour at an angle phi, the pushes' vertical parts carried into the bonds' load. The
vector balance of every site, the rollover equations, the independent reference pile by pile, a small
pile solved by enumerating every rolling pattern, the two strategies, the forced law at zero tilt against
the horizontal one, the zero setting, the stress of the links, and the scene's refusals."""

import itertools
import math
import re

import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app
from granwarp.core.plan import ContactMode, Launch, Params, Plan
from granwarp.engine.batch import run_batch
from granwarp.model import ComponentKind, component, pile_field
from granwarp.model.tilted import TILT
from granwarp.scene import result_key
from granwarp.workflows.solve import network_rows

from reference import reference_tilted_pile, tilt_field

FIELDS = ("V", "Ax", "f1", "f2", "R", "L")
SEED = 7
WIDE = (0.01 * np.pi / 3, 1.49 * np.pi / 3)


def _params(rows, deg, lo=np.pi / 6, hi=np.pi / 3, width=0):
    opts = ((TILT, float(deg)),) if deg is not None else ()
    return Params(rows=rows, seed=SEED, theta_min=lo, theta_max=hi, layer_width=width, options=opts)


def _piles(rows, deg, piles=2, strategy="thread", contact=ContactMode.TILTED, geometry="pile", width=0, **kw):
    plan = Plan(contact=contact, geometry=geometry, observables={"widths", "diagnostics"}, network=True)
    launch = Launch(strategy=strategy, block_dim=8) if strategy == "block" else None
    out = run_batch(
        plan,
        _params(rows, deg, width=width, **kw),
        np.arange(piles),
        device="cpu",
        **({"launch": launch} if launch else {}),
    )
    return [network_rows(out, p) for p in range(piles)], out


def _phi(params, pile, r, k):
    return component(ComponentKind.CONTACT, ContactMode.TILTED).numpy(SEED, pile, r, np.asarray(k), params)


def _angles(params, pile, r, k):
    t1, t2 = pile_field(SEED, pile, r + 1, int(np.abs(k).max()) + 1, params.theta_min, params.theta_max)
    H = t1.shape[1] // 2
    return t1[r, k + H], t2[r, k + H]


def _row_terms(row, params, pile, r, periodic):
    """Of one solved row: angles, the links' angles left and right of each site, and the neighbours'
    pushes (R_{i-1}, L_{i+1}; 0 beyond a line's ends, wrapped on a ring)."""
    k = row.k
    if periodic:
        t1, t2 = pile_field(SEED, pile, r + 1, 2 * params.layer_width, params.theta_min, params.theta_max)
        H = t1.shape[1] // 2
        a1, a2 = t1[r, k + H], t2[r, k + H]
        Rl, Lr = np.roll(row.R, 1), np.roll(row.L, -1)
    else:
        a1, a2 = _angles(params, pile, r, k)
        Rl = np.concatenate([[0.0], row.R[:-1]])
        Lr = np.concatenate([row.L[1:], [0.0]])
    return a1, a2, _phi(params, pile, r, k - 2), _phi(params, pile, r, k), Rl, Lr


def _check_pile(rows, params, pile, periodic=False):
    """Every site's vector balance and its rollover equations, from the documented equations; returns
    (sites, sites whose bond pulls)."""
    pulled = N = 0
    for r, row in enumerate(rows):
        a1, a2, pl, pr, Rl, Lr = _row_terms(row, params, pile, r, periodic)
        vmax = row.V.max()
        tol = 1e-11 * vmax
        Cl, Cr = Rl + row.L, row.R + Lr
        # the grain's load, the link on its left pressing Cl e_{i-1} on it, the one on its right -Cr e_i
        load_x = row.Ax + Cl * np.cos(pl) - Cr * np.cos(pr)
        load_y = -row.V + Cl * np.sin(pl) - Cr * np.sin(pr)
        bond_x = -row.f1 * np.cos(a1) + row.f2 * np.cos(a2)
        bond_y = -(row.f1 * np.sin(a1) + row.f2 * np.sin(a2))
        np.testing.assert_allclose(bond_x, load_x, rtol=0, atol=tol, err_msg=f"row {r}")
        np.testing.assert_allclose(bond_y, load_y, rtol=0, atol=tol, err_msg=f"row {r}")
        u = (row.Ax * np.sin(a2) - row.V * np.cos(a2) + Rl * np.sin(a2 + pl)) / np.sin(a2 + pr)
        v = (-row.Ax * np.sin(a1) - row.V * np.cos(a1) + Lr * np.sin(a1 - pr)) / np.sin(a1 - pl)
        R_eq, L_eq = np.maximum(0.0, u - Lr), np.maximum(0.0, v - Rl)
        if not periodic:
            R_eq[-1] = L_eq[0] = 0.0  # what is left at an open end is round-off (below tolerance)
        np.testing.assert_allclose(row.R, R_eq, rtol=0, atol=tol, err_msg=f"row {r}")
        np.testing.assert_allclose(row.L, L_eq, rtol=0, atol=tol, err_msg=f"row {r}")
        pulled += int(np.sum(np.minimum(row.f1, row.f2) < -tol))
        N += len(row.k)
    bottom = rows[-1]
    Fx = (-bottom.f1 * np.cos(a1) + bottom.f2 * np.cos(a2)).sum()
    Fy = (-(bottom.f1 * np.sin(a1) + bottom.f2 * np.sin(a2))).sum()
    assert abs(Fx) < 1e-11 * N and abs(Fy + N * params.weight) < 1e-11 * N, (Fx, Fy, N)
    return N, pulled


@pytest.mark.parametrize("deg", [5.0, 15.0])
def test_every_site_balances_with_the_links_vertical_parts(deg):
    # catches bonds that carry V instead of V' (the links' vertical parts dropped), a sign of phi, a link
    # keyed by the wrong site, and rollover equations with the horizontal law's slopes (cr = cl = 1)
    piles, out = _piles(80, deg)
    params = _params(80, deg)
    # the kernels' own balance check (diagnostics) measures against V', not V
    assert out.data["diagnostics"]["site_balance"].max() < 1e-13
    rolled = 0
    for p, rows in enumerate(piles):
        N, pulled = _check_pile(rows, params, p)
        assert pulled <= 0.01 * N  # a lifted grain is rare (docs/model.md)
        rolled += sum(int(np.sum(row.R + row.L > 0)) for row in rows)
    assert rolled > 200  # the pushes are there to be tilted


def test_a_layer_balances_and_its_links_wrap():
    # the seam of the ring: the last site's link is the first site's left one (a link keyed by an
    # unwrapped k - 2 at the first site breaks the balance there)
    params = _params(60, 10.0, width=24)
    piles, _ = _piles(60, 10.0, geometry="layer", width=24)
    for p, rows in enumerate(piles):
        _check_pile(rows, params, p, periodic=True)
    block, _ = _piles(60, 10.0, geometry="layer", width=24, strategy="block")
    for a_rows, b_rows in zip(piles, block):
        for a, b in zip(a_rows, b_rows):
            for f in FIELDS:
                np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-12 * a.V.max())


@pytest.mark.parametrize("strategy", ["thread", "block"])
@pytest.mark.parametrize(
    "deg,lo,hi",
    [(4.0, np.pi / 6, np.pi / 3), (12.0, np.pi / 6, np.pi / 3), (10.0, math.radians(20.0), math.radians(70.0))],
)
def test_kernels_agree_with_the_reference_pile_by_pile(strategy, deg, lo, hi):
    # tests/reference.py solves each site from its vector balance, site by site: no code shared
    rows = 30
    piles, _ = _piles(rows, deg, strategy=strategy, lo=lo, hi=hi)
    for p, ours in enumerate(piles):
        H = 3 * rows + 4
        t1, t2 = pile_field(SEED, p, rows, H, lo, hi)
        ref = reference_tilted_pile(t1, t2, tilt_field(SEED, p, rows, H, math.radians(deg)))
        assert sum(int(np.sum(b["R"] + b["L"] > 0)) for b in ref) > 10
        for r, (a, b) in enumerate(zip(ours, ref)):
            assert list(a.k) == list(b["k"]), f"pile {p} row {r}"
            for f in FIELDS:
                np.testing.assert_allclose(
                    getattr(a, f), b[f], rtol=0, atol=1e-12 * b["V"].max(), err_msg=f"row {r} {f}"
                )


def test_the_tilt_field_is_the_references():
    # the kernels' host twin and the reference's own hash: the same links, bit for bit
    params = _params(12, 7.0)
    r, k = np.meshgrid(np.arange(12), np.arange(-15, 16), indexing="ij")
    np.testing.assert_array_equal(_phi(params, 3, r, k), tilt_field(SEED, 3, 12, 15, math.radians(7.0)))
    phi = _phi(params, 0, np.zeros(20000, int), np.arange(20000))
    assert np.abs(phi).max() < math.radians(7.0) and np.abs(phi).max() > 0.999 * math.radians(7.0)
    assert abs(phi.mean()) < 3 * math.radians(7.0) / math.sqrt(3 * 20000)


def _brute_row(Ax, V, a1, a2, pl, pr):
    """Every rolling pattern of a line's row (each site: none, right or left), its pushes from the linear
    conditions (a site rolling right has f1 = 0, left f2 = 0), kept where the pattern is consistent:
    the pushes >= 0 and each site's rollover condition with its own pushes zero. Returns the solutions."""
    n = len(V)
    s12 = np.sin(a1 + a2)

    def load(i, x):
        # (gx, V') of site i as affine functions of x = (R_0..R_{n-1}, L_0..L_{n-1}): (const, coefficients)
        gx, vy = np.zeros(2 * n + 1), np.zeros(2 * n + 1)
        gx[-1], vy[-1] = Ax[i], V[i]
        for idx, sign in (((i - 1) if i > 0 else None, +1), (n + i, +1)):  # C_{i-1} = R_{i-1} + L_i
            if idx is not None:
                gx[idx] += sign * np.cos(pl[i])
                vy[idx] -= np.sin(pl[i])
        for idx in (i, (n + i + 1) if i + 1 < n else None):  # C_i = R_i + L_{i+1}
            if idx is not None:
                gx[idx] -= np.cos(pr[i])
                vy[idx] += np.sin(pr[i])
        return gx, vy

    def f1f2(i):
        gx, vy = load(i, None)
        return (vy * np.cos(a2[i]) - gx * np.sin(a2[i])) / s12[i], (vy * np.cos(a1[i]) + gx * np.sin(a1[i])) / s12[i]

    F = [f1f2(i) for i in range(n)]
    found = []
    for pattern in itertools.product("0RL", repeat=n):
        A, b = [], []
        for i, s in enumerate(pattern):
            rowR, rowL = np.zeros(2 * n), np.zeros(2 * n)
            rowR[i], rowL[n + i] = 1.0, 1.0
            if s == "R":
                A += [F[i][0][:-1], rowL]
                b += [-F[i][0][-1], 0.0]
            elif s == "L":
                A += [F[i][1][:-1], rowR]
                b += [-F[i][1][-1], 0.0]
            else:
                A += [rowR, rowL]
                b += [0.0, 0.0]
        try:
            x = np.linalg.solve(np.array(A), np.array(b))
        except np.linalg.LinAlgError:
            continue
        eps = 1e-12 * max(V)
        if x.min() < -eps:
            continue
        ok = True
        for i, s in enumerate(pattern):
            own = x.copy()
            own[i] = own[n + i] = 0.0  # the site's bonds with its own pushes zero
            f1 = F[i][0][:-1] @ own + F[i][0][-1]
            f2 = F[i][1][:-1] @ own + F[i][1][-1]
            want = ("R" if f1 < -eps else "") + ("L" if f2 < -eps else "")
            ok &= want == ("" if s == "0" else s) or (
                s != "0" and abs(x[i if s == "R" else n + i]) <= eps and want == ""
            )
        if ok:
            found.append(x)
    return found


def test_a_small_pile_solved_by_enumerating_every_rolling_pattern():
    # 5 rows on angles 25 .. 65 degrees, links up to 20 degrees: each row's solution is the only consistent rolling
    # pattern (uniqueness checked, not assumed), buttresses grown one at a time as the SPEC says
    rows, deg = 5, 20.0
    lo, hi = math.radians(25.0), math.radians(65.0)
    params = _params(rows, deg, lo, hi)
    piles, _ = _piles(rows, deg, piles=16, lo=lo, hi=hi)
    # of 16 piles, the one with the most rolling sites
    pile = int(np.argmax([sum(int(np.sum(row.R + row.L > 0)) for row in rows) for rows in piles]))
    ours = piles[pile]
    loads = {0: (0.0, 1.0)}
    n_rolling = 0
    for r in range(rows):
        while True:
            ks = np.array(sorted(loads))
            Ax = np.array([loads[k][0] for k in ks])
            V = np.array([loads[k][1] for k in ks])
            a1, a2 = _angles(params, pile, r, ks)
            pl, pr = _phi(params, pile, r, ks - 2), _phi(params, pile, r, ks)
            sols = _brute_row(Ax, V, a1, a2, pl, pr)
            assert len(sols) >= 1
            for other in sols[1:]:
                np.testing.assert_allclose(other, sols[0], rtol=0, atol=1e-10)  # one solution
            x = sols[0]
            n = len(ks)
            R, L = x[:n].copy(), x[n:].copy()
            if R[-1] > 1e-12 * V.max():
                loads[ks[-1] + 2] = (0.0, 1.0)
                continue
            if L[0] > 1e-12 * V.max():
                loads[ks[0] - 2] = (0.0, 1.0)
                continue
            break
        row = ours[r]
        assert list(row.k) == list(ks), f"row {r}"
        np.testing.assert_allclose(row.R, R, rtol=0, atol=1e-12 * V.max())
        np.testing.assert_allclose(row.L, L, rtol=0, atol=1e-12 * V.max())
        n_rolling += int(np.sum(R + L > 1e-12))
        nxt = {}
        for i, k in enumerate(ks):
            for kk in (k - 1, k + 1):
                nxt.setdefault(kk, [0.0, 1.0])
            nxt[k - 1][0] -= row.f1[i] * np.cos(a1[i])
            nxt[k - 1][1] += row.f1[i] * np.sin(a1[i])
            nxt[k + 1][0] += row.f2[i] * np.cos(a2[i])
            nxt[k + 1][1] += row.f2[i] * np.sin(a2[i])
        loads = {k: tuple(v) for k, v in nxt.items()}
    assert n_rolling >= 3


def test_the_strategies_give_the_same_piles():
    thread, t_out = _piles(150, 10.0, piles=3)
    block, b_out = _piles(150, 10.0, piles=3, strategy="block")
    for a_rows, b_rows in zip(thread, block):
        for a, b in zip(a_rows, b_rows):
            assert list(a.k) == list(b.k)
            for f in FIELDS:
                np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-12 * a.V.max())


def test_the_law_forced_at_zero_tilt_is_the_horizontal_law():
    # the tilted code with every phi exactly 0 (cr = cl = 1): the horizontal law's piles to round-off
    tilted, _ = _piles(200, 0.0, piles=2)
    flat, _ = _piles(200, None, piles=2, contact=ContactMode.HORIZONTAL)
    for a_rows, b_rows in zip(tilted, flat):
        for a, b in zip(a_rows, b_rows):
            assert list(a.k) == list(b.k)
            for f in FIELDS:
                np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-12 * b.V.max())


SCENE = 'name = "t"\nrows = {rows}\nruns = {runs}\n[contact]\ntilt_deg = {deg}\n'


def test_zero_tilt_runs_the_horizontal_law_and_keeps_the_result_key():
    zero = gw.parse_scene(SCENE.format(rows=10, runs=2, deg=0.0))
    plain = gw.parse_scene('name = "t"\nrows = 10\nruns = 2\n')
    assert zero.plan().contact == ContactMode.HORIZONTAL
    assert result_key(zero) == result_key(plain)
    tilted = gw.parse_scene(SCENE.format(rows=10, runs=2, deg=5.0))
    assert tilted.plan().contact == ContactMode.TILTED and result_key(tilted) != result_key(plain)
    again = gw.parse_scene(gw.scene.scene_to_toml(tilted))
    assert again.component(TILT) == 5.0


def test_the_links_stress_and_the_floor():
    # sigma summed over a depth's windows is the sum over its sites of the bonds' f n n and of each push
    # along its own link (R e_i e_i + L e_{i-1} e_{i-1}): catches (R + L) put into xx alone. The floor's
    # vertical force is what each site's bonds carry (V'), not V: catches the floor reading V
    rows, deg, window = 40, 12.0, 20
    plan = Plan(contact=ContactMode.TILTED, observables={"widths", "stress", "floor"}, network=True)
    params = Params(
        rows=rows, seed=SEED, theta_min=np.pi / 6, theta_max=np.pi / 3, depths=(rows - 1,), options=((TILT, deg),)
    )
    out = run_batch(plan, params, np.arange(1), device="cpu")
    bottom = network_rows(out, 0)[-1]
    a1, a2, pl, pr, _, _ = _row_terms(bottom, params, 0, rows - 1, False)
    n1x, n1y, n2x, n2y = -np.cos(a1), -np.sin(a1), np.cos(a2), -np.sin(a2)
    f1, f2, R, L = bottom.f1, bottom.f2, bottom.R, bottom.L
    links = (
        R * np.cos(pr) ** 2 + L * np.cos(pl) ** 2,
        R * np.sin(pr) ** 2 + L * np.sin(pl) ** 2,
        R * np.cos(pr) * np.sin(pr) + L * np.cos(pl) * np.sin(pl),
    )
    bonds = (f1 * n1x * n1x + f2 * n2x * n2x, f1 * n1y * n1y + f2 * n2y * n2y, f1 * n1x * n1y + f2 * n2x * n2y)
    sums = out.data["stress"]["sums"][0, 0]
    for c in range(3):
        assert sums[:, c].sum() * window == pytest.approx((bonds[c] + links[c]).sum(), rel=1e-12)
    # what (R + L) in xx alone would miss, far above the tolerance: sum (R sin^2 + L sin^2) in xx and yy
    assert min(abs(links[1].sum()), abs(links[2].sum())) > 1e-8 * abs(bonds[1]).sum()
    slots = int(out.network["s0"][0, -1]) + np.arange(len(bottom.k))
    fy = -(f1 * n1y + f2 * n2y)
    v = out.data["floor"]["v"][0, slots]
    np.testing.assert_allclose(v, fy, rtol=0, atol=1e-12 * bottom.V.max())
    assert np.abs(fy - bottom.V).max() > 1e-3  # V' is not V here


@pytest.mark.parametrize(
    "text,message",
    [
        (
            SCENE.format(rows=5, runs=1, deg=30.0),
            "contact.tilt_deg: must be below the smallest bond angle, 30 degrees here",
        ),
        (
            SCENE.format(rows=5, runs=1, deg=20.0)
            + '[angles]\nfield = "displaced"\nmin_deg = 45.0\nmax_deg = 45.0\ndisplacement = 0.2\n',
            "must be below the smallest bond angle, 6.34019 degrees here",
        ),
        (
            SCENE.format(rows=5, runs=1, deg=5.0) + "[effects]\nrollover = false\n",
            "contact.tilt_deg: 5.0 needs effects.rollover = true",
        ),
        (
            SCENE.format(rows=5, runs=1, deg=5.0) + "[rollover]\nreangle = 0.2\n",
            "cannot be combined with rollover.reangle",
        ),
        ('model = "q"\n' + SCENE.format(rows=5, runs=1, deg=5.0), "tilted links need model = 'vector'"),
        (SCENE.format(rows=5, runs=1, deg=-1.0), "contact.tilt_deg: must be a number of degrees >= 0"),
    ],
)
def test_refusals(text, message):
    # the bound at the smallest bond angle (29.99 passes), the displaced field's own smallest angle, and
    # what has no pushes to tilt
    with pytest.raises(gw.SceneError, match=re.escape(message)):
        gw.parse_scene(text)
    gw.parse_scene(SCENE.format(rows=5, runs=1, deg=29.99))


def test_the_cli_refuses_with_exit_2(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENE.format(rows=5, runs=1, deg=45.0))
    r = CliRunner().invoke(app, ["simulate", str(path), "--out", str(tmp_path / "out")])
    assert r.exit_code == 2 and "contact.tilt_deg: must be below" in r.stderr and "Traceback" not in r.output
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_tilted_links_run_the_ordered_sweeps_only():
    # a deep row's fixpoint need not be unique (docs/model.md, "The row's fixpoint"): 'block' is refused,
    # and 'auto' takes the thread strategy on CUDA too
    text = 'name = "t"\nrows = 5\n[contact]\ntilt_deg = 5.0\n'
    with pytest.raises(
        gw.SceneError, match=r"run\.strategy: 'block' cannot run tilted links \(contact\.tilt_deg = 5\.0\)"
    ):
        gw.parse_scene(text + '[run]\nstrategy = "block"\n')
    assert gw.parse_scene(text + '[run]\nbackend = "cuda"\n').resolved_strategy == "thread"
    assert gw.parse_scene('name = "t"\nrows = 5\n[run]\nbackend = "cuda"\n').resolved_strategy == "block"


def test_a_tilted_row_that_does_not_converge_says_why():
    base = 'name = "t"\nrows = 60\nruns = 1\n[solver]\nmax_iterations = 1\n'
    with pytest.raises(gw.SolverError, match=r"did not converge.*with tilted links a row below grains lifted"):
        gw.simulate(gw.parse_scene(base + "[contact]\ntilt_deg = 5.0\n"))
    with pytest.raises(gw.SolverError, match="did not converge") as flat:
        gw.simulate(gw.parse_scene(base))
    assert "tilted" not in str(flat.value)
