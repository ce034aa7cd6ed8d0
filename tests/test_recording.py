"""Rerun recordings, read back with rerun's own reader (rerun.chunk.RrdReader)."""

import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app
from granwarp.io.recording import Recorder, force_colors

SCENE = """name = "rec"
rows = 40
runs = 3
seed = 17
[observables]
stress = true
window = 5
force_distribution = true
chains = true
chain_factor = 2.0
[recording]
enabled = true
"""


@pytest.fixture(autouse=True)
def private_home(tmp_path, monkeypatch):
    """Keep rerun's config and analytics out of the user's home."""
    home = tmp_path / "home"
    home.mkdir()
    for var in ("HOME", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME"):
        monkeypatch.setenv(var, str(home))
    monkeypatch.setenv("RERUN_ANALYTICS", "0")


def read(path):
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    chunks = {}
    for ch in reader.stream():
        rb = ch.to_record_batch()
        comps = [n for n in rb.schema.names if not n.startswith("rerun.")]
        if comps and all(n.endswith(":draw_order") for n in comps):
            # the static draw order of an entity, apart from its data
            chunks.setdefault("#draw_order", {})[ch.entity_path] = rb.column(comps[0]).to_pylist()[0][0]
            continue
        chunks.setdefault(ch.entity_path, []).append(rb)
    return reader, chunks


def by_row(batches, column):
    """{row: list of values} of a component column over the `row` timeline."""
    out = {}
    for rb in batches:
        rows = rb.column("row").to_pylist()
        vals = rb.column(column).to_pylist()
        for r, v in zip(rows, vals):
            out.setdefault(r, []).extend(v)
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rrd")
    scene = gw.parse_scene(SCENE)
    rec = Recorder(scene, d / "rec.rrd", piles=[0])
    res = gw.simulate(scene, recorder=rec, networks=1)
    left = rec.finish(res)
    return scene, res, d / "rec.rrd", left


def test_entities_blueprint_and_static_data(recorded):
    scene, res, path, left = recorded
    reader, chunks = read(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    for entity in ("grains", "rolled", "bonds", "pushes", "chains", "floor"):
        assert f"/piles/0/{entity}" in chunks
    for entity in ("/scene", "/notes", "/ensemble/lambda", "/ensemble/floor/f_y", "/ensemble/stress/sigma_yy",
                   f"/ensemble/pf/depth_{scene.rows}"):
        assert entity in chunks, entity
    assert left == []
    scene_text = chunks["/scene"][0].column("TextDocument:text").to_pylist()[0][0]
    assert 'name = "rec"' in scene_text
    assert "Nothing was left out" in chunks["/notes"][0].column("TextDocument:text").to_pylist()[0][0]
    # per-row data lives on the row timeline, not as static data
    assert "row" in chunks["/piles/0/grains"][0].schema.names
    assert "row" not in chunks["/scene"][0].schema.names


def test_grains_and_bonds_per_row_follow_the_pile(recorded):
    scene, res, path, _ = recorded
    _, chunks = read(path)
    rows = res.networks[0]
    grains = by_row(chunks["/piles/0/grains"], "Points2D:positions")
    bonds = by_row(chunks["/piles/0/bonds"], "LineStrips2D:strips")
    colors = by_row(chunks["/piles/0/bonds"], "LineStrips2D:colors")
    rolled = by_row(chunks["/piles/0/rolled"], "Points2D:positions")
    assert sorted(grains) == list(range(scene.rows))
    h = np.tan(scene.theta_mean) / 2
    for r, row in enumerate(rows):
        pos = np.array(grains[r])
        assert len(pos) == len(row.k)
        np.testing.assert_allclose(pos[:, 0], row.k / 2, atol=1e-6)
        np.testing.assert_allclose(pos[:, 1], r * h, atol=1e-5)   # rerun's y points down: apex on top
        assert len(bonds[r]) == 2 * len(row.k)
        assert len(rolled.get(r, [])) == np.count_nonzero((row.R > 0) | (row.L > 0))
        # bond colours are the ramp of force / row mean, f1 then f2 at each site
        mean = (row.f1.sum() + row.f2.sum()) / (2 * len(row.k))
        rel = np.stack([row.f1, row.f2], 1).ravel() / mean
        want = force_colors(rel, scene.option("chain_factor"))
        got = np.array([[(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255, c & 255] for c in colors[r]])
        np.testing.assert_array_equal(got, want)


def test_chains_are_exactly_the_bonds_over_threshold(recorded):
    scene, res, path, _ = recorded
    _, chunks = read(path)
    chains = by_row(chunks["/piles/0/chains"], "LineStrips2D:strips")
    for r, row in enumerate(res.networks[0]):
        mean = (row.f1.sum() + row.f2.sum()) / (2 * len(row.k))
        thr = scene.option("chain_factor") * mean
        want = sorted([(k / 2, -0.5) for k in row.k[row.f1 > thr]] + [(k / 2, 0.5) for k in row.k[row.f2 > thr]])
        got = sorted((round(s[0][0], 4), round(s[1][0] - s[0][0], 4)) for s in chains.get(r, []))
        assert got == [(round(x, 4), round(d, 4)) for x, d in want], f"row {r}"
    assert sum(len(v) for v in chains.values()) > 0


def test_floor_arrows_are_the_bottom_row_forces(recorded):
    scene, res, path, _ = recorded
    _, chunks = read(path)
    rb = chunks["/piles/0/floor"][0]
    vec = np.array(rb.column("Arrows2D:vectors").to_pylist()[0])
    bottom = res.networks[0][-1]
    assert rb.column("row").to_pylist() == [scene.rows - 1]
    assert len(vec) == len(bottom.k)
    # arrows point down into the floor (+y in rerun's 2D view), scaled in proportion to V
    assert np.all(vec[:, 1] > 0)
    np.testing.assert_allclose(vec[:, 1] / vec[:, 1].max(), bottom.V / bottom.V.max(), rtol=1e-5)
    # and they are visible: the largest is 5% of the base long
    width = (bottom.k.max() - bottom.k.min()) / 2
    assert np.hypot(vec[:, 0], vec[:, 1]).max() == pytest.approx(0.05 * width, rel=1e-4)


def test_large_pile_keeps_chains_only_past_the_budget_and_says_so(tmp_path):
    scene = gw.parse_scene(SCENE.replace("enabled = true", "enabled = true\nmax_sites = 300"))
    rec = Recorder(scene, tmp_path / "big.rrd", piles=[0], max_sites=scene.recording_max_sites)
    res = gw.simulate(scene, recorder=rec, networks=1)
    left = rec.finish(res)
    _, chunks = read(tmp_path / "big.rrd")
    grains = by_row(chunks["/piles/0/grains"], "Points2D:positions")
    widths = [len(r.k) for r in res.networks[0]]
    full = int(np.searchsorted(np.cumsum(widths), 300, side="right"))
    assert sorted(grains) == list(range(full))
    assert max(by_row(chunks["/piles/0/chains"], "LineStrips2D:strips")) > full
    assert max(by_row(chunks["/piles/0/pushes"], "LineStrips2D:strips")) < full
    assert len(left) == 1 and f"rows {full}..{scene.rows - 1} keep only their force chains" in left[0]
    notes = chunks["/notes"][0].column("TextDocument:text").to_pylist()[0][0]
    assert f"rows {full}..{scene.rows - 1}" in notes


def test_cli_writes_recording_for_the_default_scene_and_none_on_failure(tmp_path):
    r = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path), "--rows", "30", "--runs", "2", "-q"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "pile-400.rrd").exists() and "of the run went to recording" in r.output
    scene = tmp_path / "bad.toml"
    scene.write_text(SCENE + "[solver]\nmax_iterations = 1\n")
    out = tmp_path / "bad"
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(out), "-q"])
    assert r.exit_code == 2
    assert not out.exists() or list(out.iterdir()) == []
    r = CliRunner().invoke(app, ["simulate", str(scene), "--out", str(out), "--no-record", "--live"])
    assert r.exit_code == 2 and "--live: this run writes no recording" in r.stderr


