"""`granwarp analyse`: a summary's stored networks analysed again (another chain factor, stress window,
depths, tail fit) equal, bit for bit, a fresh run of a scene that asked for those keys; a file whose
networks are not a run's is one line naming it; the output is new, atomic and never the input unless
asked; the VTU dump of a pile holds the network's own numbers."""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app
from granwarp.io.summary import load_summary

PILE = """name = "an"
rows = 36
runs = 5
{extra}
[observables]
network_piles = 5
chains = true
chain_factor = {factor}
stress = true
window = {window}
force_distribution = true
tail_from = {tail}
depths = [{depths}]
diagnostics = {diagnostics}
"""
# the stored scene, and what the analysis asks for
STORED = dict(factor=4.0, window=4, tail=1.5, depths="12, 36")
ASKED = dict(factor=2.5, window=7, tail=1.2, depths="9, 20, 36")

CASES = {
    "pile float64": "",
    "pile float32": '[run]\nprecision = "float32"',
    "layer": 'geometry = "layer"\n[layer]\nwidth = 28',
}


def scene_text(case: str, diagnostics: bool, **keys) -> str:
    text = PILE.format(extra=CASES[case], diagnostics=str(diagnostics).lower(), **keys)
    if case == "layer":  # a layer's stress windows tile its width
        text = text.replace("window = 7", "window = 14")
    return text


@pytest.fixture(scope="module", params=list(CASES))
def stored(request, tmp_path_factory):
    case = request.param
    d = tmp_path_factory.mktemp("analyse")
    path = gw.write_summary(d / "an.h5", gw.simulate(gw.parse_scene(scene_text(case, True, **STORED))))
    return case, path


def test_analyse_equals_a_fresh_run_of_the_scene_that_asked_for_it_bit_for_bit(stored):
    case, path = stored
    asked = dict(ASKED, window=14 if case == "layer" else ASKED["window"])
    res = gw.analyse(
        path,
        chain_factor=asked["factor"],
        window=asked["window"],
        tail_from=asked["tail"],
        depths=[int(d) for d in asked["depths"].split(",")],
    )
    fresh = gw.simulate(gw.parse_scene(scene_text(case, False, **asked)))
    va, vb = res.variables(), fresh.variables()
    assert va.keys() == vb.keys() and res.n_piles == fresh.n_piles == 5 and res.sites == fresh.sites
    for name in va:
        np.testing.assert_array_equal(va[name].data, vb[name].data, err_msg=name)
    # the keys took effect: the stored file's chains and stress are those of the other keys
    old = load_summary(path)["vars"]
    assert not np.array_equal(old["chain_bonds"], va["chain_bonds"].data)
    assert old["sigma_yy"].shape != va["sigma_yy"].data.shape
    # the written analysis holds the same numbers, and networks that can be analysed again
    again = gw.analyse(gw.write_summary(path.with_name("again.h5"), res), chain_factor=asked["factor"])
    np.testing.assert_array_equal(again.variables()["chain_bonds"].data, va["chain_bonds"].data)


@pytest.fixture(scope="module")
def stored_pile(tmp_path_factory):
    """The float64 pile's stored summary alone: the API test covers the other cases."""
    d = tmp_path_factory.mktemp("analyse-cli")
    case = "pile float64"
    return case, gw.write_summary(d / "an.h5", gw.simulate(gw.parse_scene(scene_text(case, True, **STORED))))


def test_a_cli_analysis_is_a_new_file_with_the_fresh_runs_numbers(stored_pile, tmp_path):
    case, path = stored_pile
    out = tmp_path / "cli.h5"
    before = path.read_bytes()
    r = CliRunner().invoke(app, ["analyse", str(path), "--out", str(out), "--set", "chain_factor=2.5", "-q"])
    assert r.exit_code == 0, r.output
    assert path.read_bytes() == before
    fresh = gw.simulate(gw.parse_scene(scene_text(case, False, **dict(STORED, factor=2.5))))
    got = load_summary(out)
    np.testing.assert_array_equal(got["vars"]["chain_bonds"], fresh.variables()["chain_bonds"].data)
    np.testing.assert_array_equal(got["vars"]["sigma_xy"], fresh.variables()["sigma_xy"].data)
    assert got["attrs"]["analysed_from"] == path.name and got["attrs"]["piles"] == 5
    # the analysed scene is the scene of the fresh run: simulate it and get this file's numbers
    assert gw.parse_scene(got["attrs"]["scene_toml"]) == fresh.scene


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("analyse-small")
    return gw.write_summary(d / "s.h5", gw.simulate(gw.parse_scene(scene_text("pile float64", True, **STORED))))


def crafted(src, dst, change):
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        change(f)
    return dst


def _set(name, fn):
    def change(f):
        data = fn(f[name][()])
        del f[name]
        f[name] = data

    return change


