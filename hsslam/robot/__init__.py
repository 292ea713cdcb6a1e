"""The robot: differential-drive kinematics, odometry error, range sensor, perception faults,
GVG simulator."""

from hsslam.robot.covariance import (
    mahalanobis2,
    odometry_covariance,
    pose_error,
    second_order_terms,
)
from hsslam.robot.faults import PerceptionFaults
from hsslam.robot.kinematics import (
    NO_ERROR,
    SystematicError,
    encoder_readings,
    integrate,
    propagate,
    wheels_along_polyline,
    wrap_angle,
)
from hsslam.robot.params import RobotParams, calibrate_k
from hsslam.robot.records import Observation, Phantom, Scan, Traversal, TraversalTruth
from hsslam.robot.sensor import RayCaster, cast_rays, observe_edges, take_scan
from hsslam.robot.simulator import Simulator, odometry_path, relative_pose

__all__ = [
    "NO_ERROR",
    "Observation",
    "PerceptionFaults",
    "Phantom",
    "RayCaster",
    "RobotParams",
    "Scan",
    "Simulator",
    "SystematicError",
    "Traversal",
    "TraversalTruth",
    "calibrate_k",
    "cast_rays",
    "encoder_readings",
    "integrate",
    "mahalanobis2",
    "observe_edges",
    "odometry_covariance",
    "odometry_path",
    "pose_error",
    "propagate",
    "relative_pose",
    "second_order_terms",
    "take_scan",
    "wheels_along_polyline",
    "wrap_angle",
]
