"""Odometry calibration: the PC-method (path comparison of edges driven out and back) and the
UMBmark bidirectional square test as the classical baseline."""

from hsslam.calibrate.pc_method import PCResult, pc_method, recalibrate
from hsslam.calibrate.roundtrip import RoundTrip
from hsslam.calibrate.umbmark import (
    UMBmarkResult,
    simulate_umbmark_runs,
    umbmark,
    umbmark_estimate,
)

__all__ = [
    "PCResult",
    "RoundTrip",
    "UMBmarkResult",
    "pc_method",
    "recalibrate",
    "simulate_umbmark_runs",
    "umbmark",
    "umbmark_estimate",
]