BAD_FILES = {
    "no networks": (lambda f: [f.__delitem__(f"net_{n}") for n in "pile row k V Ax f1 f2 R L".split()], "no stored"),
    "one variable missing": (lambda f: f.__delitem__("net_R"), "lack net_R"),
    "lengths differ": (_set("net_V", lambda a: a[:-1]), "all of one length"),
    "a site moved": (_set("net_k", lambda a: np.where(np.arange(len(a)) == 40, a + 2, a)), "consecutive"),
    "piles out of order": (_set("net_pile", lambda a: a[::-1].copy()), "piles 0 .. N - 1"),
    "a pile off its apex": (lambda f: _shift_pile(f, 0, 2), "apex"),
    "a NaN force": (_set("net_f1", lambda a: np.where(np.arange(len(a)) == 3, np.nan, a)), "finite"),
    "text forces": (_set("net_f2", lambda a: np.array([b"xy"] * len(a))), "finite numbers"),
    "another file kind": (lambda f: f.attrs.__setitem__("granwarp_file", "response"), "not a summary"),
    "a scene that is no scene": (lambda f: f.attrs.__setitem__("scene_toml", "rows = -1"), "scene_toml"),
    "a pile far wider than its sites": (
        lambda f: _widen_last_row(f, 2000),
        "reaches 2000 sites either side of its apex",
    ),
}


def _shift_pile(f, pile, dk):
    """Every site of one pile moved by dk: rows that still grow one from the next, but not from k = 0."""
    k = f["net_k"][()]
    k[f["net_pile"][()] == pile] += dk
    del f["net_k"]
    f["net_k"] = k


def _widen_last_row(f, half):
    """Pile 0's bottom row replaced by one of 2 half + 1 sites: a row of a pile, but far wider than any
    the run grows (its padded rows would take rows x width slots)."""
    v = {n: f[f"net_{n}"][()] for n in "pile row k V Ax f1 f2 R L".split()}
    last = (v["pile"] == 0) & (v["row"] == v["row"].max())
    at = np.flatnonzero(last)[0]
    k = np.arange(-2 * half, 2 * half + 1, 2) + v["k"][at] % 2
    new = {n: np.r_[a[:at], np.full(len(k), a[at]), a[at + last.sum() :]] for n, a in v.items()}
    new["k"] = np.r_[v["k"][:at], k, v["k"][at + last.sum() :]]
    for n, a in new.items():
        del f[f"net_{n}"]
        f[f"net_{n}"] = a


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_a_summary_whose_networks_are_not_a_runs_is_one_line_naming_it(small, tmp_path, case):
    change, want = BAD_FILES[case]
    bad = crafted(small, tmp_path / "bad.h5", change)
    r = CliRunner().invoke(app, ["analyse", str(bad), "-q"])
    err = r.stderr.strip()
    assert r.exit_code == 2 and "Traceback" not in r.output and "\n" not in err, r.output
    assert str(bad) in err and want in err, err
    assert not (tmp_path / "bad-analysed.h5").exists()


@pytest.mark.parametrize(
    "extra, key",
    [("[rollover]\nreangle = 0.3", "rollover.reangle"), ("[contact]\ntilt_deg = 5", "contact.tilt_deg")],
    ids=["re-angled", "tilted links"],
)
def test_a_scene_whose_stored_networks_cannot_be_replayed_is_refused_by_name(tmp_path, extra, key):
    text = PILE.format(extra=extra, diagnostics="false", **STORED)
    path = gw.write_summary(tmp_path / "an.h5", gw.simulate(gw.parse_scene(text)))
    r = CliRunner().invoke(app, ["analyse", str(path), "--chain-factor", "2"])
    assert r.exit_code == 2, r.output
    assert key in r.output and "Traceback" not in r.output
    assert not (tmp_path / "an-analysed.h5").exists()


@pytest.mark.parametrize(
    "args, want",
    [
        (["--window", "0"], "observables.window: must be an integer >= 1"),
        (["--chain-factor", "-1"], "observables.chain_factor: must be a finite number > 0"),
        (["--depths", "99"], "observables.depths: every depth must be in 1 .. 36"),
        (["--set", "diagnostics=true"], "observables.diagnostics: cannot be analysed"),
        (["--set", "network_piles=2"], "observables.network_piles: cannot be analysed"),
        (["--set", "windw=3"], "did you mean 'window'"),
        (["--set", "window"], "--set: must be KEY=VALUE"),
        (["--set", "window=[1"], "--set window: the value must be a TOML value"),
        (["--pile", "1"], "--pile: chooses the pile that --vtu dumps"),
        (["--vtu", "x.vtu", "--pile", "9"], "--pile: 9 is not a stored pile"),
    ],
)
def test_a_bad_option_is_one_line_naming_it_and_writes_nothing(small, tmp_path, args, want):
    src = tmp_path / "in.h5"
    src.write_bytes(small.read_bytes())
    r = CliRunner().invoke(app, ["analyse", str(src), "-q", *args])
    err = r.stderr.strip()
    assert r.exit_code == 2 and "Traceback" not in r.output and "\n" not in err, r.output
    assert want in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.h5"]


