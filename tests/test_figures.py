"""What a reader of the figures sees: every file format, error bars that stay on log axes, legends
beside the data, titles inside their panels, and mathtext wherever a label has mathematics."""

import numpy as np
import pytest
from typer.testing import CliRunner

import granwarp as gw
from granwarp.cli.main import app
from granwarp.core import plotting
from granwarp.core.errors import GranwarpError
from granwarp.workflows.report import compare_report, load_summary, report

from conftest import FULL_SCENE

pytest.importorskip("matplotlib")

FULL = FULL_SCENE.format(name="figs")
MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-"}


def valid(path, fmt) -> bool:
    head = path.read_bytes()[:400]
    if fmt == "svg":
        return b"<svg" in head and path.read_text().rstrip().endswith("</svg>")
    return head.startswith(MAGIC[fmt])


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    return gw.write_summary(tmp_path_factory.mktemp("figs") / "figs.h5", gw.simulate(gw.parse_scene(FULL)))


@pytest.fixture
def drawn(monkeypatch):
    """The figures drawn while a test runs, by file name, kept open."""
    figs = {}
    real_save = plotting.save

    def keep(fig, path, fmt="png"):
        out = real_save(fig, path, fmt)
        figs[out.name] = fig
        return out

    plt = plotting.pyplot()
    real_close = plt.close
    monkeypatch.setattr(plotting, "save", keep)
    monkeypatch.setattr(plt, "close", lambda *a: None)
    yield figs
    real_close("all")


def texts(fig) -> list[str]:
    from matplotlib.text import Text

    return [t.get_text() for t in fig.findobj(Text) if t.get_text()]


def no_plain_math(name, fig) -> None:
    """Mathematics in mathtext, as beside it: no "+-", "sin^2(alpha)" or "->" as plain text."""
    for t in texts(fig):
        assert "+-" not in t and "sin^2(" not in t and "-> 0" not in t and "sqrt(" not in t, (name, t)


def outside(ax) -> bool:
    """The axes' legend lies wholly outside its data area."""
    leg = ax.get_legend()
    assert leg is not None
    r = ax.figure.canvas.get_renderer()
    return not leg.get_window_extent(r).overlaps(ax.get_window_extent(r))


def panel(fig, start: str):
    [ax] = [a for a in fig.axes if a.get_title().startswith(start)]
    return ax


def bars_stay_positive(fig) -> None:
    for ax in fig.axes:
        if ax.get_yscale() != "log":
            continue
        for c in ax.collections:
            for seg in getattr(c, "get_segments", list)():
                assert np.all(np.asarray(seg)[:, 1] > 0), f"{ax.get_title()}: an error bar reaches 0 on a log axis"


@pytest.mark.parametrize("fmt", ["pdf", "svg"])
def test_report_writes_every_figure_in_the_format(summary, tmp_path, fmt):
    r = CliRunner().invoke(app, ["report", str(summary), "--out", str(tmp_path), "--format", fmt])
    assert r.exit_code == 0, r.output
    files = sorted(tmp_path.iterdir())
    assert sorted(p.stem for p in files) == sorted(
        ["fig2_pile_chains", "floor_forces", "fig5_stress", "fig6_mohr_coulomb", "fig4_pf", "lambda", "fabric"]
    )
    for p in files:
        assert p.suffix == "." + fmt and valid(p, fmt), p


def test_a_bad_format_is_refused_before_any_work(summary, tmp_path):
    with pytest.raises(GranwarpError, match=r"--format: must be png, pdf or svg, got 'jpg'"):
        plotting.check_format("jpg")
    for args in (
        ["report", str(summary)],
        ["compare", "--runs", "2", "--rows", "20"],
        ["response", "response-q", "--runs", "2"],
        ["study", "accuracy", "--rows", "20"],
    ):
        out = tmp_path / args[0]
        r = CliRunner().invoke(app, [*args, "--out", str(out), "--format", "jpg"])
        assert r.exit_code == 2, (args, r.output)
        assert r.stderr.strip().splitlines() == ["error: --format: must be png, pdf or svg, got 'jpg'"], r.stderr
        assert not out.exists(), args


def test_pf_error_bars_stay_on_the_log_axes_and_labels_use_mathtext(summary, tmp_path, drawn):
    report(summary, tmp_path)
    v = load_summary(summary)["vars"]
    # enough empty-ish bins at 4 piles that some bars would reach zero
    assert np.any((v["pf_linear_se"] >= v["pf_linear"]) & (v["pf_linear"] > 0))
    bars_stay_positive(drawn["fig4_pf.png"])
    for name, fig in drawn.items():
        no_plain_math(name, fig)


