"""Rerun recordings, read back with rerun's own reader (rerun.chunk.RrdReader)."""

import re

import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app
from granwarp.io.recording import Recorder, force_colors

from reference import strong_bonds

SCENE = """name = "rec"
rows = 130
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
    """The recording's chunks by entity: data on a timeline under the entity, static data under
    chunks["#static"][entity] (draw orders apart, under chunks["#draw_order"])."""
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
        timed = any(f.metadata and f.metadata.get(b"rerun:kind") == b"index" for f in rb.schema)
        if timed:
            chunks.setdefault(ch.entity_path, []).append(rb)
        else:
            chunks.setdefault("#static", {}).setdefault(ch.entity_path, []).append(rb)
    return reader, chunks


def static(chunks, entity, column):
    """The first value of a static component of an entity."""
    for rb in chunks["#static"][entity]:
        if column in rb.schema.names:
            return rb.column(column).to_pylist()[0]
    raise KeyError((entity, column))


def blueprint_values(path, column):
    """{blueprint entity path: values} of one component of the recording's (single) blueprint."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    out = {}
    for ch in reader.stream(store=bp):
        rb = ch.to_record_batch()
        if column in rb.schema.names:
            out[ch.entity_path] = rb.column(column).to_pylist()[-1]
    return out


def by_row(batches, column):
    """{row: list of values} of a component column over the `row` timeline."""
    out = {}
    for rb in batches:
        rows = rb.column("row").to_pylist()
        vals = rb.column(column).to_pylist()
        for r, v in zip(rows, vals):
            out.setdefault(r, []).extend(v)
    return out


def chunks_of(path, entity):
    """The (first, last) row of every timed chunk of an entity, in file order."""
    from rerun.chunk import RrdReader

    out = []
    for ch in RrdReader(path).stream():
        if ch.entity_path == entity and not ch.is_static:
            rows = ch.to_record_batch().column("row").to_pylist()
            out.append((rows[0], rows[-1]))
    return out


def last_chains(chunks, entity="/piles/0/chains"):
    """The last snapshot of a pile's chains: {component: its values}, one value per chain."""
    best = None
    for rb in chunks[entity]:
        rows = rb.column("row").to_pylist()
        for i, r in enumerate(rows):
            if best is None or r > best[0]:
                best = (r, {n: rb.column(n).to_pylist()[i] for n in rb.schema.names if not n.startswith("rerun.")})
    return best


def deepest_chain_row(chunks):
    """The row of the deepest bond in the last snapshot of pile 0's chains (each strand's rows "r0..r1")."""
    return max(int(rows.split("..")[1]) for rows in last_chains(chunks)[1]["rows"])


def record(scene, path, **kw):
    rec = Recorder(scene, path, piles=[0], max_sites=scene.recording_max_sites, **kw)
    res = gw.simulate(scene, recorder=rec, networks=1)
    left = rec.finish(res)
    return rec, res, left


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rrd")
    scene = gw.parse_scene(SCENE)
    _, res, left = record(scene, d / "rec.rrd")
    return scene, res, d / "rec.rrd", left


@pytest.fixture(scope="module")
def detailed(tmp_path_factory):
    d = tmp_path_factory.mktemp("rrd")
    scene = gw.parse_scene(SCENE + "detail = true\n")
    _, res, left = record(scene, d / "rec.rrd")
    return scene, res, d / "rec.rrd", left


