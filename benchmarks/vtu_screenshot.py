"""The VTU dump of a stored pile network as ParaView shows it, rendered offscreen by pyvista.

    python benchmarks/vtu_screenshot.py [--rows 120] [--chain-factor 3] [--out docs/figures/vtu]

Simulates one pile of `paper-fig2-quick` (its network stored), dumps it with `granwarp analyse --vtu`,
reads the dump back with pyvista (VTK's own reader, the one ParaView uses) and renders it offscreen:
every bond coloured by its force over its row's mean, the force chains (cell data `chain` = 1) drawn
thick in black, the sites that roll (point data `rolled`) as red (right) and blue (left) points. Writes
`<out>/pile-network.png` and `<out>/pile-network-top.png` (its top 24 rows). Needs pyvista (pip install
pyvista) and a way to render without a display: VTK's OSMesa or EGL build, or Debian's xvfb
(`xvfb-run -a python benchmarks/vtu_screenshot.py`).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path


def dump(rows: int, chain_factor: float, folder: Path) -> Path:
    scene = folder / "vtu-pile.toml"
    scene.write_text(
        f'name = "vtu-pile"\nrows = {rows}\nruns = 1\nseed = 2\n[observables]\nchains = true\nnetwork_piles = 1\n'
    )
    gw = [sys.executable, "-m", "granwarp.cli.main"]
    subprocess.run([*gw, "simulate", str(scene), "--out", str(folder), "-q", "--no-record"], check=True)
    vtu = folder / "pile.vtu"
    subprocess.run(
        [*gw, "analyse", str(folder / "vtu-pile.h5"), "--chain-factor", str(chain_factor), "--vtu", str(vtu), "-q"],
        check=True,
    )
    return vtu


def render(vtu: Path, png: Path, chain_factor: float, rows: int | None = None) -> None:
    """The dump rendered to `png`: the whole pile, or its top `rows` rows."""
    import pyvista as pv

    pv.OFF_SCREEN = True
    grid = pv.read(vtu)
    if rows is not None:
        grid = grid.extract_points(grid.point_data["row"] <= rows, adjacent_cells=False)
    bonds = grid.copy()
    bonds.cell_data["force / row mean"] = grid.cell_data["relative"]
    chains = grid.extract_cells(grid.cell_data["chain"] == 1)
    rolled = grid.point_data["rolled"]
    plot = pv.Plotter(off_screen=True, window_size=(1600, 900) if rows is None else (1200, 900))
    plot.set_background("white")
    bar = dict(vertical=True, position_x=0.87, position_y=0.12, height=0.76, width=0.035, color="black")
    plot.add_mesh(
        bonds,
        scalars="force / row mean",
        cmap="viridis",
        clim=(0, 3),
        line_width=1.0 if rows is None else 2.5,
        scalar_bar_args=dict(bar, title="force / row mean"),
    )
    if chains.n_cells:
        plot.add_mesh(chains, color="black", line_width=3 if rows is None else 6)
    for sign, colour in ((1, "red"), (-1, "blue")):
        pts = grid.points[rolled == sign]
        if len(pts):
            plot.add_points(pts, color=colour, point_size=3 if rows is None else 9, render_points_as_spheres=True)
    plot.view_xy()
    plot.camera.tight(padding=0.04)
    plot.camera.zoom(0.86)  # room at the right for the colour bar
    what = "whole pile" if rows is None else f"top {rows} rows"
    plot.add_text(
        f"{what}: chains (black) above {chain_factor:g} x their row's mean; rolling sites red (right), blue (left)",
        font_size=10,
        color="black",
    )
    plot.screenshot(str(png))
    plot.close()
    print(f"wrote {png}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=120)
    ap.add_argument("--chain-factor", type=float, default=3.0)
    ap.add_argument("--out", type=Path, default=Path("docs/figures/vtu"))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as d:
        vtu = dump(a.rows, a.chain_factor, Path(d))
        render(vtu, a.out / "pile-network.png", a.chain_factor)
        render(vtu, a.out / "pile-network-top.png", a.chain_factor, rows=24)


if __name__ == "__main__":
    main()