def test_log_errorbar_cuts_only_the_bars_that_reach_zero():
    plt = plotting.pyplot()
    fig, ax = plt.subplots()
    ax.set_yscale("log")
    plotting.log_errorbar(ax, [1, 2], [1.0, 0.1], [0.5, 0.2], fmt="o")
    [col] = [c for c in ax.collections if hasattr(c, "get_segments")]
    lows = sorted(seg[:, 1].min() for seg in map(np.asarray, col.get_segments()))
    assert lows == pytest.approx([plotting.LOG_FLOOR * 0.1, 0.5])
    plt.close(fig)


def test_fabric_draws_the_anisotropy_not_two_mirrored_components(summary, tmp_path, drawn):
    report(summary, tmp_path)
    v = load_summary(summary)["vars"]
    fig = drawn["fabric.png"]
    r = v["row"] + 1
    lines = [
        (np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)) for a in fig.axes for ln in a.get_lines()
    ]

    def drawn_curve(y):
        return any(len(x) == len(r) and np.allclose(ly, y, equal_nan=True) for x, ly in lines)

    assert drawn_curve(v["fabric_anisotropy"]) and drawn_curve(v["carrying_fraction"])
    assert not (drawn_curve(v["fabric_xx"]) and drawn_curve(v["fabric_yy"]))


def test_compare_figures_in_svg_with_titles_inside_and_bars_on_log_axes(tmp_path, drawn):
    r = CliRunner().invoke(
        app, ["compare", "--runs", "4", "--rows", "60", "--out", str(tmp_path), "-q", "--format", "svg"]
    )
    assert r.exit_code == 0, r.output
    folder = tmp_path / "compare-quick-compare-report"
    for name in ("compare_stress", "compare_mc", "compare_pf"):
        assert valid(folder / f"{name}.svg", "svg")
    fig = drawn["compare_pf.svg"]
    rend = fig.canvas.get_renderer()
    for ax in fig.axes:
        assert ax.title.get_window_extent(rend).width <= ax.get_window_extent(rend).width + 1, ax.get_title()
    bars_stay_positive(fig)
    for name in ("compare_stress.svg", "compare_mc.svg", "compare_pf.svg"):
        no_plain_math(name, drawn[name])
    compare_report(tmp_path / "compare-quick-compare.h5", tmp_path / "png")
    assert valid(tmp_path / "png" / "compare_pf.png", "png")


def test_response_figure_in_pdf_keeps_lengths_apart_from_ratios(tmp_path, drawn):
    r = CliRunner().invoke(
        app, ["response", "response-q", "--runs", "4", "--out", str(tmp_path), "-q", "--format", "pdf"]
    )
    assert r.exit_code == 0, r.output
    assert valid(tmp_path / "response-q-response-report" / "response.pdf", "pdf")
    fig = drawn["response.pdf"]
    lengths = panel(fig, "(b)")
    assert lengths.get_ylabel() == "grain diameters"
    assert not any("height" in ln.get_label() for ln in lengths.get_lines())
    assert "fraction of" in panel(fig, "(c)").get_ylabel()
    for start in ("(b)", "(c)", "(d)", "(e)", "(f)"):
        assert outside(panel(fig, start)), start
    # the peaks of the smallest and the largest force coincide where the response is linear: each force
    # has its own line style and marker size, so the one drawn second does not hide the other
    # each peak series is an errorbar (its errors over runs): the label is the container's, the line its first
    peaks = [c.lines[0] for c in panel(fig, "(d)").containers if "peak" in c.get_label()]
    assert len(peaks) == 4
    styles = {(ln.get_linestyle(), ln.get_markersize()) for ln in peaks}
    assert len(styles) == 2
    bars_stay_positive(fig)
    no_plain_math("response.pdf", fig)


def test_study_figure_labels_its_time_axis_and_keeps_the_depth_legend_off_the_data(tmp_path, drawn):
    r = CliRunner().invoke(
        app,
        [
            "study",
            "accuracy",
            "--rows",
            "40",
            "--sizes",
            "4,8",
            "--tolerances",
            "1e-12,1e-6",
            "--out",
            str(tmp_path),
            "--format",
            "svg",
        ],
    )
    assert r.exit_code == 0, r.output
    assert valid(tmp_path / "study-quick-accuracy-report" / "accuracy.svg", "svg")
    fig = drawn["accuracy.svg"]
    a = panel(fig, "(a)")
    lo, hi = a.get_xlim()
    shown = [t.get_text() for t in a.get_xticklabels() if t.get_text() and lo <= t.get_position()[0] <= hi]
    assert len(shown) >= 2, shown
    assert outside(panel(fig, "(d)"))
    no_plain_math("accuracy.svg", fig)