def test_the_view_reads_like_the_papers_figure(recorded):
    """What a reader sees: the apex above the floor in rerun's 2D convention (y down), the chains drawn
    over the bonds and at a fixed screen width, rolled grains and chains in colours no other entity uses,
    and the pile's flanks and inner-region boundaries for the overview."""
    from granwarp.io.recording import CHAIN_COLOR, ROLLED_COLOR

    scene, res, path, _ = recorded
    _, chunks = read(path)
    grains = by_row(chunks["/piles/0/grains"], "Points2D:positions")
    top, bottom = np.array(grains[0]), np.array(grains[scene.rows - 1])
    assert top[:, 1].max() < bottom[:, 1].min()          # y grows downwards in the view: apex on top
    floor = chunks["/piles/0/floor"][0]
    origin_y = np.array(floor.column("Arrows2D:origins").to_pylist()[0])[:, 1]
    assert origin_y.min() > bottom[:, 1].max()           # the floor is under the bottom row
    order = chunks["#draw_order"]
    assert order["/piles/0/chains"] > max(order["/piles/0/bonds"], order["/piles/0/grains"],
                                          order["/piles/0/pushes"], order["/piles/0/rolled"])
    radii = [x for v in by_row(chunks["/piles/0/chains"], "LineStrips2D:radii").values() for x in v]
    assert radii and all(r < 0 for r in radii)            # UI points: visible at the overview

    def packed(c):
        return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | c[3]

    colors = {}
    for entity in ("grains", "rolled", "bonds", "pushes", "chains", "outline"):
        colors[entity] = {c for v in by_row(chunks[f"/piles/0/{entity}"], f"{'Points2D' if entity in ('grains', 'rolled') else 'LineStrips2D'}:colors").values() for c in v}
    assert colors["rolled"] == {packed(ROLLED_COLOR)} and colors["chains"] == {packed(CHAIN_COLOR)}
    for entity, cs in colors.items():
        if entity != "rolled":
            assert packed(ROLLED_COLOR) not in cs, entity
        if entity != "chains":
            assert packed(CHAIN_COLOR) not in cs, entity
    # the outline: four segments per row (two flanks, two inner-region boundaries at |x| = r/2)
    outline = by_row(chunks["/piles/0/outline"], "LineStrips2D:strips")
    r = scene.rows - 1
    segs = np.array(outline[r])
    assert len(segs) == 4
    row = res.networks[0][r]
    ends = sorted(np.round(segs[:, 1, 0], 6))
    assert ends == sorted(np.round([row.k.min() / 2, row.k.max() / 2, -r / 2, r / 2], 6))


