"""Tiny worlds with known GVGs, for tests and examples.

Each is an :class:`OccupancyGrid` of corridors (free) in solid rock (occupied) with a one-cell
occupied border, built so that the GVG is known in closed form:

- :func:`plus_world`: two straight corridors crossing at the world origin: one degree-4 meet
  node at (0, 0) with edges at 0, pi/2, pi and -pi/2, and four boundary nodes.
- :func:`t_world`: a horizontal corridor with a branch going up from its middle: one degree-3
  meet node at (0, 0).
- :func:`ring_world`: a square ring corridor around a solid block: the GVG is one cycle.
- :func:`room_world`: one rectangular room.
"""

from __future__ import annotations

import numpy as np

from hsslam.errors import WorldError
from hsslam.world.grid import OccupancyGrid


def _check(width: float, length: float, resolution: float) -> None:
    for name, value in (("width", width), ("length", length), ("resolution", resolution)):
        if not (np.isfinite(value) and value > 0):
            raise WorldError(f"analytic world: '{name}' must be positive, got {value}")
    if width >= length:
        raise WorldError(f"analytic world: 'width' ({width}) must be below 'length' ({length})")


def _centred_grid(half_extent: float, resolution: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Cell-centre coordinates of a square grid centred on the origin, and its origin offset."""
    n = int(np.ceil(2 * half_extent / resolution))
    n += n % 2  # even: the origin lies on a cell corner, so the centre is symmetric
    start = -n * resolution / 2
    centres = start + (np.arange(n) + 0.5) * resolution
    return centres, centres, start


def plus_world(width: float = 4.0, length: float = 30.0, resolution: float = 0.1) -> OccupancyGrid:
    """A plus-shaped junction of two corridors ``width`` m wide, each arm ``length/2`` m long
    from the centre (world origin)."""
    _check(width, length, resolution)
    xs, ys, start = _centred_grid(length / 2 + width, resolution)
    x, y = np.meshgrid(xs, ys)
    half, arm = width / 2, length / 2
    free = ((np.abs(y) < half) & (np.abs(x) < arm)) | ((np.abs(x) < half) & (np.abs(y) < arm))
    return OccupancyGrid.from_free_mask(free, resolution, (start, start, 0.0))


def t_world(width: float = 4.0, length: float = 30.0, resolution: float = 0.1) -> OccupancyGrid:
    """A T junction: a horizontal corridor ``length`` m long and a branch ``length/2`` m up
    from its middle; the meet point is the world origin."""
    _check(width, length, resolution)
    xs, ys, start = _centred_grid(length / 2 + width, resolution)
    x, y = np.meshgrid(xs, ys)
    half, arm = width / 2, length / 2
    free = ((np.abs(y) < half) & (np.abs(x) < arm)) | ((np.abs(x) < half) & (y > -half) & (y < arm))
    return OccupancyGrid.from_free_mask(free, resolution, (start, start, 0.0))


def ring_world(width: float = 4.0, length: float = 30.0, resolution: float = 0.1) -> OccupancyGrid:
    """A square ring corridor ``width`` m wide whose centre line is a square of side ``length``
    centred on the origin."""
    _check(width, length, resolution)
    xs, ys, start = _centred_grid(length / 2 + width, resolution)
    x, y = np.meshgrid(xs, ys)
    half, outer = width / 2, length / 2
    cheb = np.maximum(np.abs(x), np.abs(y))
    free = (cheb < outer + half) & (cheb > outer - half)
    return OccupancyGrid.from_free_mask(free, resolution, (start, start, 0.0))


def room_world(width: float = 8.0, length: float = 12.0, resolution: float = 0.1) -> OccupancyGrid:
    """One rectangular room ``length`` x ``width`` m centred on the origin."""
    _check(width, length, resolution)
    xs, ys, start = _centred_grid(length / 2 + 1.0, resolution)
    x, y = np.meshgrid(xs, ys)
    free = (np.abs(x) < length / 2) & (np.abs(y) < width / 2)
    return OccupancyGrid.from_free_mask(free, resolution, (start, start, 0.0))
