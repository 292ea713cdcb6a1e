"""The SLAM's own account of a run, as one frozen value (no ground truth in it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsslam.odometry import OdometryModel
from hsslam.records import Arrival
from hsslam.slam.injection import InjectionStats
from hsslam.slam.records import Calibration, CalibrationDrop
from hsslam.slam.robust import RobustStats
from hsslam.slam.tracker import HypothesisStats


@dataclass(frozen=True)
class NewPlaceStats:
    """Scan tests against certainly different places, their passes, the look-alike rate
    ``f`` learned from them, and the hypotheses the new-place test removed; and the repeat
    rate's chain tests (:class:`~hsslam.associate.novelty.RepeatModel`), their passes and
    the rate ``rho``."""

    far_scan_tests: int
    far_scan_passes: int
    look_alike: float
    rejections: int
    repeat_tests: int = 0
    repeat_passes: int = 0
    repeat_rate: float = 0.0


@dataclass(frozen=True)
class SLAMReport:
    """What the SLAM decided and measured, from the committed (best) hypothesis.

    ``arrivals`` is one record per traversal; ``open_after_new`` the open map nodes right
    after each new node; ``visits`` the map node and heading of every arrival (the start
    first); ``estimates`` map node -> ``(x, y, theta)``; ``map_edges`` the topological map's
    edges."""

    arrivals: tuple[Arrival, ...]
    open_after_new: tuple[int, ...]
    step_times_s: tuple[float, ...]
    odometric_travel_m: float
    mapped_nodes: int
    open_nodes: int
    map_edges: tuple[tuple[int, int], ...]
    estimates: dict[int, np.ndarray]
    rejected_closures: int
    new_place: NewPlaceStats
    calibrations: tuple[Calibration, ...]
    calibration_drops: tuple[CalibrationDrop, ...]
    odometry: OdometryModel
    hypotheses: HypothesisStats
    #: The robust associator's account (``association.associator: robust``), else None.
    robust: RobustStats | None = None
    #: The injected false closures' account (``injection.false_closures``), else None.
    injection: InjectionStats | None = None

    @property
    def max_open_nodes(self) -> int:
        """The most open nodes right after a new node (the paper's Fig. 11)."""
        return max(self.open_after_new, default=self.open_nodes)


__all__ = ["NewPlaceStats", "SLAMReport"]
