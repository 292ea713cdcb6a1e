"""When to re-calibrate the odometry with the PC-method, and with what.

A come-back along the edge just driven (the robot leaves through the observation index it
arrived by) completes a round trip, the forward and backward paths of one physical curve.
This is a fact about the robot's moves, the same in every map hypothesis. The paper
re-calibrates on each new longest round trip; those come rarely after the start, so the
estimate is also refreshed whenever the number of round trips doubles (at the minimum, twice
it, four times, ...): O(log n) re-calibrations in all.

A calibration never ends a run. A round trip the PC-method cannot use (its come-back does not
read as a turn of about pi, as with a wheelbase far from the nominal one; drives of different
lengths; an outlier closure) is dropped when it is seen or when the fit names it, and the run
goes on; a fit that fails as a whole (no positive wheel factors, an estimate that is not a
physical robot) keeps the odometry model in use. Each drop and failure is kept as a
:class:`~hsslam.slam.records.CalibrationDrop` (the report's ``calibration_drops``, counted in
``summary.json`` under ``calibration``) and logged at INFO on the ``hsslam.calibration``
logger.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from hsslam.calibrate import RoundTrip, pc_method
from hsslam.calibrate.roundtrip import split_round_trip
from hsslam.config import SLAMConfig
from hsslam.errors import CalibrationError, RobotError, RoundTripError
from hsslam.odometry import OdometryModel
from hsslam.robot.kinematics import SystematicError
from hsslam.robot.records import Traversal
from hsslam.slam.records import Calibration, CalibrationDrop

_log = logging.getLogger("hsslam.calibration")


def _power_of_two(n: int) -> bool:
    return n > 0 and n & (n - 1) == 0


class CalibrationSchedule:
    """Collects usable round trips and says when the PC-method should run again.

    ``wheelbase`` is the nominal wheelbase (metres) the encoders are read with; it is what
    decides whether a come-back reads as a reversal.
    """

    def __init__(self, config: SLAMConfig, wheelbase: float) -> None:
        self.enabled = config.calibration.enabled
        self.min_round_trips = config.calibration.min_round_trips
        self.noise_round_trips = config.calibration.noise_round_trips
        self.wheelbase = float(wheelbase)
        #: A robot that stops off the meet points (``association.stop_sigma``): the
        #: round trips' ends are trimmed by three sigma of a stop's radial offset
        #: (:mod:`hsslam.calibrate.roundtrip`); 0 for one that stops on them.
        self.end_margin = 3.0 * math.sqrt(2.0) * config.association.stop_sigma
        self.round_trips: list[RoundTrip] = []
        self._steps: list[int] = []
        self.longest = 0.0
        self.calibrations: list[Calibration] = []
        self.drops: list[CalibrationDrop] = []
        self._previous: Traversal | None = None

    def observe(self, t: Traversal) -> bool:
        """Take the next traversal; ``True`` when a re-calibration is due now."""
        prev, self._previous = self._previous, t
        if prev is None or t.slot != prev.arrival.arrival_index:
            return False
        trip = RoundTrip(forward=np.asarray(prev.encoders), backward=np.asarray(t.encoders))
        try:
            split_round_trip(
                trip, len(self.round_trips), self.wheelbase, end_margin=self.end_margin
            )
        except RoundTripError as exc:
            self._drop(t.step, exc.reason, str(exc))
            return False
        self.round_trips.append(trip)
        self._steps.append(t.step)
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

    def recalibrate(self, odometry: OdometryModel, step: int) -> OdometryModel | None:
        """The PC-method's estimate from every usable round trip so far, as a new odometry
        model (the random-error coefficients only once ``noise_round_trips`` are in), or
        ``None`` when no estimate can be made now (the model in use stays)."""
        result = self._fit(odometry.wheelbase, step)
        if result is None:
            return None
        noise_ok = len(self.round_trips) >= self.noise_round_trips
        try:
            model = odometry.with_calibration(
                SystematicError(result.E_d, result.E_b),
                k_r=result.k_r if noise_ok else None,
                k_l=result.k_l if noise_ok else None,
            )
        except RobotError as exc:
            self._drop(step, "estimate", f"calibration at step {step}: {exc}")
            return None
        if not all(math.isfinite(v) and v >= 0 for v in (model.k_r, model.k_l)):
            self._drop(step, "estimate", f"calibration at step {step}: k is not finite")
            return None
        self.calibrations.append(
            Calibration(step, len(self.round_trips), result.E_d, result.E_b, model.k_r, model.k_l)
        )
        return model

    def _fit(self, wheelbase: float, step: int):
        """``pc_method`` on the usable round trips, dropping each one the fit names as an
        outlier; ``None`` when the fit fails as a whole or too few round trips are left."""
        while len(self.round_trips) >= self.min_round_trips:
            try:
                return pc_method(
                    self.round_trips, wheelbase, min_round_trips=1, end_margin=self.end_margin
                )
            except RoundTripError as exc:
                self._drop(self._steps[exc.index], exc.reason, str(exc))
                del self.round_trips[exc.index], self._steps[exc.index]
            except CalibrationError as exc:
                self._drop(step, "fit", f"calibration at step {step}: {exc}")
                return None
        return None

    def _drop(self, step: int, reason: str, message: str) -> None:
        self.drops.append(CalibrationDrop(step, reason, message))
        _log.info("dropped (%s) at step %d: %s", reason, step, message)


__all__ = ["CalibrationSchedule"]
