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

#: ``Phantom.kind`` of a spurious degree-2 node on an edge, and of a false branch's dead end.
PHANTOM_KINDS = ("pass", "dead_end")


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


@dataclass(frozen=True)
class Phantom:
    """A place the robot perceived where the GVG has none (ground truth; see
    :mod:`hsslam.robot.faults`).

    Attributes
    ----------
    place
        Its id: negative (-1, -2, ... in order of creation), apart from every GVG node id.
    kind
        ``"pass"``: a spurious degree-2 node on a GVG edge; ``"dead_end"``: the end of a false
        branch the robot drove.
    xy
        Its world position (metres).
    anchor
        ``"pass"``: the GVG edge ``(u, v, key)`` it splits, at ``offset`` metres from ``u``;
        ``"dead_end"``: ``(junction,)``, the place the false branch leaves.
    offset
        Metres from the edge's ``u`` end (a ``"pass"``), or the stub's length.
    """

    place: int
    kind: str
    xy: tuple[float, float]
    anchor: tuple[int, ...]
    offset: float


@dataclass(frozen=True, eq=False)
class TraversalTruth:
    """Ground truth of one traversal (for ``eval`` only).

    ``from_node``/``to_node`` are the places left and reached: GVG node ids, or a phantom's
    negative id (``phantom`` then describes the place reached); ``from_slot``/``to_slot``
    their way indices (a GVG node's slot indices, then the false branches driven from it, in
    order); ``delta`` the true arrival pose in the departure frame ``(dx, dy, dtheta)``,
    ``start_pose``/``end_pose`` the true world poses, ``wheels`` the actual wheel distances
    ``(N, 2)`` (right, left).

    What the perception faults did (all at their defaults without faults, and in logs written
    before they existed): ``passed`` the GVG meet nodes driven through undetected, in order;
    ``stop_offset`` the stop's world offset from the place (metres); ``degree_error`` the
    arrival observation's degree minus the place's (-1 a branch not seen, +1 a false one);
    ``clutter_beams`` how many of its scan's beams hit a moving obstacle."""

    from_node: int
    to_node: int
    from_slot: int
    to_slot: int
    delta: np.ndarray
    start_pose: np.ndarray
    end_pose: np.ndarray
    wheels: np.ndarray
    passed: tuple[int, ...] = ()
    stop_offset: tuple[float, float] = (0.0, 0.0)
    degree_error: int = 0
    clutter_beams: int = 0
    phantom: Phantom | None = None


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
