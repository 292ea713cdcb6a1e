"""The records the simulator produces and the SLAM consumes (live or from a run log).

Frames: the *departure frame* of a traversal is the robot's pose at the node where the
traversal starts, before it turns onto the chosen edge. ``Traversal.odometry`` is the pose of
the robot at arrival expressed in that frame. Angles in an observation are relative to the
robot's heading at that moment, counter-clockwise positive, in ``[-pi, pi)``.

Everything under ``truth`` is ground truth for evaluation; the SLAM never reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Scan:
    """A range scan in the robot frame: ``ranges[i]`` (metres; ``inf`` for no return within
    ``max_range``) along the beam at ``angle_min + i * angle_increment`` (radians)."""

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    max_range: float


@dataclass(frozen=True, eq=False)
class Observation:
    """What the robot senses at a node.

    Attributes
    ----------
    degree
        Number of edges seen leaving the node.
    node_type
        ``"meet"`` or ``"boundary"``.
    edge_angles
        ``(degree,)`` directions of the node's edges relative to the robot heading (radians,
        noisy), sorted counter-clockwise in ``[-pi, pi)``.
    arrival_index
        Index into ``edge_angles`` of the edge the robot arrived through (``None`` at the start).
    scan
        The range scan taken at the node.
    """

    degree: int
    node_type: str
    edge_angles: np.ndarray
    arrival_index: int | None
    scan: Scan


@dataclass(frozen=True, eq=False)
class TraversalTruth:
    """Ground truth of one traversal (for ``eval`` only).

    ``from_node``/``to_node`` are GVG node ids, ``from_slot``/``to_slot`` their GVG slot
    indices, ``delta`` the true arrival pose in the departure frame ``(dx, dy, dtheta)``,
    ``start_pose``/``end_pose`` the true world poses, ``wheels`` the actual wheel distances
    ``(N, 2)`` (right, left)."""

    from_node: int
    to_node: int
    from_slot: int
    to_slot: int
    delta: np.ndarray
    start_pose: np.ndarray
    end_pose: np.ndarray
    wheels: np.ndarray


@dataclass(frozen=True, eq=False)
class Traversal:
    """One drive from a node, through the edge at ``slot`` (an index into the departure
    observation's ``edge_angles``), to the next node.

    Attributes
    ----------
    step
        Sequence number in the run (0, 1, ...).
    slot
        The departure observation's edge index that was taken.
    odometry
        ``(dx, dy, dtheta)`` of the arrival pose in the departure frame from the encoders
        integrated with the robot's *nominal* parameters (metres, radians).
    covariance
        ``(3, 3)`` covariance of ``odometry`` in the departure frame, additive
        ``(x, y, theta)`` coordinates: first-order propagation plus the second-order
        along-track term (see :mod:`hsslam.robot.covariance`).
    encoders
        ``(N, 2)`` raw per-step encoder distances (right, left) in nominal-parameter metres,
        turns included; calibration re-integrates these.
    length
        Odometric distance travelled by the robot's centre (metres, from the encoders).
    arrival
        The observation at the arrival node.
    truth
        Ground truth; never read by the SLAM (``None`` for a log without it, e.g. from a
        real robot).
    """

    step: int
    slot: int
    odometry: np.ndarray
    covariance: np.ndarray
    encoders: np.ndarray
    length: float
    arrival: Observation
    truth: TraversalTruth | None
