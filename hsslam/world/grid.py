"""The occupancy grid: the world the robot lives in.

Cells are FREE, OCCUPIED or UNKNOWN (an ``int8`` array). Row 0 of the array is the *bottom*
row of the world (lowest y), so that ``cells[row, col]`` is at world
``origin + resolution * (col + 0.5, row + 0.5)`` with no flip; the ROS map loader flips the
image (whose row 0 is the top) on the way in and out.

Frames: the *world* frame is the map frame of the ROS map_server (metres); ``origin`` is the
world pose (x, y, yaw) of the lower-left corner of cell (0, 0). A non-zero yaw is kept for
round trips but the world <-> cell transforms honour it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hsslam.errors import MapError

FREE: int = 0
OCCUPIED: int = 100
UNKNOWN: int = -1

#: Cell sizes a grid may have, metres per cell, [0.1 mm, 10 km]: a finer cell resolves
#: nothing a robot's sensor does, a coarser one holds no street; outside, the GVG's lengths
#: and angles overflow or vanish (1e300 m cells make every edge angle 0).
MIN_RESOLUTION, MAX_RESOLUTION = 1e-4, 1e4
#: Largest ``|x|``, ``|y|`` of a grid's origin, metres (10^9 m, a thousand Earth radii):
#: beyond it a float64 coordinate no longer resolves a cell (at 1e308 every cell is at the
#: same place).
MAX_ORIGIN_M = 1e9
#: Largest ``|yaw|`` of a grid's origin, radians (a yaw is meaningful modulo 2 pi; 1e300 has
#: no digit left below it).
MAX_ORIGIN_YAW = 1e3


def check_resolution(value: float, where: str) -> float:
    """``value`` as a cell size in metres, or :class:`MapError` ``WHERE: field 'resolution':
    VALUE: why`` outside [:data:`MIN_RESOLUTION`, :data:`MAX_RESOLUTION`]."""
    if not (np.isfinite(value) and MIN_RESOLUTION <= value <= MAX_RESOLUTION):
        raise MapError(
            f"{where}: field 'resolution': {value!r}: must be in "
            f"[{MIN_RESOLUTION:g}, {MAX_RESOLUTION:g}] metres per cell"
        )
    return float(value)


def check_origin(origin: tuple[float, ...], where: str) -> tuple[float, float, float]:
    """``origin`` as ``(x, y, yaw)``, or :class:`MapError` when it is not 3 finite numbers
    within :data:`MAX_ORIGIN_M` metres and :data:`MAX_ORIGIN_YAW` radians."""
    values = tuple(float(v) for v in origin)
    if len(values) != 3 or not all(np.isfinite(values)):
        raise MapError(f"{where}: field 'origin': {origin!r:.60}: must be 3 finite numbers")
    x, y, yaw = values
    if max(abs(x), abs(y)) > MAX_ORIGIN_M or abs(yaw) > MAX_ORIGIN_YAW:
        raise MapError(
            f"{where}: field 'origin': [{x:g}, {y:g}, {yaw:g}]: x and y must be within "
            f"{MAX_ORIGIN_M:g} m and yaw within {MAX_ORIGIN_YAW:g} rad"
        )
    return x, y, yaw


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2-D occupancy grid.

    Parameters
    ----------
    cells
        ``(rows, cols)`` ``int8`` array of FREE (0), OCCUPIED (100) or UNKNOWN (-1); row 0 is
        the lowest y.
    resolution
        Cell edge length in metres per cell, in [:data:`MIN_RESOLUTION`,
        :data:`MAX_RESOLUTION`].
    origin
        World pose ``(x, y, yaw)`` of the lower-left corner of cell (0, 0), metres and radians
        (``|x|``, ``|y|`` at most :data:`MAX_ORIGIN_M`, ``|yaw|`` at most
        :data:`MAX_ORIGIN_YAW`).
    """

    cells: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _free: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        cells = np.asarray(self.cells)
        if cells.ndim != 2 or cells.size == 0:
            raise MapError(
                f"grid: field 'cells' must be a non-empty 2-D array, got shape {cells.shape}"
            )
        values = np.unique(cells)
        bad = values[~np.isin(values, (FREE, OCCUPIED, UNKNOWN))]
        if bad.size:
            raise MapError(f"grid: field 'cells' holds value {int(bad[0])}; allowed 0, 100, -1")
        check_resolution(self.resolution, "grid")
        origin = check_origin(self.origin, "grid")
        cells = cells.astype(np.int8, copy=True)
        cells.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "_free", cells == FREE)

    # --- shape and masks -------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.cells.shape  # type: ignore[return-value]

    @property
    def free(self) -> np.ndarray:
        """Boolean mask of free cells (unknown cells are never free)."""
        return self._free

    @property
    def occupied(self) -> np.ndarray:
        """Boolean mask of occupied cells."""
        return self.cells == OCCUPIED

    @property
    def unknown(self) -> np.ndarray:
        """Boolean mask of unknown cells."""
        return self.cells == UNKNOWN

    @property
    def size_m(self) -> tuple[float, float]:
        """World extent ``(width, height)`` in metres."""
        rows, cols = self.shape
        return cols * self.resolution, rows * self.resolution

    # --- transforms ------------------------------------------------------------------------
    def _rotation(self) -> tuple[float, float]:
        yaw = self.origin[2]
        return float(np.cos(yaw)), float(np.sin(yaw))

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """World points ``(..., 2)`` in metres to fractional cell coordinates ``(..., 2)`` as
        ``(row, col)``; the centre of cell (r, c) maps to ``(r + 0.5, c + 0.5)``."""
        xy = np.asarray(xy, dtype=float)
        c, s = self._rotation()
        dx = xy[..., 0] - self.origin[0]
        dy = xy[..., 1] - self.origin[1]
        u = (c * dx + s * dy) / self.resolution
        v = (-s * dx + c * dy) / self.resolution
        return np.stack([v, u], axis=-1)

    def world_to_index(self, xy: np.ndarray) -> np.ndarray:
        """World points ``(..., 2)`` to integer cell indices ``(..., 2)`` as ``(row, col)``
        (may lie outside the grid; see :meth:`inside`)."""
        return np.floor(self.world_to_cell(xy)).astype(np.int64)

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        """Fractional cell coordinates ``(..., 2)`` as ``(row, col)`` to world metres
        ``(..., 2)``; integer indices give the cell's lower-left corner, add 0.5 for centres."""
        rc = np.asarray(rc, dtype=float)
        c, s = self._rotation()
        u = rc[..., 1] * self.resolution
        v = rc[..., 0] * self.resolution
        return np.stack([self.origin[0] + c * u - s * v, self.origin[1] + s * u + c * v], axis=-1)

    def index_to_world(self, rc: np.ndarray) -> np.ndarray:
        """Integer cell indices ``(..., 2)`` as ``(row, col)`` to world cell centres (metres)."""
        return self.cell_to_world(np.asarray(rc, dtype=float) + 0.5)

    def inside(self, rc: np.ndarray) -> np.ndarray:
        """Whether integer indices ``(..., 2)`` lie inside the grid."""
        rc = np.asarray(rc)
        rows, cols = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < rows) & (rc[..., 1] >= 0) & (rc[..., 1] < cols)

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """Whether world points ``(..., 2)`` fall in free cells (outside the grid: not free)."""
        rc = self.world_to_index(xy)
        flat = rc.reshape(-1, 2)
        ok = self.inside(flat)
        out = np.zeros(len(flat), dtype=bool)
        out[ok] = self._free[flat[ok, 0], flat[ok, 1]]
        return out.reshape(rc.shape[:-1])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, OccupancyGrid):
            return NotImplemented
        return (
            self.shape == other.shape
            and bool(np.array_equal(self.cells, other.cells))
            and np.isclose(self.resolution, other.resolution, rtol=1e-9, atol=0)
            and np.allclose(self.origin, other.origin, rtol=0, atol=1e-9)
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_free_mask(
        cls,
        free: np.ndarray,
        resolution: float,
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> OccupancyGrid:
        """A grid whose ``free`` cells are FREE and all others OCCUPIED (row 0 = lowest y)."""
        free = np.asarray(free, dtype=bool)
        return cls(np.where(free, FREE, OCCUPIED).astype(np.int8), resolution, origin)
