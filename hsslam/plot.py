"""Matplotlib figures of hsslam results.

Figures are drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas, so importing
this module never selects a GUI backend and plotting works on headless machines.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import Affine2D

from hsslam.gvg.graph import GVG
from hsslam.world.grid import FREE, OCCUPIED, OccupancyGrid

# Grey levels of the map image: free white, occupied black, unknown mid grey.
_FREE_GREY, _OCC_GREY, _UNKNOWN_GREY = 1.0, 0.0, 0.75

# Marker style of a node by degree (boundary, lone-cycle anchor, meet nodes).
_NODE_STYLE: dict[int, tuple[str, str]] = {
    1: ("v", "tab:green"),
    2: ("s", "tab:purple"),
    3: ("o", "tab:orange"),
    4: ("o", "tab:red"),
}
_HIGH_STYLE = ("D", "tab:brown")


def _map_image(grid: OccupancyGrid) -> np.ndarray:
    img = np.full(grid.shape, _UNKNOWN_GREY)
    img[grid.cells == FREE] = _FREE_GREY
    img[grid.cells == OCCUPIED] = _OCC_GREY
    return img


def plot_gvg(
    grid: OccupancyGrid, gvg: GVG, path: str | Path, *, title: str | None = None, dpi: int = 150
) -> Path:
    """Write a PNG of ``grid`` with ``gvg`` drawn over it.

    Parameters
    ----------
    grid
        The map (drawn in world metres with its origin and yaw; free white, occupied black,
        unknown grey).
    gvg
        The graph: edges as blue lines, nodes as markers by degree; the legend gives the
        number of nodes of each degree.
    path
        The PNG file to write (its folder is created).
    title
        Figure title; default: the node and edge counts.
    dpi
        Resolution of the PNG.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    width_m, height_m = grid.size_m
    aspect = height_m / width_m
    fig = Figure(figsize=(9.0, max(3.0, min(9.0 * aspect, 14.0)) + 0.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x0, y0, yaw = grid.origin
    image = ax.imshow(
        _map_image(grid),
        cmap="gray",
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=(x0, x0 + width_m, y0, y0 + height_m),
        interpolation="nearest",
    )
    if yaw != 0.0:
        image.set_transform(Affine2D().rotate_around(x0, y0, yaw) + ax.transData)
    corners = grid.cell_to_world(
        np.array([[0, 0], [0, grid.shape[1]], grid.shape, [grid.shape[0], 0]])
    )
    ax.set_xlim(corners[:, 0].min(), corners[:, 0].max())
    ax.set_ylim(corners[:, 1].min(), corners[:, 1].max())
    ax.set_aspect("equal")

    line_width = 1.2 if len(gvg) < 500 else 0.7
    for edge in gvg.edges:
        ax.plot(edge.polyline[:, 0], edge.polyline[:, 1], color="tab:blue", lw=line_width)
    handles = [Line2D([], [], color="tab:blue", lw=line_width, label=f"edges: {len(gvg.edges)}")]
    nodes = [gvg.node(i) for i in gvg.node_ids]
    size = 5.0 if len(nodes) < 500 else 3.0
    for degree, count in gvg.degree_counts().items():
        marker, colour = _NODE_STYLE.get(degree, _HIGH_STYLE)
        xy = np.array([n.xy for n in nodes if n.degree == degree])
        ax.plot(xy[:, 0], xy[:, 1], ls="", marker=marker, color=colour, ms=size, mec="k", mew=0.4)
        kind = "boundary" if degree == 1 else "meet"
        handles.append(
            Line2D(
                [],
                [],
                ls="",
                marker=marker,
                color=colour,
                mec="k",
                mew=0.4,
                label=f"degree {degree} ({kind}): {count}",
            )
        )
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"GVG: {len(nodes)} nodes, {len(gvg.edges)} edges")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path
