"""Shared pieces of the figures: a bare Agg figure with the map drawn in world metres."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import Affine2D

from hsslam.world.grid import FREE, OCCUPIED, OccupancyGrid

# Grey levels of the map image: free white, occupied black, unknown mid grey; faded (a
# background for figures drawn in dark colours on top): occupied and unknown light greys.
_FREE_GREY, _OCC_GREY, _UNKNOWN_GREY = 1.0, 0.0, 0.75
_FADED_OCC_GREY, _FADED_UNKNOWN_GREY = 0.8, 0.9


def new_figure(width: float, height: float) -> Figure:
    """A figure on the Agg canvas (never a GUI backend)."""
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def map_image(grid: OccupancyGrid, *, faded: bool = False) -> np.ndarray:
    """Grey levels of the cells (row 0 = lowest y); ``faded``: light greys for rock and
    unknown space."""
    img = np.full(grid.shape, _FADED_UNKNOWN_GREY if faded else _UNKNOWN_GREY)
    img[grid.cells == FREE] = _FREE_GREY
    img[grid.cells == OCCUPIED] = _FADED_OCC_GREY if faded else _OCC_GREY
    return img


def draw_map(ax: Axes, grid: OccupancyGrid, *, faded: bool = False) -> None:
    """Draw ``grid`` in world metres (origin and yaw honoured) and fit the axes to it."""
    width_m, height_m = grid.size_m
    x0, y0, yaw = grid.origin
    image = ax.imshow(
        map_image(grid, faded=faded),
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
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def map_figure(
    grid: OccupancyGrid, width: float = 9.0, *, faded: bool = False, extra_height: float = 0.0
) -> tuple[Figure, Axes]:
    """A figure sized to the map's aspect (plus ``extra_height`` inches, e.g. for a legend
    below), with the map drawn (``faded``: see :func:`map_image`)."""
    width_m, height_m = grid.size_m
    aspect = height_m / width_m
    fig = new_figure(width, max(3.0, min(width * aspect, 14.0)) + 0.8 + extra_height)
    ax = fig.add_subplot()
    draw_map(ax, grid, faded=faded)
    return fig, ax