def test_blueprint_names_only_views_with_data(tmp_path):
    """A scene without stress or P(f) gets no stress or P(f) tab; every view's origin holds data."""
    from rerun.chunk import RrdReader

    for text, want, unwanted in ((SCENE, ("stress vs x", "log10 P(f)"), ()),
                                 ('name = "bare"\nrows = 20\nruns = 2\n[recording]\nenabled = true\n', (),
                                  ("stress vs x", "log10 P(f)"))):
        scene = gw.parse_scene(text)
        rec = Recorder(scene, tmp_path / f"{scene.name}.rrd", piles=[0])
        res = gw.simulate(scene, recorder=rec)
        rec.finish(res)
        assert len(RrdReader(tmp_path / f"{scene.name}.rrd").blueprints()) == 1
        # the layout the recorder sent: view names and origins
        from granwarp.io.recording import blueprint

        views = _views(blueprint([0], scene))
        assert len(views) >= 4
        names = [n for n, _ in views]
        origins = [o for _, o in views]
        for w in want:
            assert any(w in n for n in names), (w, names)
        for u in unwanted:
            assert not any(u in n for n in names), (u, names)
        _, chunks = read(tmp_path / f"{scene.name}.rrd")
        have = {e.lstrip("/") for e in chunks if e != "#draw_order"}
        for o in origins:
            assert any(e == o or e.startswith(o + "/") for e in have), f"view origin {o} holds no data"


