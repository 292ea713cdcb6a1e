"""When to re-calibrate the odometry with the PC-method, and with what.

A come-back along the edge just driven (the robot leaves through the observation index it
arrived by) completes a round trip, the forward and backward paths of one physical curve.
This is a fact about the robot's moves, the same in every map hypothesis. The paper
re-calibrates on each new longest round trip; those come rarely after the start, so the
estimate is also refreshed whenever the number of round trips doubles (at the minimum, twice
it, four times, ...): O(log n) re-calibrations in all.
"""

from __future__ import annotations

import numpy as np

from hsslam.calibrate import RoundTrip, pc_method
from hsslam.config import SLAMConfig
from hsslam.odometry import OdometryModel
from hsslam.robot.kinematics import SystematicError
from hsslam.robot.records import Traversal
from hsslam.slam.records import Calibration


def _power_of_two(n: int) -> bool:
    return n > 0 and n & (n - 1) == 0


class CalibrationSchedule:
    """Collects round trips and says when the PC-method should run again."""

    def __init__(self, config: SLAMConfig) -> None:
        self.enabled = config.calibration.enabled
        self.min_round_trips = config.calibration.min_round_trips
        self.noise_round_trips = config.calibration.noise_round_trips
        self.round_trips: list[RoundTrip] = []
        self.longest = 0.0
        self.calibrations: list[Calibration] = []
        self._previous: Traversal | None = None

    def observe(self, t: Traversal) -> bool:
        """Take the next traversal; ``True`` when a re-calibration is due now."""
        prev, self._previous = self._previous, t
        if prev is None or t.slot != prev.arrival.arrival_index:
            return False
        self.round_trips.append(
            RoundTrip(forward=np.asarray(prev.encoders), backward=np.asarray(t.encoders))
        )
        length = prev.length + t.length
        longest = length > self.longest
        self.longest = max(self.longest, length)
        count = len(self.round_trips)
        if not self.enabled or count < self.min_round_trips:
            return False
        doubling = count % self.min_round_trips == 0 and _power_of_two(
            count // self.min_round_trips
        )
        return longest or doubling

    def recalibrate(self, odometry: OdometryModel, step: int) -> OdometryModel:
        """The PC-method's estimate from every round trip so far, as a new odometry model
        (the random-error coefficients only once ``noise_round_trips`` are in)."""
        result = pc_method(self.round_trips, odometry.wheelbase)
        noise_ok = len(self.round_trips) >= self.noise_round_trips
        model = odometry.with_calibration(
            SystematicError(result.E_d, result.E_b),
            k_r=result.k_r if noise_ok else None,
            k_l=result.k_l if noise_ok else None,
        )
        self.calibrations.append(
            Calibration(step, len(self.round_trips), result.E_d, result.E_b, model.k_r, model.k_l)
        )
        return model


__all__ = ["CalibrationSchedule"]
