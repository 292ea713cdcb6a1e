"""The GVG drawn over its map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.lines import Line2D

from hsslam.gvg.graph import GVG
from hsslam.plot.base import map_figure
from hsslam.world.grid import OccupancyGrid

# Marker style of a node by degree (boundary, lone-cycle anchor, meet nodes).
_NODE_STYLE: dict[int, tuple[str, str]] = {
    1: ("v", "tab:green"),
    2: ("s", "tab:purple"),
    3: ("o", "tab:orange"),
    4: ("o", "tab:red"),
}
_HIGH_STYLE = ("D", "tab:brown")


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
    fig, ax = map_figure(grid)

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
    ax.set_title(title or f"GVG: {len(nodes)} nodes, {len(gvg.edges)} edges")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path
