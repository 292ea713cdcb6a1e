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


__all__ = ["Calibration", "FactorEntry", "SLAMError", "Visit"]