def test_the_input_and_any_existing_file_are_replaced_only_with_overwrite(small, tmp_path):
    src = tmp_path / "in.h5"
    src.write_bytes(small.read_bytes())
    before = src.read_bytes()
    r = CliRunner().invoke(app, ["analyse", str(src), "--out", str(src), "--window", "9", "-q"])
    assert r.exit_code == 2 and f"{src} exists" in r.stderr, r.output
    assert src.read_bytes() == before
    r = CliRunner().invoke(app, ["analyse", str(src), "--out", str(src), "--window", "9", "-q", "--overwrite"])
    assert r.exit_code == 0, r.output
    got = load_summary(src)["attrs"]
    assert got["analysed_from"] == "in.h5" and got["command_line"] == f"granwarp analyse {src} --out {src} --window 9"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary, no lock left
    # the API refuses the same way: the input is a file there
    before = src.read_bytes()
    with pytest.raises(gw.OutputError, match="exists"):
        gw.save_analysis(gw.analyse(src), src, src)
    assert src.read_bytes() == before


@pytest.mark.parametrize("what", ["fifo", "link"])
def test_a_fifo_or_link_at_the_output_is_refused_without_opening_it(small, tmp_path, what):
    out = tmp_path / "o.h5"
    if what == "fifo":
        os.mkfifo(out)
    else:
        out.symlink_to(tmp_path / "elsewhere.h5")
    try:
        p = subprocess.run(
            [sys.executable, "-m", "granwarp.cli.main", "analyse", str(small), "--out", str(out), "-q"],
            capture_output=True,
            text=True,
            timeout=120,
        )
    except subprocess.TimeoutExpired:
        pytest.fail("analyse waited on the FIFO at its output")
    assert p.returncode == 2 and "Traceback" not in p.stderr and f"{out} exists" in p.stderr, p.stderr[-2000:]
    assert not (tmp_path / "elsewhere.h5").exists()


def test_progress_is_reported_on_stderr(small, tmp_path):
    r = CliRunner().invoke(app, ["analyse", str(small), "--out", str(tmp_path / "p.h5")])
    assert r.exit_code == 0, r.output
    assert "analysing: 100% (180 of 180 pile-rows)" in r.stderr, r.stderr


# ---- the VTU dump ----


def test_the_vtu_dump_opens_in_meshio_and_holds_the_networks_numbers(small, tmp_path):
    meshio = pytest.importorskip("meshio", reason="the VTU dump needs meshio (pip install 'granwarp[vtu]')")
    stored = gw.read_networks(small)
    res = gw.analyse(small, chain_factor=2.0)
    chains = np.zeros(stored.scene.rows)
    tol = res.scene.solver_tolerance
    for pile in stored.piles:
        vtu = tmp_path / f"p{pile}.vtu"
        gw.save_analysis(res, small, tmp_path / f"p{pile}.h5", vtu=vtu, pile=pile)
        m = meshio.read(vtu)
        rows = stored.networks[pile]
        n = sum(len(r.k) for r in rows)
        site = m.point_data["site"] == 1
        assert site.sum() == n and np.all(site[:n])
        for name in ("V", "Ax", "R", "L"):
            np.testing.assert_array_equal(m.point_data[name][:n], np.concatenate([getattr(r, name) for r in rows]))
        k = np.concatenate([r.k for r in rows])
        row = np.concatenate([np.full(len(r.k), i) for i, r in enumerate(rows)])
        h = np.tan(stored.scene.theta_mean) / 2
        np.testing.assert_allclose(m.points[:n, :2], np.column_stack([k / 2, -row * h]), rtol=0, atol=1e-12)
        R, L = m.point_data["R"][:n], m.point_data["L"][:n]
        vmax = np.concatenate([np.full(len(r.k), r.V.max()) for r in rows])
        np.testing.assert_array_equal(
            m.point_data["rolled"][:n], np.where(R > tol * vmax, 1, np.where(L > tol * vmax, -1, 0))
        )
        assert np.any(m.point_data["rolled"][:n] != 0)
        # each bond a line from its site to the descendant it rests on, carrying that bond's force
        lines = m.cells_dict["line"]
        force, bond = m.cell_data["force"][0], m.cell_data["bond"][0]
        assert len(lines) == 2 * n
        a, b = lines[:, 0], lines[:, 1]
        np.testing.assert_array_equal(m.point_data["row"][b], m.point_data["row"][a] + 1)
        np.testing.assert_array_equal(m.point_data["k"][b] - m.point_data["k"][a], np.where(bond == 1, -1, 1))
        f1 = np.concatenate([r.f1 for r in rows])
        f2 = np.concatenate([r.f2 for r in rows])
        np.testing.assert_array_equal(np.where(bond == 1, f1[a], f2[a]), force)
        chains += np.bincount(m.point_data["row"][a], weights=m.cell_data["chain"][0], minlength=len(chains))
    # chain membership is the chains observable's: per row, the dumps' chain bonds are its counts
    np.testing.assert_allclose(chains / len(stored.piles), res.variables()["chain_bonds"].data, rtol=1e-12, atol=0)
    assert chains.sum() > 0
