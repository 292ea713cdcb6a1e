"""Simulated time: the simulator has no clock, so a run's time is the distance driven.

The time of the robot at a node is the distance it has truly driven since the start (metres)
over ``RobotParams.speed_m_s``: the time stamps of ``trajectory.tum`` and
``trajectory_gt.tum`` (:func:`hsslam.pipeline.pose_times`), and the log times of a live
run's ``run.mcap``.
"""

from __future__ import annotations

import math

from hsslam.errors import LogError


class SimClock:
    """Simulated seconds since the start, advanced by each traversal's true length.

    Called with no argument it gives the time in integer nanoseconds (an MCAP log time, as
    :class:`hsslam.logs.RunLogWriter`'s ``clock``).

    Parameters
    ----------
    speed_m_s
        The robot's speed (m/s, > 0).
    """

    def __init__(self, speed_m_s: float) -> None:
        if not (math.isfinite(speed_m_s) and speed_m_s > 0):
            raise LogError(f"clock: speed_m_s must be a positive number, got {speed_m_s}")
        self.speed_m_s = float(speed_m_s)
        self.distance_m = 0.0

    def advance(self, length_m: float) -> None:
        """Add a traversal of ``length_m`` metres (its true length, not the odometry's)."""
        if not (math.isfinite(length_m) and length_m >= 0):
            raise LogError(f"clock: a traversal's length must be >= 0 m, got {length_m}")
        self.distance_m += float(length_m)

    @property
    def seconds(self) -> float:
        """Simulated seconds since the start."""
        return self.distance_m / self.speed_m_s

    def __call__(self) -> int:
        return round(self.seconds * 1e9)
