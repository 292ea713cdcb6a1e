"""Small immutable records of the SLAM: where the robot is, a factor and what re-integrating it
needs, one re-calibration, and the counts a map hypothesis keeps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsslam.errors import SLAMError


@dataclass(frozen=True)
class Visit:
    """Where the robot is in one map hypothesis: the map node, the robot's heading in the
    node's frame (radians) and its variance (rad^2), and ``slot_of[m]``, the node slot of the
    current observation's edge ``m``."""

    node: int
    heading: float
    slot_of: tuple[int, ...]
    heading_var: float = 0.0


@dataclass(frozen=True)
class FactorEntry:
    """A traversal factor of the pose graph (its ``handle``) between map nodes ``i`` and
    ``j``, with what re-integrating it from the raw encoders needs: the encoder increments,
    the robot's heading at both ends in the node frames and their variances."""

    handle: int
    i: int
    j: int
    encoders: np.ndarray
    depart_heading: float
    arrive_heading: float
    depart_var: float
    arrive_var: float


@dataclass(frozen=True)
class Calibration:
    """One PC-method re-calibration: when, from how many round trips, and the estimate."""

    step: int
    round_trips: int
    E_d: float
    E_b: float
    k_r: float
    k_l: float


@dataclass(frozen=True)
class CalibrationDrop:
    """A round trip the PC-method could not use, or a re-calibration that failed: at which
    traversal ``step``, why in short (``reason``: ``"data"``, ``"reversal"``, ``"length"``
    or ``"outlier"`` for a dropped round trip; ``"fit"`` or ``"estimate"`` for a failed
    re-calibration) and the error's message."""

    step: int
    reason: str
    message: str

    #: Reasons that drop a round trip (the others fail one re-calibration).
    ROUND_TRIP_REASONS = ("data", "reversal", "length", "outlier")

    @property
    def round_trip(self) -> bool:
        """Whether a round trip was dropped (rather than a re-calibration failing)."""
        return self.reason in self.ROUND_TRIP_REASONS


def traversal_length(t) -> float:
    """A traversal's odometric length (metres), from its encoder increments."""
    return float(np.abs(t.encoders.sum(axis=1)).sum() / 2.0)


__all__ = [
    "Calibration",
    "CalibrationDrop",
    "FactorEntry",
    "SLAMError",
    "Visit",
    "traversal_length",
]
