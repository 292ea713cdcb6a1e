"""Covariance conventions of the association: re-exported from :mod:`hsslam.geometry`.

The conversions between the simulator's additive ``(x, y, theta)`` covariance and gtsam's
tangent-space (local, right-perturbation) one, and the node-to-node measurement built from a
traversal, are pure Pose2 geometry: they live in the bottom-layer :mod:`hsslam.geometry` so
that :mod:`hsslam.odometry` need not import the association. Their docstrings are there, and
so is the table of which layer uses which convention (additive in the robot and its records,
gtsam's local one from :meth:`hsslam.odometry.OdometryModel.relative_pose` on).
"""

from __future__ import annotations

from hsslam.geometry import (
    additive_to_local,
    compose_right,
    local_to_additive,
    node_measurement,
    relative_measurement,
)

__all__ = [
    "additive_to_local",
    "compose_right",
    "local_to_additive",
    "node_measurement",
    "relative_measurement",
]