def test_entities_blueprint_and_static_data(recorded, detailed):
    scene, res, path, left = recorded
    reader, chunks = read(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    for entity in ("body", "outline", "chains", "floor"):
        assert f"/piles/0/{entity}" in chunks
    # the default recording leaves the detail out, and says how to ask for it
    for entity in ("grains", "rolled", "bonds", "pushes"):
        assert f"/piles/0/{entity}" not in chunks and f"/piles/0/{entity}" not in chunks["#draw_order"]
    assert "detail = true" in static(chunks, "/notes", "TextDocument:text")[0]
    for fig in ("lambda", "floor", "stress", "pf"):
        assert f"/plots/{fig}/frame" in chunks["#static"], fig
    assert left == []
    assert 'name = "rec"' in static(chunks, "/scene", "TextDocument:text")[0]
    assert "Nothing was left out" in static(chunks, "/notes", "TextDocument:text")[0]
    assert "/scene" not in chunks
    # one timeline: the row (no wall-clock log_time, which the viewer shows as the file's age)
    assert {t for ch in reader.stream() for t in ch.timeline_names} == {"row"}
    _, chunks = read(detailed[2])
    for entity in ("grains", "rolled", "bonds", "pushes"):
        assert "row" in chunks[f"/piles/0/{entity}"][0].schema.names, entity  # on the row timeline


def test_grains_and_bonds_per_row_follow_the_pile(detailed):
    scene, res, path, _ = detailed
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
        np.testing.assert_allclose(pos[:, 1], r * h, atol=1e-5)  # rerun's y points down: apex on top
        assert len(bonds[r]) == 2 * len(row.k)
        assert len(rolled.get(r, [])) == np.count_nonzero((row.R > 0) | (row.L > 0))
        # bond colours are the ramp of force / row mean, f1 then f2 at each site
        mean = (row.f1.sum() + row.f2.sum()) / (2 * len(row.k))
        rel = np.stack([row.f1, row.f2], 1).ravel() / mean
        want = force_colors(rel, scene.option("chain_factor"))
        got = np.array([[(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255, c & 255] for c in colors[r]])
        np.testing.assert_array_equal(got, want)


def test_each_chain_is_one_instance_with_its_force_row_and_sites(recorded):
    """The last snapshot of the chains holds one instance per strand of the pile's strong bonds (instance
    keys unique across the pile), each a line through its grains, with its largest force and force over
    its row's mean, its mean force, rows, bond count and sites (the strip's points), and a radius in UI
    points from its largest force over its row's mean (negative: a line at the overview and at any zoom)."""
    from granwarp.io.chain_strands import SITES_SHOWN, strands
    from granwarp.io.recording import chain_radius

    scene, res, path, _ = recorded
    _, chunks = read(path)
    want = strong_bonds(res.networks[0], scene.option("chain_factor"))
    row, k, to_k, force, rel = (
        want[:, 0].astype(int),
        want[:, 1].astype(int),
        want[:, 2].astype(int),
        want[:, 3],
        want[:, 4],
    )
    paths = strands(row, k, to_k, force)
    assert len(paths) > 10 and max(map(len, paths)) > SITES_SHOWN  # some strands are long enough to be cut
    last, got = last_chains(chunks)
    assert last == scene.rows - 1
    assert len(chunks_of(path, "/piles/0/chains")) >= 2  # earlier snapshots: the last one holds them all
    strips = got["LineStrips2D:strips"]
    n = len(paths)
    assert len(strips) == len(got["force"]) == len(got["rows"]) == len(got["sites"]) == len(got["bonds"]) == n
    h = np.tan(scene.theta_mean) / 2
    for j, p in enumerate(paths):
        pts = np.array(strips[j])
        grains = [(row[i], k[i]) for i in p] + [(row[p[-1]] + 1, to_k[p[-1]])]
        np.testing.assert_allclose(pts, [[x / 2, r * h] for r, x in grains], atol=1e-5)
        assert got["force"][j] == pytest.approx(force[p].max(), rel=1e-12)
        assert got["force_over_row_mean"][j] == pytest.approx(rel[p].max(), rel=1e-6)
        assert got["mean_force"][j] == pytest.approx(force[p].mean(), rel=1e-12)
        assert got["rows"][j] == f"{row[p[0]]}..{row[p[-1]]}" and got["bonds"][j] == len(p)
        assert got["LineStrips2D:radii"][j] == chain_radius(np.float32([rel[p].max()]), scene.option("chain_factor"))[0]
        # the sites text names the strip's points top-down: all of them, or the first ones and the last
        text = got["sites"][j]
        shown = [(int(r), float(x)) for r, x in re.findall(r"\((-?\d+), (-?[\d.]+)\)", text)]
        at = [(round(y / h), float(x)) for x, y in pts]
        if len(at) <= SITES_SHOWN:
            assert shown == at and "..." not in text
        else:
            assert shown == at[: SITES_SHOWN - 2] + at[-1:] and text.endswith(f"({len(at)} sites)")
    assert all(x < 0 for x in got["LineStrips2D:radii"])


def test_chunks_do_not_depend_on_how_the_run_hands_over_its_rows(tmp_path):
    """Rows handed over 7 at a time (a progress bar's batches) or all at once: the same chunks, in whole
    blocks of CHUNK_ROWS rows, and the same chains."""
    from granwarp.io.recording import CHUNK_ROWS

    scene = gw.parse_scene(SCENE)  # more rows than a block
    res = gw.simulate(scene, networks=1)
    rows = res.networks[0]
    layouts = []
    for step in (len(rows), 7):
        path = tmp_path / f"r{step}.rrd"
        rec = Recorder(scene, path, piles=[0])
        for i in range(0, len(rows), step):
            rec.rows(0, i, rows[i : i + step])
        rec.finish(res)
        layouts.append({e: chunks_of(path, e) for e in ("/piles/0/body", "/piles/0/outline", "/piles/0/chains")})
    assert layouts[0] == layouts[1]
    assert layouts[0]["/piles/0/body"] == [(0, CHUNK_ROWS - 1), (CHUNK_ROWS, scene.rows - 1)]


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
    scene = gw.parse_scene(SCENE.replace("enabled = true", "enabled = true\nmax_sites = 300\ndetail = true"))
    _, res, left = record(scene, tmp_path / "big.rrd")
    _, chunks = read(tmp_path / "big.rrd")
    grains = by_row(chunks["/piles/0/grains"], "Points2D:positions")
    widths = [len(r.k) for r in res.networks[0]]
    full = int(np.searchsorted(np.cumsum(widths), 300, side="right"))
    assert sorted(grains) == list(range(full))
    assert deepest_chain_row(chunks) > full
    assert max(by_row(chunks["/piles/0/pushes"], "LineStrips2D:strips")) < full
    assert len(left) == 1 and f"rows {full}..{scene.rows - 1} keep only their body, outline and force chains" in left[0]
    notes = static(chunks, "/notes", "TextDocument:text")[0]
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


def test_detail_is_asked_for_by_the_scene_or_the_command_line(tmp_path):
    """--record-detail (or [recording] detail = true) adds grains, bonds, pushes and rolled grains; a
    scene's detail that is not a boolean is refused with its key; at its default the key stays out of
    the scene's text."""
    out = tmp_path / "o"
    r = CliRunner().invoke(
        app, ["simulate", "perfect-pile", "--rows", "20", "--record-detail", "--out", str(out), "-q"]
    )
    assert r.exit_code == 0, r.output
    _, chunks = read(out / "perfect-pile.rrd")
    assert "/piles/0/grains" in chunks and "/piles/0/bonds" in chunks
    assert "detail = true" in static(chunks, "/scene", "TextDocument:text")[0]
    with pytest.raises(gw.GranwarpError, match=r"recording\.detail.*true or false"):
        gw.parse_scene('name = "x"\nrows = 5\n[recording]\ndetail = 3\n')
    from granwarp.scene import scene_to_toml

    assert "detail" not in scene_to_toml(gw.parse_scene('name = "x"\nrows = 5\n'))


def test_the_view_reads_like_the_papers_figure(recorded, detailed):
    """What a reader sees first: the finished pile (the time panel follows the newest row), the top row
    above the floor in rerun's 2D convention (y down); the chains over everything, their width in UI
    points; the faint body and the outline, which grow with the cursor; a key naming the colours in the
    view; with detail, grains, bonds, pushes and rolled grains hidden but present; panels collapsed."""
    from granwarp.io.recording import CHAIN_COLOR

    scene, res, path, _ = recorded
    _, chunks = read(path)
    assert blueprint_values(path, "TimePanelBlueprint:play_state") == {"/time_panel": [3]}  # 3: following
    # the time panel hidden (its data-density strip would keep the viewer redrawing), on the row timeline
    assert blueprint_values(path, "TimePanelBlueprint:state") == {"/time_panel": [1]}  # 1: hidden
    assert blueprint_values(path, "TimePanelBlueprint:timeline") == {"/time_panel": ["row"]}
    body = by_row(chunks["/piles/0/body"], "LineStrips2D:strips")
    top, bottom = body[0][0], body[scene.rows - 1][0]
    assert top[0][1] < bottom[0][1]  # y grows downwards in the view: top row on top
    floor = chunks["/piles/0/floor"][0]
    origin_y = np.array(floor.column("Arrows2D:origins").to_pylist()[0])[:, 1]
    assert origin_y.min() > bottom[0][1]  # the floor is under the bottom row
    order = chunks["#draw_order"]
    assert order["/piles/0/chains"] > max(order[f"/piles/0/{e}"] for e in ("body", "outline"))

    def packed(c):
        return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | c[3]

    assert last_chains(chunks)[1]["LineStrips2D:colors"] == [packed(CHAIN_COLOR)]
    for entity in ("outline", "body"):
        cs = {c for v in by_row(chunks[f"/piles/0/{entity}"], "LineStrips2D:colors").values() for c in v}
        assert packed(CHAIN_COLOR) not in cs, entity
    # the body: one band per row from the row's first site to its last, drawn twice: in scene units,
    # each point of the body inside two bands (zoomed in), the bottom band ending at the floor, where the
    # floor arrows start; and at least two pixels high on screen (UI points, negative), which fills the
    # body at the overview, where a row is under a pixel high and a thinner band is drawn part-transparent
    h = np.tan(scene.theta_mean) / 2
    radii = by_row(chunks["/piles/0/body"], "LineStrips2D:radii")
    for r, row in enumerate(res.networks[0]):
        scene_band, screen_band = body[r]
        assert scene_band == screen_band
        assert scene_band[0][0] <= row.k.min() / 2 and scene_band[1][0] >= row.k.max() / 2
        assert scene_band[0][1] == scene_band[1][1] == pytest.approx(r * h, abs=1e-5)
        assert radii[r][0] > 0 and radii[r][1] <= -1.0
    centre = np.array([body[r][0][0][1] for r in range(scene.rows)])
    reach = np.array([radii[r][0] for r in range(scene.rows)])
    ys = np.linspace(0, (scene.rows - 1) * h, 20 * scene.rows)
    inside = (np.abs(ys[:, None] - centre[None, :]) <= reach[None, :] * (1 + 1e-6)).sum(1)
    assert inside.min() >= 2
    assert centre[-1] + reach[-1] == pytest.approx(origin_y.min(), rel=1e-6)
    # the outline: four segments per row (two flanks, two inner-region boundaries at |x| = r/2), in UI points
    outline = by_row(chunks["/piles/0/outline"], "LineStrips2D:strips")
    r = scene.rows - 1
    segs = np.array(outline[r])
    assert len(segs) == 4
    row = res.networks[0][r]
    ends = sorted(np.round(segs[:, 1, 0], 6))
    assert ends == sorted(np.round([row.k.min() / 2, row.k.max() / 2, -r / 2, r / 2], 6))
    assert all(x < 0 for v in by_row(chunks["/piles/0/outline"], "LineStrips2D:radii").values() for x in v)
    # the key, in the view: one labelled point per colour, the chains' colour first
    labels = static(chunks, "/piles/0/key", "Points2D:labels")
    swatches = static(chunks, "/piles/0/key_swatches", "Points2D:colors")
    assert "force chain" in labels[0] and swatches[0] == packed(CHAIN_COLOR)
    assert any("inner region" in t for t in labels) and any("flanks" in t for t in labels)
    assert not any("hidden" in t for t in labels)  # nothing hidden without the detail
    # body and outline grow with the cursor; the chains are the latest snapshot
    ranges = blueprint_values(path, "VisibleTimeRanges:ranges")
    grown = {p.split("/overrides/")[1].rsplit("/visualizers")[0] for p in ranges}
    assert {"piles/0/body", "piles/0/outline", "piles/0/floor"} <= grown and "piles/0/chains" not in grown
    views = _view_paths(path, "pile 0")
    (bounds,) = [v for p, v in blueprint_values(path, "VisualBounds2D:range").items() if p.rsplit("/", 1)[0] in views]
    (x0, x1), (y0, y1) = bounds[0]["x_range"], bounds[0]["y_range"]
    xs = np.concatenate([r.k / 2 for r in res.networks[0]])
    assert x0 < xs.min() < xs.max() < x1
    key = np.array(static(chunks, "/piles/0/key", "Points2D:positions"))
    assert y0 < 0 and origin_y.max() < key[:, 1].min() and key[:, 1].max() < y1  # the key under the floor
    assert x0 < key[:, 0].min() and key[:, 0].max() < x1
    panels = blueprint_values(path, "PanelBlueprint:state")
    assert panels == {"/blueprint_panel": [2], "/selection_panel": [2]}  # 2: collapsed
    # with detail: grains, bonds, pushes and rolled grains hidden in the first view, one click away
    hidden = blueprint_values(detailed[2], "EntityBehavior:visible")
    for entity in ("grains", "bonds", "pushes", "rolled"):
        (value,) = [v for p, v in hidden.items() if p.endswith(f"/overrides/piles/0/{entity}/visualizers")]
        assert value == [False], entity
    assert not any("/chains/" in p or "/outline/" in p for p in hidden)
    _, chunks = read(detailed[2])
    assert any("buttress" in t for t in static(chunks, "/piles/0/key", "Points2D:labels"))


def _lab(rgb):
    """CIE L*a*b* (D65) of an sRGB colour."""
    c = np.asarray(rgb[:3], float) / 255
    c = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = m @ c / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def test_the_lines_over_the_body_read_on_both_themes():
    """The flanks, the inner region's boundaries and the chains lie on the sand-coloured body or beside
    it on the theme's background (rerun's light theme white, its dark theme (13, 13, 13)): each differs
    from all three by a colour difference (CIE76) of at least 50, a clearly different colour (a mid grey
    reads as the body's anti-aliased edge on the dark theme: 36 from the body, 46 from white)."""
    from granwarp.io.recording_layout import BODY_COLOR, CHAIN_COLOR, FLANK_COLOR, INNER_EDGE_COLOR

    grounds = {"light theme": (255, 255, 255), "dark theme": (13, 13, 13), "body": BODY_COLOR}
    for line in (FLANK_COLOR, INNER_EDGE_COLOR, CHAIN_COLOR):
        for name, ground in grounds.items():
            assert np.linalg.norm(_lab(line) - _lab(ground)) >= 50, (line, name)


def _view_paths(path, name_start):
    """The blueprint paths (/view/<id>) of the views whose name starts with name_start."""
    names = blueprint_values(path, "ViewBlueprint:display_name")
    return {p for p, v in names.items() if v and v[0].startswith(name_start)}


def test_figures_have_titled_axes_and_hold_the_profiles(recorded):
    """Each profile is a figure: axis titles with units, tick labels, one line per series named in its
    legend, drawn from the result's own values (data_x, data_y), P(f) on a log axis."""
    from granwarp.io import plots
    from granwarp.io.recording import blueprint, figures

    scene, res, path, _ = recorded
    _, chunks = read(path)
    st = chunks["#static"]
    figs = {f.origin: f for f in figures(scene)}
    assert set(figs) == {"plots/lambda", "plots/floor", "plots/stress", "plots/pf"}
    for origin, f in figs.items():
        titles = static(chunks, f"/{origin}/titles", "Points2D:labels")
        # units in brackets on both axes ("[1]" for a number)
        assert titles == [f.xlabel, f.ylabel] and all(t.endswith("]") for t in titles), titles
        assert len(static(chunks, f"/{origin}/ticks", "Points2D:labels")) >= 4
        legend = static(chunks, f"/{origin}/legend", "Points2D:labels")
        for name in legend:
            assert f"/{origin}/{plots.slug(name)}" in st, (origin, name)
        # the legend beside the box, where it hides no line
        box_right = max(p[0] for p in static(chunks, f"/{origin}/frame", "LineStrips2D:strips")[0])
        assert all(p[0] > box_right for p in static(chunks, f"/{origin}/legend", "Points2D:positions"))
    assert figs["plots/pf"].log_y and not figs["plots/floor"].log_y
    v = res.variables()
    x = res.stats("floor").x
    ok = np.isfinite(v["floor_fy"].data)
    np.testing.assert_allclose(static(chunks, "/plots/floor/f_y", "data_x"), x[ok])
    np.testing.assert_allclose(static(chunks, "/plots/floor/f_y", "data_y"), v["floor_fy"].data[ok])
    assert static(chunks, "/plots/stress/legend", "Points2D:labels") == ["sigma_yy", "sigma_xx", "sigma_xy"]
    np.testing.assert_allclose(
        static(chunks, "/plots/stress/sigma_xx", "data_y"), v["sigma_xx"].data[-1][np.isfinite(v["sigma_xx"].data[-1])]
    )
    P = v["pf_linear"].data[0]
    np.testing.assert_allclose(static(chunks, f"/plots/pf/depth_{scene.rows}", "data_y"), P[P > 0])
    # a log axis: the figure's heights are log10 P, linear in the plot box
    strips = static(chunks, f"/plots/pf/depth_{scene.rows}", "LineStrips2D:strips")
    ys = np.concatenate([np.array(s)[:, 1] for s in strips])
    logp = np.log10(P[P > 0])
    slope = np.polyfit(logp[: len(ys)], ys[: len(logp)], 1)
    np.testing.assert_allclose(np.polyval(slope, logp[: len(ys)]), ys[: len(logp)], atol=1e-5)
    assert slope[0] < 0  # y down in the view: larger P higher
    # the lines are lines, and every figure has its own view
    names = dict(_views(blueprint([0], scene)))
    for f in figs.values():
        assert names.get(f.title) == f.origin


def test_recording_ids_are_unique_per_run(tmp_path):
    """Two seeds of one scene, and two runs of one seed, get recording ids of their own: opened together
    they stay two recordings (rerun merges those of one id)."""
    from rerun.chunk import RrdReader

    ids = []
    for i, seed in enumerate((1, 2, 2)):
        scene = gw.parse_scene('name = "same"\nrows = 10\nruns = 1\n').with_overrides(seed=seed)
        rec = Recorder(scene, tmp_path / f"{i}.rrd", piles=[0])
        rec.finish(gw.simulate(scene, recorder=rec))
        (store,) = RrdReader(tmp_path / f"{i}.rrd").recordings()
        assert store.application_id == "granwarp" and store.recording_id.startswith(f"same-seed{seed}-")
        ids.append(store.recording_id)
    assert len(set(ids)) == 3, ids


LAYER = """name = "strip"
geometry = "layer"
rows = 24
runs = 2
seed = 5
[layer]
width = 12
[recording]
enabled = true
"""


def test_a_layer_is_drawn_as_a_layer(tmp_path):
    """A layer's outline is its two sides; it has no inner region, no buttresses, no lambda; its words
    say layer."""
    scene = gw.parse_scene(LAYER + "detail = true\n")
    record(scene, tmp_path / "strip.rrd")
    _, chunks = read(tmp_path / "strip.rrd")
    outline = by_row(chunks["/piles/0/outline"], "LineStrips2D:strips")
    assert sorted(outline) == list(range(scene.rows))
    for r, segs in outline.items():
        segs = np.array(segs)
        assert len(segs) == 2, r
        np.testing.assert_allclose(sorted(segs[:, 0, 0]), [-0.5, scene.layer_width])  # vertical sides
        np.testing.assert_allclose(segs[:, 0, 0], segs[:, 1, 0])
    classes = {c for v in by_row(chunks["/piles/0/grains"], "Points2D:class_ids").values() for c in v}
    assert classes == {1}
    labels = static(chunks, "/piles/0/key", "Points2D:labels")
    assert not any("buttress" in t or "inner region" in t for t in labels) and any("sides" in t for t in labels)
    assert static(chunks, "/plots/lambda/legend", "Points2D:labels") == ["fraction that roll"]
    notes = static(chunks, "/notes", "TextDocument:text")[0]
    assert "layer" in notes and "pile" not in notes and "inner region" not in notes
    from granwarp.io.recording import blueprint

    names = [n for n, _ in _views(blueprint([0], scene))]
    assert names[0].startswith("layer 0") and not any("pile" in n or "lambda" in n for n in names), names


def test_the_default_recording_is_small_and_the_detail_keeps_to_its_budget(tmp_path):
    """pile-400's default recording is under 1 MB (no grains, bonds, pushes or rolled grains); with detail,
    everything for the first DETAIL_SITES sites, then grains, rolled grains and the bonds above twice their
    row's mean (no pushes), chains everywhere; a few MB, said in the notes."""
    scene = gw.load_scene("pile-400").with_overrides(runs=1)
    _, res, left = record(scene, tmp_path / "pile-400.rrd")
    size = (tmp_path / "pile-400.rrd").stat().st_size
    assert size < 1_000_000, size
    assert left == []
    _, res, left = record(scene.with_overrides(recording_detail=True), tmp_path / "detail.rrd")
    assert size < (tmp_path / "detail.rrd").stat().st_size < 4_000_000
    from granwarp.io.recording import DETAIL_SITES, STRONG_BOND

    rows = res.networks[0]
    detail = int(np.searchsorted(np.cumsum([len(r.k) for r in rows]), DETAIL_SITES, side="right"))
    assert 0 < detail < scene.rows
    _, chunks = read(tmp_path / "detail.rrd")
    bonds = by_row(chunks["/piles/0/bonds"], "LineStrips2D:strips")
    pushes = by_row(chunks["/piles/0/pushes"], "LineStrips2D:strips")
    grains = by_row(chunks["/piles/0/grains"], "Points2D:positions")
    assert sorted(grains) == list(range(scene.rows)) and deepest_chain_row(chunks) > detail
    assert max(pushes) < detail
    for r in (detail - 1, detail, scene.rows - 1):
        row = rows[r]
        rel = np.stack([row.f1, row.f2], 1).ravel() / ((row.f1.sum() + row.f2.sum()) / (2 * len(row.k)))
        assert len(bonds.get(r, [])) == (len(rel) if r < detail else np.count_nonzero(rel > STRONG_BOND)), r
    assert len(left) == 1 and f"rows {detail}..{scene.rows - 1} keep their grains" in left[0]


def test_blueprint_names_only_views_with_data(tmp_path):
    """A scene without stress or P(f) gets no stress or P(f) tab; every view's origin holds data."""
    from rerun.chunk import RrdReader

    for text, want, unwanted in (
        (SCENE, ("stress at depth", "P(f)"), ()),
        ('name = "bare"\nrows = 20\nruns = 2\n[recording]\nenabled = true\n', (), ("stress", "P(f)")),
    ):
        scene = gw.parse_scene(text)
        rec = Recorder(scene, tmp_path / f"{scene.name}.rrd", piles=[0])
        res = gw.simulate(scene, recorder=rec)
        rec.finish(res)
        assert len(RrdReader(tmp_path / f"{scene.name}.rrd").blueprints()) == 1
        # the layout the recorder sent: view names and origins
        from granwarp.io.recording import blueprint

        views = _views(blueprint([0], scene))
        assert len(views) >= 3
        names = [n for n, _ in views]
        origins = [o for _, o in views]
        for w in want:
            assert any(w in n for n in names), (w, names)
        for u in unwanted:
            assert not any(u in n for n in names), (u, names)
        _, chunks = read(tmp_path / f"{scene.name}.rrd")
        have = {e.lstrip("/") for e in [*chunks, *chunks["#static"]] if not e.startswith("#")}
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
    r = CliRunner().invoke(
        app,
        [
            "simulate",
            "perfect-pile",
            "--rows",
            "20",
            "--record",
            "--live",
            "--viewer-url",
            url,
            "--out",
            str(out),
            "-q",
        ],
    )
    took = time.perf_counter() - t0
    assert r.exit_code == 0, r.output
    assert f"--live: no viewer answers at {url}; recording to the file only" in r.stderr
    assert (out / "perfect-pile.rrd").stat().st_size > 0 and (out / "perfect-pile.h5").exists()
    assert not list(out.glob(".*.tmp"))
    assert took < 30


@pytest.mark.parametrize(
    "url",
    ["not a url", "http://127.0.0.1:9876/proxy", "rerun+http://127.0.0.1/proxy", "rerun+http://127.0.0.1:99999/proxy"],
)
def test_bad_viewer_url_is_refused_before_anything_is_made(tmp_path, url):
    out = tmp_path / "o"
    r = CliRunner().invoke(
        app, ["simulate", "perfect-pile", "--record", "--live", "--viewer-url", url, "--out", str(out), "-q"]
    )
    assert r.exit_code == 2 and f"--viewer-url: {url!r} is not a rerun viewer address" in r.stderr, r.output
    assert "Traceback" not in r.output and not out.exists()


@pytest.mark.parametrize(
    "extra,reason",
    [
        (["--target-error", "0.5", "--max-piles", "4"], "--target-error runs"),
        (["--checkpoint"], "--checkpoint runs"),
    ],
)
def test_runs_without_a_recording_make_no_recording_files(tmp_path, extra, reason):
    out = tmp_path / "o"
    r = CliRunner().invoke(
        app, ["simulate", "pile-300", "--rows", "12", "--runs", "4", "--record", "--out", str(out), "-q", *extra]
    )
    assert f"recording: not written for {reason}" in r.stderr, r.output
    assert not list(out.rglob("*.rrd")) and not list(out.rglob(".*.tmp"))
    r = CliRunner().invoke(
        app,
        [
            "simulate",
            "pile-300",
            "--rows",
            "12",
            "--runs",
            "4",
            "--record",
            "--live",
            "--out",
            str(tmp_path / "p"),
            "-q",
            *extra,
        ],
    )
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


RESPONSE = """name = "poke"
rows = 40
runs = 4
seed = 3
[observables]
depths = [20, 40]
[response]
forces = [0.01, 1.0]
depth = 5
x = 1.0
[recording]
detail = true
"""


def test_response_record_marks_the_force_and_draws_dv_row_by_row(tmp_path):
    """`granwarp response --record`: the pile with the smallest force, an arrow and a ring at its site, dV/dF
    of every row below it as points (none above), dF's label beside the site, the scale of the cursor row's
    curve, and the ensemble's mean response as one named line per depth; the notes count depths as the
    scene does."""
    path = tmp_path / "poke.toml"
    path.write_text(RESPONSE)
    out = tmp_path / "o"
    r = CliRunner().invoke(app, ["response", str(path), "--out", str(out), "--record", "-q"])
    assert r.exit_code == 0, r.output
    rrd = out / "poke-response.rrd"
    assert rrd.exists() and not list(out.glob(".*.tmp"))
    from granwarp.io.recording import FORCE_COLOR, MORE_LOAD_COLOR

    _, chunks = read(rrd)
    scene = gw.parse_scene(RESPONSE)
    h = np.tan(scene.theta_mean) / 2
    r0, x0 = 4, 1.0
    (arrow,) = chunks["/piles/0/response/force"]
    assert arrow.column("row").to_pylist() == [r0]
    origin = np.array(arrow.column("Arrows2D:origins").to_pylist()[0][0])
    vec = np.array(arrow.column("Arrows2D:vectors").to_pylist()[0][0])
    np.testing.assert_allclose(origin + vec, [x0, r0 * h], atol=1e-5)  # the arrow ends on the site
    assert vec[1] > 0 and abs(vec[0]) < 1e-6  # vertical, down into the pile
    (label,) = chunks["/piles/0/response/label"]
    assert label.column("Points2D:labels").to_pylist()[0] == ["dF = 0.01 W (depth 5, x = 1)"]
    (at,) = label.column("Points2D:positions").to_pylist()[0]
    assert at[0] > x0 + 1 and at[1] < r0 * h  # right of the site and above it: it hides neither
    site = np.array(chunks["/piles/0/response/site"][0].column("Points2D:positions").to_pylist()[0])
    np.testing.assert_allclose(site, [[x0, r0 * h]], atol=1e-5)
    for part in ("force", "site"):  # the selection shows the force and its site as the scene gives them
        (c,) = chunks[f"/piles/0/response/{part}"]
        assert [c.column(f"{k}").to_pylist()[0] for k in ("force_W", "depth", "x", "angle_from_vertical_deg")] == [
            [0.01],
            [5],
            [1.0],
            [0.0],
        ], part
    field = by_row(chunks["/piles/0/response/field"], "Points2D:positions")
    colors = by_row(chunks["/piles/0/response/field"], "Points2D:colors")
    assert min(field) == r0 and max(field) == scene.rows - 1
    # at the force's row only its site changes; one row down, its two descendants (more load)
    np.testing.assert_allclose(np.array(field[r0]), [[x0, r0 * h]], atol=1e-5)
    np.testing.assert_allclose(sorted(np.array(field[r0 + 1])[:, 0]), [x0 - 0.5, x0 + 0.5], atol=1e-6)
    packed = (MORE_LOAD_COLOR[0] << 24) | (MORE_LOAD_COLOR[1] << 16) | (MORE_LOAD_COLOR[2] << 8) | MORE_LOAD_COLOR[3]
    assert set(colors[r0 + 1]) == {packed}
    # the cone widens with depth (the response spreads) and never leaves the pile
    assert len(field[scene.rows - 1]) > len(field[r0 + 5]) > 2
    grains = by_row(chunks["/piles/0/grains"], "Points2D:positions")
    for r in (r0 + 5, scene.rows - 1):
        assert {tuple(np.round(p, 4)) for p in field[r]} <= {tuple(np.round(p, 4)) for p in grains[r]}
    # the profile of each row: dV/dF over that row, its extreme six rows from the row
    prof = by_row(chunks["/piles/0/response/profile"], "LineStrips2D:strips")
    ys = np.array(prof[scene.rows - 1][0])[:, 1]
    assert np.max(np.abs(ys - (scene.rows - 1) * h)) == pytest.approx(6 * h, rel=1e-4)
    scale = by_row(chunks["/piles/0/response/profile_scale"], "Points2D:labels")
    assert sorted(scale) == sorted(prof) and scale[scene.rows - 1][0].startswith(f"depth {scene.rows}: 6 rows = ")
    _field_follows_the_profile(chunks, prof, h)
    # the ensemble's mean response at the measured depths, against k
    from granwarp.workflows.response import simulate_response

    res = simulate_response(scene)
    assert static(chunks, "/plots/response/legend", "Points2D:labels") == [f"depth {d}" for d in scene.measured_depths]
    titles = static(chunks, "/plots/response/titles", "Points2D:labels")
    assert titles == ["x - x0 [grain diameters]", "dV/dF [1]"]
    # the force is off the pile's axis: no mirror average, each line the file's profile and its band the
    # profile's standard error, the notes under the legend saying so
    assert static(chunks, "/plots/response/legend_notes", "Points2D:labels") == ["band: +- 1 standard error"]
    for d, depth in enumerate(scene.measured_depths):
        want = res.variables()["response_fy"].data[0, d] / 0.01
        se = res.variables()["response_fy_se"].data[0, d] / 0.01
        line = f"/plots/response/depth_{depth}"
        np.testing.assert_allclose(static(chunks, line, "data_x"), res.stats.x[want != 0] - x0)
        np.testing.assert_allclose(static(chunks, line, "data_y"), want[want != 0])
        np.testing.assert_allclose(static(chunks, line, "file_mean"), want[want != 0])
        np.testing.assert_allclose(static(chunks, line, "band_half_width"), se[want != 0])
        strips = static(chunks, line, "LineStrips2D:strips")
        assert max(len(s) for s in strips) > 2  # a line, not bars
        _band_surrounds_its_line(chunks, line, se[want != 0])
    arrow_color = arrow.column("Arrows2D:colors").to_pylist()[0][0]
    assert arrow_color == (FORCE_COLOR[0] << 24) | (FORCE_COLOR[1] << 16) | (FORCE_COLOR[2] << 8) | FORCE_COLOR[3]
    notes = static(chunks, "/notes", "TextDocument:text")[0]
    assert "extra force dF = 0.01 W" in notes and "at depth 5 (the scene's [response] depth" in notes
    # the response is the picture: the chains are hidden there, and the notes say so
    hidden = blueprint_values(rrd, "EntityBehavior:visible")
    assert [v for p, v in hidden.items() if p.endswith("/overrides/piles/0/chains/visualizers")] == [[False]]
    assert "The force chains are hidden" in notes
    # without --record, no recording
    r = CliRunner().invoke(app, ["response", str(path), "--out", str(tmp_path / "p"), "-q"])
    assert r.exit_code == 0 and not list((tmp_path / "p").rglob("*.rrd"))


def _field_follows_the_profile(chunks, prof, h):
    """A row's dots are its sites with |dV| at least FIELD_FLOOR of the row's largest (read from the row's
    curve, y = r h - 6 h dV / max |dV|), sized in UI points (rerun's negative radii), their area by |dV|,
    at least FIELD_POINTS[0]; the smallest first (the largest on top); purple more load, green less."""
    from granwarp.io.recording import LESS_LOAD_COLOR, MORE_LOAD_COLOR
    from granwarp.io.recording_response import FIELD_FLOOR, FIELD_POINTS

    def packed(c):
        return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | c[3]

    field = by_row(chunks["/piles/0/response/field"], "Points2D:positions")
    radii = by_row(chunks["/piles/0/response/field"], "Points2D:radii")
    colors = by_row(chunks["/piles/0/response/field"], "Points2D:colors")
    dropped = sized = 0
    for r, (strip,) in prof.items():
        strip = np.array(strip)
        rel = (r * h - strip[:, 1]) / (6 * h)  # dV over the row's largest |dV|
        at = {round(float(x), 3): i for i, x in enumerate(strip[:, 0])}
        idx = np.array([at[round(float(p[0]), 3)] for p in field.get(r, [])], int)
        off = np.setdiff1d(np.arange(len(rel)), idx)
        assert np.all(np.abs(rel[idx]) >= FIELD_FLOOR - 1e-4) and np.all(np.abs(rel[off]) < FIELD_FLOOR + 1e-4), r
        want = np.maximum(FIELD_POINTS[1] * np.sqrt(np.abs(rel[idx])), FIELD_POINTS[0])
        np.testing.assert_allclose(-np.array(radii[r]), want, rtol=1e-3)
        assert np.all(np.diff(np.abs(rel[idx])) >= -1e-5), r
        assert colors[r] == [packed(MORE_LOAD_COLOR) if v > 0 else packed(LESS_LOAD_COLOR) for v in rel[idx]]
        dropped += np.count_nonzero(rel[off])
        sized += np.count_nonzero(want > FIELD_POINTS[0])
    assert dropped > 0 and sized > 0  # both rules at work: sites left out, dots above the smallest


def _band_surrounds_its_line(chunks, line, half_width):
    """A line's band: one vertical segment per point of the line, centred on it, as high as
    2 x half_width in the figure's units, drawn under the line."""
    origin, name = line.rsplit("/", 1)
    band = f"{origin}/bands/{name}"
    segs = np.array(static(chunks, band, "LineStrips2D:strips"))  # (points, 2 ends, xy)
    (strip,) = static(chunks, line, "LineStrips2D:strips")
    pts = np.array(strip)
    y = np.array(static(chunks, line, "data_y"))
    scale = -np.polyfit(y, pts[:, 1], 1)[0]  # plot box units per unit of dV/dF (y down in the view)
    np.testing.assert_allclose(segs[:, 0, 0], pts[:, 0], atol=1e-6)
    np.testing.assert_allclose(segs[:, 1, 0], pts[:, 0], atol=1e-6)
    np.testing.assert_allclose((segs[:, 0, 1] + segs[:, 1, 1]) / 2, pts[:, 1], atol=1e-5)
    np.testing.assert_allclose(np.abs(segs[:, 0, 1] - segs[:, 1, 1]) / 2, scale * half_width, atol=1e-5)
    assert static(chunks, band, "LineStrips2D:draw_order") < static(chunks, line, "LineStrips2D:draw_order")


AXIS = """name = "poke-axis"
rows = 60
runs = 24
seed = 5
[observables]
depths = [30, 60]
[response]
forces = [0.01]
depth = 9
x = 0.0
"""


def _figure_boxes(path, origin, title, n_figures):
    """A figure's labels as rerun draws them in its view at the default window: {entity: [(text, box)]}
    (boxes in the figure's units, y down), the range the view opens on (x0, x1, y0, y1) and the view's
    units per pixel at that window (the range fitted to the view's shape)."""
    from granwarp.io import plots
    from granwarp.io.recording_layout import figure_view_px

    _, chunks = read(path)
    views = _view_paths(path, title)
    (b,) = [v for p, v in blueprint_values(path, "VisualBounds2D:range").items() if p.rsplit("/", 1)[0] in views]
    (x0, x1), (y0, y1) = b[0]["x_range"], b[0]["y_range"]
    w, h = figure_view_px(n_figures)
    px = max((x1 - x0) / w, (y1 - y0) / h)
    out = {}
    for part in ("ticks", "titles", "legend", "legend_notes"):
        if f"/{origin}/{part}" in chunks["#static"]:
            texts = static(chunks, f"/{origin}/{part}", "Points2D:labels")
            ats = static(chunks, f"/{origin}/{part}", "Points2D:positions")
            out[part] = [(t, plots.label_box(t, at, px)) for t, at in zip(texts, ats)]
    return out, (x0, x1, y0, y1), px


def _labels_fit_their_view(boxes, bounds, px):
    """Every label inside the range the view opens on; the x title under the x tick labels and the y
    title above the y tick labels, at least 3 pixels apart; no two labels overlap."""
    x0, x1, y0, y1 = bounds
    every = [box for part in boxes.values() for _, box in part]
    for b in every:
        assert x0 <= b[0] and b[1] <= x1 and y0 <= b[2] and b[3] <= y1, (b, bounds)
    ticks = [b for _, b in boxes["ticks"]]
    under = max(b[2] for b in ticks)  # the x tick labels: the lowest row
    xticks, yticks = [b for b in ticks if b[2] == under], [b for b in ticks if b[2] != under]
    (_, xt), (_, yt) = boxes["titles"]
    assert xt[2] >= max(b[3] for b in xticks) + 3 * px, (xt, xticks)
    assert yt[3] <= min(b[2] for b in yticks) - 3 * px, (yt, yticks)
    for i, a in enumerate(every):
        for b in every[i + 1 :]:
            assert a[1] <= b[0] or b[1] <= a[0] or a[3] <= b[2] or b[3] <= a[2], (a, b)


def test_figure_labels_lie_inside_their_view_apart(recorded):
    """At the default window (1600 x 1000, the four figures stacked right of the pile), each figure's
    labels as rerun 0.41 draws them (boxes centred under their points, sized by plots.label_box) lie
    inside the range its view opens on, the axis titles clear of the tick labels, none over another."""
    from granwarp.io.recording import figures

    scene, _, path, _ = recorded
    figs = figures(scene)
    for f in figs:
        boxes, bounds, px = _figure_boxes(path, f.origin, f.title, len(figs))
        _labels_fit_their_view(boxes, bounds, px)


def test_legend_boxes_line_up_on_the_left(recorded, on_axis):
    """rerun centres a label on its point: each legend entry (and note) is placed so that its box's left
    edge is the legend's, right of the plot box, in every figure of both recording kinds."""
    from granwarp.io.recording import figures

    scene, _, path, _ = recorded
    kinds = [(path, f, len(figures(scene))) for f in figures(scene)]
    resp = gw.parse_scene(AXIS)
    (f,) = figures(resp, {"force": min(resp.option("response.forces"))})
    kinds.append((on_axis[0], f, 1))
    several = 0
    for rrd, f, n in kinds:
        boxes, bounds, px = _figure_boxes(rrd, f.origin, f.title, n)
        lefts = [b[0] for part in ("legend", "legend_notes") for _, b in boxes.get(part, [])]
        assert max(lefts) - min(lefts) < 0.5 * px, (f.origin, lefts)
        several += len(lefts) > 1
        _labels_fit_their_view(boxes, bounds, px)
    assert several >= 4  # lambda, floor, stress and the response (with its notes)


def test_label_widths_are_rerun_s():
    """plots.text_px against label boxes measured on a native screenshot at the window's own pixels
    (rerun 0.41, `benchmarks/recording_screenshots.py`, pile-400): the box is the text's width plus
    LABEL_PAD either side, to within 5 pixels."""
    from granwarp.io.plots import LABEL_PAD, text_px

    measured = {"lambda(r)": 69, "fraction that roll": 106, "row r": 42, "0": 20, "100": 33}
    for text, width in measured.items():
        assert abs(text_px(text) + 2 * LABEL_PAD[0] - width) <= 5, (text, text_px(text))


def test_figure_and_response_colours_are_apart_on_both_themes(on_axis):
    """The figures' first five series colours (the response's depths) differ pairwise and from both
    themes' backgrounds by a CIE76 distance of at least 40, and a recording draws its depths in them in
    order; the response's curve differs by at least 40 from every other colour of its key, the body and
    both backgrounds."""
    from granwarp.io import plots
    from granwarp.io.recording_layout import BODY_COLOR

    grounds = [(255, 255, 255), (13, 13, 13)]
    five = plots.PALETTE[:5]
    for i, a in enumerate(five):
        for b in five[i + 1 :] + grounds:
            assert np.linalg.norm(_lab(a) - _lab(b)) >= 40, (a, b)

    def rgb(c):
        return (c >> 24 & 255, c >> 16 & 255, c >> 8 & 255)

    _, chunks = read(on_axis[0])
    scene = gw.parse_scene(AXIS)
    for d, depth in enumerate(scene.measured_depths):
        (c,) = static(chunks, f"/plots/response/depth_{depth}", "LineStrips2D:colors")
        assert rgb(c) == plots.PALETTE[d][:3], depth
    curve = {rgb(c) for v in by_row(chunks["/piles/0/response/profile"], "LineStrips2D:colors").values() for c in v}
    (curve,) = curve
    key = {rgb(c) for c in static(chunks, "/piles/0/key_swatches", "Points2D:colors")} - {curve}
    assert len(key) >= 5
    for other in [*key, BODY_COLOR, *grounds]:
        assert np.linalg.norm(_lab(curve) - _lab(other)) >= 40, (curve, other)


@pytest.fixture(scope="module")
def on_axis(tmp_path_factory):
    """`granwarp response --record` of a vertical force on a pile's axis: the recording and the file."""
    d = tmp_path_factory.mktemp("axis")
    (d / "axis.toml").write_text(AXIS)
    r = CliRunner().invoke(app, ["response", str(d / "axis.toml"), "--out", str(d), "--record", "-q"])
    assert r.exit_code == 0, r.output
    return d / "poke-axis-response.rrd", d / "poke-axis-response.h5"


def test_the_response_view_opens_on_the_pile_with_its_labels_inside(on_axis):
    """The pile fills its view: in the smallest pile view laid out for, the view the recording opens on
    (letterboxed to that view's shape) is less than 1.25 pile widths wide; dF's label, the curve's scale
    at every row and the key lie inside it, the key under the floor."""
    from granwarp.io.plots import CHAR_PX
    from granwarp.io.recording import KEY_VIEW_PX

    rrd, _ = on_axis
    _, chunks = read(rrd)
    views = _view_paths(rrd, "pile 0")
    (bounds,) = [v for p, v in blueprint_values(rrd, "VisualBounds2D:range").items() if p.rsplit("/", 1)[0] in views]
    (x0, x1), (y0, y1) = bounds[0]["x_range"], bounds[0]["y_range"]
    body = by_row(chunks["/piles/0/body"], "LineStrips2D:strips")
    lo, hi = min(s[0][0][0] for s in body.values()), max(s[0][1][0] for s in body.values())
    floor = max(s[0][0][1] for s in body.values())
    shown = max(x1 - x0, (y1 - y0) * KEY_VIEW_PX[0] / KEY_VIEW_PX[1])
    assert (hi - lo) / shown > 0.8, ((lo, hi), (x0, x1, y0, y1))
    per_px = shown / KEY_VIEW_PX[0]

    def inside(at, text):
        half = CHAR_PX * len(text) / 2 * per_px
        return x0 <= at[0] - half and at[0] + half <= x1 and y0 <= at[1] <= y1

    (label,) = chunks["/piles/0/response/label"]
    (text,), (at,) = label.column("Points2D:labels").to_pylist()[0], label.column("Points2D:positions").to_pylist()[0]
    assert inside(at, text), (at, text)
    scales = by_row(chunks["/piles/0/response/profile_scale"], "Points2D:labels")
    places = by_row(chunks["/piles/0/response/profile_scale"], "Points2D:positions")
    assert len(scales) == 60 - 8 and all(inside(places[r][0], scales[r][0]) for r in scales)
    key = np.array(static(chunks, "/piles/0/key", "Points2D:positions"))
    for at, text in zip(key, static(chunks, "/piles/0/key", "Points2D:labels")):
        assert inside(at, text) and at[1] > floor, text


def test_the_response_figure_averages_mirror_images_on_the_axis_with_bands(on_axis):
    """A vertical force on the pile's axis: the ensemble is mirror symmetric about x0 (the response's
    centre lies on the axis within its errors), so each depth's line is the mean of the two, its band
    the mean of their standard errors, and the notes under the legend say so; the file's own profile
    rides along (file_mean)."""
    import h5py

    rrd, h5 = on_axis
    _, chunks = read(rrd)
    with h5py.File(h5) as f:
        x, fy, se = f["x"][:], f["response_fy"][0] / 0.01, f["response_fy_se"][0] / 0.01
        centre, centre_se = f["response_centre"][0], f["response_centre_se"][0]
    grid = {round(2 * v): i for i, v in enumerate(x)}

    def at(values, u):
        return np.array([values[grid[round(2 * v)]] if round(2 * v) in grid else 0.0 for v in u])

    assert static(chunks, "/plots/response/legend", "Points2D:labels") == ["depth 30", "depth 60"]
    notes = static(chunks, "/plots/response/legend_notes", "Points2D:labels")
    assert notes == ["x0 + u and x0 - u averaged", "band: +- 1 standard error"]
    for d, depth in enumerate((30, 60)):
        line = f"/plots/response/depth_{depth}"
        u = np.array(static(chunks, line, "data_x"))
        assert sorted(np.round(u, 6)) == sorted(np.round(-u, 6))  # both sides of every site drawn
        np.testing.assert_allclose(static(chunks, line, "data_y"), (at(fy[d], u) + at(fy[d], -u)) / 2, atol=1e-12)
        np.testing.assert_allclose(static(chunks, line, "file_mean"), at(fy[d], u), atol=1e-12)
        band = (at(se[d], u) + at(se[d], -u)) / 2
        np.testing.assert_allclose(static(chunks, line, "band_half_width"), band, atol=1e-12)
        _band_surrounds_its_line(chunks, line, band)
        # the ensemble is symmetric: the response's centre is on the axis to within 4 of its errors (a force
        # 5 degrees from the vertical moves it 6 errors away in this scene)
        assert abs(centre[d]) < 4 * centre_se[d], (centre[d], centre_se[d])
    text = static(chunks, "/notes", "TextDocument:text")[0]
    assert "mirror symmetric" in text and "x0 + u and at x0 - u" in text


def test_the_mirror_average_is_taken_only_where_the_ensemble_is_symmetric():
    """A vertical force on a pile's axis or anywhere on a layer without a point load: symmetric. Off the
    axis, at an angle, with tilted links (ordered sweeps) or a point load on a layer: the profile as it is."""
    from granwarp.io.recording_response import mirror_symmetric

    pile = 'name = "m"\nrows = 20\n[observables]\ndepths = [20]\n[response]\nforces = [0.1]\ndepth = 3\n'
    layer = pile.replace("rows = 20\n", 'rows = 20\ngeometry = "layer"\n[layer]\nwidth = 16\n')
    assert mirror_symmetric(gw.parse_scene(pile + "x = 0.0\n"))
    assert not mirror_symmetric(gw.parse_scene(pile + "x = 1.0\n"))
    assert not mirror_symmetric(gw.parse_scene(pile + "x = 0.0\nangle_deg = 10.0\n"))
    assert not mirror_symmetric(gw.parse_scene(pile + "x = 0.0\n[contact]\ntilt_deg = 5.0\n"))
    assert mirror_symmetric(gw.parse_scene(layer + "x = 5.0\n"))
    point = layer.replace("width = 16\n", 'width = 16\nload = "point"\nload_value = 1.0\nload_site = 3\n')
    assert not mirror_symmetric(gw.parse_scene(point + "x = 5.0\n"))


def test_mirror_images_leave_a_pile_and_wrap_round_a_layer():
    """The mirror of site k about k0 is 2 k0 - k: on a pile's grid a site whose image no pile reaches is
    averaged with 0; on a layer k wraps modulo twice its width."""
    from types import SimpleNamespace

    from granwarp.io.recording_response import depth_lines

    v = np.arange(1.0, 9.0)
    fy, se = (2 * v)[None, None], (0.2 * v)[None, None]
    stats = SimpleNamespace(forces=np.array([2.0]), depths=(5,), x0=1.0, k_lo=0)
    (ln,) = depth_lines(stats, fy, se, 0, symmetric=True, period=4)  # k = 0..7, k0 = 2
    image = [4, 3, 2, 1, 0, 7, 6, 5]
    np.testing.assert_allclose(ln.x, np.arange(8) / 2 - 1.0)
    np.testing.assert_allclose(ln.y, (v + v[image]) / 2)
    np.testing.assert_allclose(ln.band, 0.05 * (v + v[image]))
    np.testing.assert_allclose(ln.mean, v)
    pile = SimpleNamespace(forces=np.array([2.0]), depths=(5,), x0=0.0, k_lo=-3)  # k = -3..4, k0 = 0
    (ln,) = depth_lines(pile, fy, se, 0, symmetric=True)
    # the image of k is -k: k = -3 .. 3 land on the grid, k = 4 on -4, off it
    mirrored = np.array([v[k + 3] if -3 <= k <= 4 else 0.0 for k in -np.arange(-3, 5)])
    np.testing.assert_allclose(ln.y, (v + mirrored) / 2)
    (ln,) = depth_lines(pile, fy, se, 0, symmetric=False)
    np.testing.assert_allclose(ln.y, v)
    np.testing.assert_allclose(ln.band, 0.1 * v)
