"""Records of the data-association stage: node signatures, alignments, candidates, decisions.

Frames: a map node's frame has its origin at the node and its x axis along the robot's
heading at the node's first visit (when the node was created). Angles are radians,
counter-clockwise positive, wrapped to ``[-pi, pi)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hsslam.errors import AssociationError
from hsslam.robot.records import Observation, Scan

TWO_PI = 2.0 * math.pi


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles (radians) to ``[-pi, pi)``."""
    return (np.asarray(angle) + math.pi) % TWO_PI - math.pi


def check_angles(angles: object, field_name: str) -> np.ndarray:
    """Return ``angles`` as a read-only float array, or raise if they are not finite, in
    ``[-pi, pi)`` and sorted counter-clockwise (strictly increasing)."""
    arr = np.array(angles, dtype=float).reshape(-1)
    if not np.all(np.isfinite(arr)):
        raise AssociationError(f"{field_name}: angles must be finite, got {arr.tolist()}")
    if arr.size and (arr.min() < -math.pi or arr.max() >= math.pi):
        raise AssociationError(f"{field_name}: angles must be in [-pi, pi), got {arr.tolist()}")
    if np.any(np.diff(arr) <= 0.0):
        raise AssociationError(
            f"{field_name}: angles must be sorted counter-clockwise, got {arr.tolist()}"
        )
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class NodeSignature:
    """What a map node keeps for recognising it later, all in the node frame.

    Attributes
    ----------
    slot_angles
        ``(degree,)`` edge directions in the node frame (radians), counter-clockwise sorted
        in ``[-pi, pi)``; slot ``k`` is ``slot_angles[k]``.
    node_type
        ``"meet"`` or ``"boundary"``.
    scan
        The scan of the creating visit, taken with heading 0 in the node frame.
    """

    slot_angles: np.ndarray
    node_type: str
    scan: Scan

    def __post_init__(self) -> None:
        object.__setattr__(self, "slot_angles", check_angles(self.slot_angles, "slot_angles"))

    @property
    def degree(self) -> int:
        """Number of slots."""
        return int(self.slot_angles.size)

    @classmethod
    def from_observation(cls, obs: Observation) -> NodeSignature:
        """The signature of a node created by ``obs``: the robot's heading then is the node
        frame's x axis, so the observed angles are the slot angles."""
        return cls(slot_angles=obs.edge_angles, node_type=obs.node_type, scan=obs.scan)


#: ``Alignment.slot_of`` of an observed edge that the candidate has no slot for.
NO_SLOT = -1


@dataclass(frozen=True)
class Alignment:
    """An observation aligned with a candidate node's slots.

    Attributes
    ----------
    heading
        Robot heading in the candidate's node frame (radians, ``[-pi, pi)``).
    slot_of
        ``slot_of[m]`` is the candidate slot of the observation's edge ``m`` (a cyclic shift);
        :data:`NO_SLOT` for an edge the candidate has no slot for (a misread branch, see
        :func:`~hsslam.associate.deterministic.misread_alignments`).
    residual
        Largest absolute angle residual after fitting ``heading`` (radians).
    unseen
        The candidate's slots that no edge of the observation stands for (a branch not seen;
        empty unless misread).
    """

    heading: float
    slot_of: tuple[int, ...]
    residual: float
    unseen: tuple[int, ...] = ()

    @property
    def misread(self) -> int:
        """How many branches this alignment takes as misread: edges without a slot plus
        slots without an edge (0 for an exact one)."""
        return self.slot_of.count(NO_SLOT) + len(self.unseen)

    def entry_slot(self, arrival_index: int) -> int:
        """The candidate slot the robot entered through."""
        return self.slot_of[arrival_index]


@dataclass(frozen=True, eq=False)
class Candidate:
    """An open map node offered to MLDA.

    Attributes
    ----------
    node
        Map node id (the backend's key).
    signature
        The node's stored signature.
    entry_slots
        The node's unexplored slots (the arrival must come through one), or ``None`` for
        no restriction.
    """

    node: int
    signature: NodeSignature
    entry_slots: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Hypothesis:
    """One association hypothesis that passed a layer: a node under an alignment.

    ``p_odometry`` is the odometry test's chi-square p-value, ``d2`` its squared Mahalanobis
    distance, ``log_likelihood`` the log density of the odometry innovation (NaN when the test
    does not give it); ``p_scan`` the scan test's p-value (NaN when the scan test was not run).
    """

    node: int
    alignment: Alignment
    d2: float
    p_odometry: float
    p_scan: float = math.nan
    log_likelihood: float = math.nan


@dataclass(frozen=True)
class Decision:
    """Outcome of MLDA for one arrival.

    Attributes
    ----------
    kind
        ``"new"`` (no hypothesis passed), ``"match"`` (exactly one), ``"ambiguous"`` (more).
    match
        ``(node, alignment)`` for a match, else ``None``.
    passing
        Every hypothesis that passed all layers, best first (smallest ``d2``).
    counts
        Hypotheses left after each layer: ``candidates`` (candidate nodes offered),
        ``deterministic``, ``odometry``, ``scan``, ``place`` (node-alignment pairs; two
        headings of one node are two hypotheses). ``nodes`` is the number of distinct nodes
        in ``passing``.
    far_scan
        Whether each scan test against a certainly different place passed (see
        :mod:`hsslam.associate.novelty`).
    scanned
        Every hypothesis that passed the scan layer, before the new-place test, best first:
        the interpretations a multi-hypothesis SLAM keeps alive.
    tested
        Every hypothesis the odometry layer tested, in test order, with its ``d2`` and
        p-value (for analysis: how the gate separates the true candidate).
    scan_missed
        The hypotheses that passed the odometry layer and failed the scan test.
    far_alike
        The certainly different places whose scan test passed (those of ``far_scan`` that
        are ``True``), with their alignments: where the world repeats, their neighbours are
        asked whether they look like the arrival's (:mod:`hsslam.associate.novelty`,
        ``RepeatModel``).
    """

    kind: Literal["new", "match", "ambiguous"]
    match: tuple[int, Alignment] | None
    passing: tuple[Hypothesis, ...] = ()
    counts: dict[str, int] = field(default_factory=dict)
    far_scan: tuple[bool, ...] = ()
    scanned: tuple[Hypothesis, ...] = ()
    tested: tuple[Hypothesis, ...] = ()
    scan_missed: tuple[Hypothesis, ...] = ()
    far_alike: tuple[Hypothesis, ...] = ()