def _views(bp):
    """(name, origin) of every view in a blueprint, depth first."""
    out = []

    def walk(node):
        for child in getattr(node, "contents", None) or []:
            walk(child)
        if hasattr(node, "origin") and getattr(node, "name", None) is not None:
            out.append((node.name, str(node.origin)))

    walk(bp.root_container)
    return out


def free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_with_no_viewer_waits_briefly_and_keeps_the_file(tmp_path):
    import time

    out = tmp_path / "live"
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    t0 = time.perf_counter()
    r = CliRunner().invoke(app, ["simulate", "perfect-pile", "--rows", "20", "--record", "--live", "--viewer-url", url,
                                 "--out", str(out), "-q"])
    took = time.perf_counter() - t0
    assert r.exit_code == 0, r.output
    assert f"--live: no viewer answers at {url}; recording to the file only" in r.stderr
    assert (out / "perfect-pile.rrd").stat().st_size > 0 and (out / "perfect-pile.h5").exists()
    assert not list(out.glob(".*.tmp"))
    assert took < 30


@pytest.mark.parametrize("url", ["not a url", "http://127.0.0.1:9876/proxy", "rerun+http://127.0.0.1/proxy",
                                 "rerun+http://127.0.0.1:99999/proxy"])
def test_bad_viewer_url_is_refused_before_anything_is_made(tmp_path, url):
    out = tmp_path / "o"
    r = CliRunner().invoke(app, ["simulate", "perfect-pile", "--record", "--live", "--viewer-url", url,
                                 "--out", str(out), "-q"])
    assert r.exit_code == 2 and f"--viewer-url: {url!r} is not a rerun viewer address" in r.stderr, r.output
    assert "Traceback" not in r.output and not out.exists()


@pytest.mark.parametrize("extra,reason", [
    (["--target-error", "0.5", "--max-piles", "4"], "--target-error runs"),
    (["--checkpoint"], "--checkpoint runs"),
])
def test_runs_without_a_recording_make_no_recording_files(tmp_path, extra, reason):
    out = tmp_path / "o"
    r = CliRunner().invoke(app, ["simulate", "pile-300", "--rows", "12", "--runs", "4", "--record",
                                 "--out", str(out), "-q", *extra])
    assert f"recording: not written for {reason}" in r.stderr, r.output
    assert not list(out.rglob("*.rrd")) and not list(out.rglob(".*.tmp"))
    r = CliRunner().invoke(app, ["simulate", "pile-300", "--rows", "12", "--runs", "4", "--record", "--live",
                                 "--out", str(tmp_path / "p"), "-q", *extra])
    assert r.exit_code == 2 and f"--live: {reason} write no recording" in r.stderr
    assert not (tmp_path / "p").exists()


def test_a_planted_link_is_never_written_through(tmp_path):
    """The recording's temporary is a new file with a name no one can plant beforehand, and the finished
    recording replaces a link at its name rather than writing into what the link points to."""
    import os

    from rerun.chunk import RrdReader

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    other = tmp_path / "other.txt"
    other.write_text("keep me too")
    out = tmp_path / "out"
    out.mkdir()
    # the temporary's old, predictable name, and the recording's own name, both links to files of the user
    (out / f".rec.rrd.{os.getpid()}.tmp").symlink_to(victim)
    (out / "rec.rrd").symlink_to(other)
    scene = gw.parse_scene('name = "rec"\nrows = 20\nruns = 2\n')
    rec = Recorder(scene, out / "rec.rrd", piles=[0])
    assert not rec.tmp.is_symlink() and rec.tmp.name != f".rec.rrd.{os.getpid()}.tmp"
    rec.finish(gw.simulate(scene, recorder=rec))
    assert victim.read_text() == "keep me" and other.read_text() == "keep me too"
    assert not (out / "rec.rrd").is_symlink()
    assert len(RrdReader(out / "rec.rrd").blueprints()) == 1
