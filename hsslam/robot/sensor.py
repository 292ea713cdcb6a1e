"""What the robot senses at a node: a range scan by ray casting, and the edge directions.

Ray casting is exact on the grid and vectorised over all beams: a beam's first blocking cell
is entered at one of its crossings of the grid's column or row lines, and those crossings are
arithmetic sequences in the beam's distance ``t``. All crossings up to ``max_range`` of all
beams (about ``1.3 max_range / resolution`` per beam) are evaluated in one numpy pass; a cell
blocks when it is occupied, unknown or outside the grid. The range is the distance to the
boundary of the first blocking cell (so walls on cell edges read exactly), ``0`` when the
robot's own cell blocks and ``inf`` when nothing blocks within ``max_range``.
"""

from __future__ import annotations

import numpy as np

from hsslam.robot.kinematics import wrap_angle
from hsslam.robot.records import Scan
from hsslam.world.grid import OccupancyGrid


class RayCaster:
    """Ray casting on one grid; keeps the blocking mask padded by one blocked cell, so that
    every crossing index can be clipped into the padded array instead of bounds-checked
    (outside the grid blocks, and a beam that left the grid stays outside)."""

    def __init__(self, grid: OccupancyGrid) -> None:
        self.grid = grid
        self.blocked = np.pad(~grid.free, 1, constant_values=True)

    def cast(self, xy: np.ndarray, angles: np.ndarray, max_range: float) -> np.ndarray:
        """Noise-free ranges (metres) from world point ``xy`` along world directions
        ``angles`` (radians); ``inf`` where no blocking cell lies within ``max_range``."""
        grid = self.grid
        angles = np.asarray(angles, dtype=float)
        res = grid.resolution
        rows, cols = grid.shape
        r0, c0 = grid.world_to_cell(np.asarray(xy, dtype=float))
        fr, fc = np.floor(r0), np.floor(c0)
        if self.blocked[int(np.clip(fr, -1, rows)) + 1, int(np.clip(fc, -1, cols)) + 1]:
            return np.zeros(len(angles))
        local = angles - grid.origin[2]
        dr, dc = (np.sin(local) / res)[:, None], (np.cos(local) / res)[:, None]  # cells/metre
        i = np.arange(int(np.ceil(max_range / res)) + 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            # Column lines crossed, the next one ahead first, and the cell entered at each.
            col_line = np.where(dc > 0, fc + 1 + i, fc - i)
            t_col = (col_line - c0) / dc
            col_cell = np.where(dc > 0, col_line, col_line - 1)
            row_at_col = np.floor(r0 + t_col * dr)
            row_line = np.where(dr > 0, fr + 1 + i, fr - i)
            t_row = (row_line - r0) / dr
            row_cell = np.where(dr > 0, row_line, row_line - 1)
            col_at_row = np.floor(c0 + t_row * dc)
        t = np.concatenate([t_col, t_row], axis=1)
        valid = (t >= 0) & (t <= max_range)  # metres; False for NaN and inf
        rr = np.concatenate([row_at_col, row_cell], axis=1)
        cc = np.concatenate([col_cell, col_at_row], axis=1)
        rr = np.clip(np.where(valid, rr, -1), -1, rows).astype(np.intp) + 1
        cc = np.clip(np.where(valid, cc, -1), -1, cols).astype(np.intp) + 1
        hit = self.blocked[rr, cc] & valid
        ranges = np.where(hit, t, np.inf).min(axis=1)
        return np.where(ranges <= max_range, ranges, np.inf)


def cast_rays(
    grid: OccupancyGrid, xy: np.ndarray, angles: np.ndarray, max_range: float
) -> np.ndarray:
    """Noise-free ranges (metres) from world point ``xy`` along world directions ``angles``
    (radians); ``inf`` where no blocking cell lies within ``max_range``. Builds a
    :class:`RayCaster` each call; keep one for repeated scans of a grid."""
    return RayCaster(grid).cast(xy, angles, max_range)


def take_scan(
    caster: RayCaster,
    pose: np.ndarray,
    n_beams: int,
    max_range: float,
    range_sigma: float,
    rng: np.random.Generator,
) -> Scan:
    """A scan (ray casting with ``caster``) in the robot frame at world ``pose`` ``(x, y, theta)``: ``n_beams`` beams over
    2 pi from ``-pi``, Gaussian range noise ``range_sigma`` (metres) on each return (clipped
    at 0). Draws exactly ``n_beams`` normals from ``rng``, returns or not."""
    increment = 2 * np.pi / n_beams
    rel = -np.pi + increment * np.arange(n_beams)
    ranges = caster.cast(pose[:2], pose[2] + rel, max_range)
    noise = rng.standard_normal(n_beams) * range_sigma
    finite = np.isfinite(ranges)
    ranges[finite] = np.maximum(ranges[finite] + noise[finite], 0.0)
    ranges.setflags(write=False)
    return Scan(ranges, -np.pi, increment, float(max_range))


def observe_edges(
    world_angles: np.ndarray, heading: float, angle_sigma: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Noisy edge directions relative to ``heading`` (radians), sorted counter-clockwise in
    ``[-pi, pi)``, and ``order`` with ``observed[i]`` the direction of world slot ``order[i]``.
    Draws ``len(world_angles)`` normals from ``rng``."""
    world_angles = np.asarray(world_angles, dtype=float)
    noise = rng.standard_normal(len(world_angles)) * angle_sigma
    rel = np.asarray(wrap_angle(world_angles - heading + noise), dtype=float)
    order = np.argsort(rel, kind="stable")
    observed = rel[order]
    observed.setflags(write=False)
    return observed, order
