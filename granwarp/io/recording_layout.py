"""A recording's look: its colours, the figures it holds, and the layout (rerun blueprint) it opens on.

The layout opens on the finished pile: the time panel follows the newest row (rerun's "following" play
state), so the first picture is the whole pile, not the top row; scrubbing the `row` timeline builds the
pile top-down again. The time panel opens hidden (its toggle in the viewer's top bar shows it): a shown
time panel's data-density strip keeps the viewer redrawing for several frames after the first view is
complete (it eases its scale in, frame by frame), which on a software-rendered display is seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# a perceptual ramp (viridis, 6 stops) for bond force / row mean in [0, chain factor]
RAMP = np.array([[68, 1, 84], [65, 68, 135], [42, 120, 142], [34, 168, 132], [122, 209, 81], [253, 231, 37]], float)
# colours chosen to read on both of rerun's themes (white and near-black backgrounds), one hue per meaning
BODY_COLOR = (222, 205, 168, 255)
# the flanks border the sand-coloured body on one side and the theme's background on the other: a hue
# apart from all three (a grey reads as the body's anti-aliased edge on the dark theme)
FLANK_COLOR = (0, 140, 150, 255)
INNER_EDGE_COLOR = (60, 140, 220, 255)
INNER_COLOR = (214, 178, 112, 255)
OUTER_COLOR = (96, 140, 196, 255)
ROLLED_COLOR = (250, 250, 250, 255)  # a small white dot on the grain: its region colour stays a ring
PUSH_COLOR = (255, 140, 0, 255)
CHAIN_COLOR = (220, 20, 20, 255)
# the response's curve of the cursor's row: over the body, beside the force's orange and the dots'
# purple and green, at least 50 from each and from both themes' backgrounds (CIE76)
CURVE_COLOR = (240, 100, 150, 255)
FLOOR_COLOR = (150, 100, 50, 255)
FORCE_COLOR = (230, 120, 0, 255)
MORE_LOAD_COLOR = (170, 30, 190, 255)
LESS_LOAD_COLOR = (20, 150, 90, 255)
# what is drawn over what (rerun's draw_order: higher on top): the chains over everything they cross
DRAW_ORDER = {
    "body": 5.0,
    "grains": 10.0,
    "bonds": 20.0,
    "pushes": 25.0,
    "rolled": 30.0,
    "outline": 35.0,
    "chains": 40.0,
    "floor": 45.0,
}
DETAIL = ("grains", "bonds", "pushes", "rolled")  # recorded on request ([recording] detail), hidden at first
TIME_PANEL_STATE = "hidden"  # see the module's docstring
GROWING = ("body", "outline", "floor", *DETAIL, "response/field")  # drawn from the top row to the cursor's


WINDOW_PX = (1600, 1000)  # the viewer's default window, which the figures' labels are laid out for
CHROME_PX = (4, 36, 24)  # the right column's borders, the viewer's top bar and a view's title bar


def figure_view_px(n_figures: int) -> tuple[float, float]:
    """The pixels of a figure's view at the default window: the right column (2 of 5 column shares),
    its height shared 2 : 2 : .. : 1 by the figures and the notes (see blueprint)."""
    side, bar, title = CHROME_PX
    return (WINDOW_PX[0] * 2 / 5 - side, (WINDOW_PX[1] - bar) * 2 / (2 * n_figures + 1) - title)


@dataclass(frozen=True)
class Figure:
    origin: str  # its entities' path (plots/<name>)
    title: str  # the view's name: short, so that a narrow view does not cut it
    xlabel: str
    ylabel: str
    log_y: bool = False


def figures(scene, response: dict | None = None) -> list[Figure]:
    """The figures a recording of `scene` holds: only those whose data the run computes."""
    if response is not None:
        depths = ", ".join(map(str, scene.measured_depths))
        return [
            Figure(
                "plots/response",
                f"mean response to dF = {response['force']:g} W at depths {depths}",
                "x - x0 [grain diameters]",
                "dV/dF [1]",
            )
        ]
    plan = scene.plan()
    layer = scene.geometry == "layer"
    out = []
    if not layer or plan.has("diagnostics"):
        out.append(
            Figure(
                "plots/lambda",
                "fraction of sites that roll" if layer else "lambda(r) and the fraction of sites that roll",
                "row r [1]",
                "fraction [1]" if layer else "lambda, fraction [1]",
            )
        )
    if plan.has("floor"):
        out.append(Figure("plots/floor", "floor forces of the bottom row", "x [grain diameters]", "f [W]"))
    if plan.has("stress"):
        deepest = scene.measured_depths[-1]
        out.append(Figure("plots/stress", f"stress at depth {deepest}", "x [grain diameters]", "sigma [W per grain]"))
    if plan.has("force_distribution"):
        depths = ", ".join(map(str, scene.measured_depths))
        out.append(
            Figure("plots/pf", f"P(f) of the inner sites at depth {depths}", "f = V/<V> [1]", "P(f) [1]", log_y=True)
        )
    return out


def blueprint(
    piles: list[int],
    scene,
    *,
    bounds: dict | None = None,
    response: dict | None = None,
    detail: bool = False,
):
    """The recording's layout: only views whose data the recording will hold. bounds: a pile or a
    figure's origin -> the (x_min, x_max, y_min, y_max) its view opens on; response: the recorded force
    (see Recorder); detail: grains, bonds, pushes and rolled grains are recorded (hidden at first)."""
    import rerun.blueprint as rrb

    bounds = bounds or {}
    grow = rrb.VisibleTimeRanges(
        [
            rrb.VisibleTimeRange(
                "row", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
            )
        ]
    )
    word = "layer" if scene.geometry == "layer" else "pile"
    pile_views = []
    for p in piles:
        # the chains are one snapshot of the pile so far (latest-at): the rest grows row by row
        over = {f"piles/{p}/{e}": grow for e in GROWING}
        for e in DETAIL if detail else ():
            over[f"piles/{p}/{e}"] = [grow, rrb.EntityBehavior(visible=False)]
        if response is not None:
            # the curve of the row at the cursor only (and its scale): it runs down the pile with the cursor
            at_cursor = rrb.VisibleTimeRanges(
                [
                    rrb.VisibleTimeRange(
                        "row",
                        start=rrb.TimeRangeBoundary.cursor_relative(),
                        end=rrb.TimeRangeBoundary.cursor_relative(),
                    )
                ]
            )
            over[f"piles/{p}/response/profile"] = at_cursor
            over[f"piles/{p}/response/profile_scale"] = at_cursor
            # the response is the picture: the chains one click away
            over[f"piles/{p}/chains"] = rrb.EntityBehavior(visible=False)
        b = bounds.get(p)
        pile_views.append(
            rrb.Spatial2DView(
                name=f"{word} {p}" + (" with the force dF" if response is not None else ""),
                origin=f"piles/{p}",
                overrides=over,
                visual_bounds=rrb.VisualBounds2D(x_range=b[:2], y_range=b[2:]) if b else None,
            )
        )
    right = []
    for f in figures(scene, response):
        b = bounds.get(f.origin)
        right.append(
            rrb.Spatial2DView(
                name=f.title,
                origin=f.origin,
                visual_bounds=rrb.VisualBounds2D(x_range=b[:2], y_range=b[2:]) if b else None,
            )
        )
    right.append(
        rrb.Tabs(rrb.TextDocumentView(name="notes", origin="notes"), rrb.TextDocumentView(name="scene", origin="scene"))
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(*pile_views) if len(pile_views) > 1 else pile_views[0],
            rrb.Vertical(*right, row_shares=[2] * (len(right) - 1) + [1]),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state=TIME_PANEL_STATE, timeline="row", play_state="following"),
    )
