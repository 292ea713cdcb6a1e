"""Pose2 geometry at the bottom of the import layers: covariance conventions and the
node-to-node measurement.

Conventions. The simulator's traversal covariance ``Sigma`` is that of the arrival pose's
additive coordinates ``(x, y, theta)`` in the departure frame: a sample is ``(x + dx, y + dy,
theta + dtheta)``. gtsam's ``BetweenFactorPose2`` and the backend's gate take covariances in
the tangent space of the pose, right perturbation: a sample is ``z * Expmap(xi)``. To first
order ``z * Expmap(xi)`` moves the position by ``R(theta_z) xi_xy`` and the heading by
``xi_theta``, so ``xi = blockdiag(R(theta_z)^T, 1) d`` and::

    Sigma_local = blockdiag(R^T, 1) Sigma blockdiag(R, 1).

Composing with constant poses (the pipeline's ``depart_rot * odometry * arrive_rot^-1``):
``A * (o * Expmap(eta)) * B = (A o B) * Expmap(Ad_{B^-1} eta)`` exactly, so the left constant
does not change the local covariance and the right one maps it by the adjoint of ``B^-1``.

Which layer uses which. Additive only in the robot and its records; gtsam's local convention
from the SLAM's odometry model on, with one conversion between them:

- ``robot`` (``covariance.odometry_covariance``, the simulator), ``robot.records`` and
  ``logs``: additive, departure frame. ``Traversal.covariance`` is stored and logged so (the
  record format).
- ``calibrate.pc_method.recalibrate``: additive, first order (analysis; the SLAM
  re-integrates through ``OdometryModel``).
- ``odometry.OdometryModel.relative_pose``: **the one conversion**, the robot's additive
  covariance to local (:func:`additive_to_local`); ``lie_covariance`` is local by
  construction.
- the SLAM (``slam.facade``, ``stepper``, ``association``, ``mapping``) and the edge prior
  (``associate.novelty.EdgePrior``): the traversal's ``(odometry, covariance)``, local.
- ``slam.frontend`` -> :func:`node_measurement` and ``associate.odometry.GraphOdometryTest``:
  local in, local out (a factor's ``R``, the gate's ``S``). The frontend still passes the
  covariance through additive coordinates and back (``frontend._through_additive``), a
  rounding-level round trip kept so that results stay bit-identical with the pinned runs.
- ``backend`` (``PoseGraph``, the gate): local (gtsam's ``noiseModel.Gaussian``).
- plots and the covariance notebook: local, shown as additive (:func:`local_to_additive`)
  where compared with a Monte Carlo scatter of ``(x, y, theta)``.

:func:`relative_measurement` is :func:`node_measurement` for a record's additive covariance
(analysis and tests that start from ``Traversal.covariance``).

Everything here is pure math on numpy arrays and ``gtsam.Pose2``; it imports only
:mod:`hsslam.errors`, so the SLAM's odometry model (:mod:`hsslam.odometry`), the association
and the SLAM can share it without importing one another. Bad input raises
:class:`~hsslam.errors.AssociationError`, as it did when this code lived in
:mod:`hsslam.associate.covariance` (which re-exports it).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from hsslam.errors import AssociationError


def _cov3(cov: object, field_name: str) -> np.ndarray:
    arr = np.array(cov, dtype=float)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise AssociationError(f"{field_name}: expected a finite 3x3 covariance, got {arr!r}")
    return arr


def _rot_block(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def additive_to_local(cov: object, theta: float) -> np.ndarray:
    """Convert an additive ``(x, y, theta)`` covariance of a pose with heading ``theta``
    (radians) into gtsam's local (tangent, right-perturbation) convention (m^2, rad^2)."""
    sigma = _cov3(cov, "cov")
    r = _rot_block(theta)
    out = r.T @ sigma @ r
    return 0.5 * (out + out.T)


def local_to_additive(cov: object, theta: float) -> np.ndarray:
    """Inverse of :func:`additive_to_local`."""
    sigma = _cov3(cov, "cov")
    r = _rot_block(theta)
    out = r @ sigma @ r.T
    return 0.5 * (out + out.T)


def compose_right(cov_local: object, right: gtsam.Pose2) -> np.ndarray:
    """Local covariance of ``A * o * right`` given the local covariance of ``o`` (for any
    constant ``A``): ``Ad_{right^-1} Sigma Ad_{right^-1}^T``."""
    sigma = _cov3(cov_local, "cov_local")
    ad = np.asarray(right.inverse().AdjointMap(), dtype=float)
    out = ad @ sigma @ ad.T
    return 0.5 * (out + out.T)


def relative_covariance(pose_i: gtsam.Pose2, pose_j: gtsam.Pose2, joint: object) -> np.ndarray:
    """Local covariance of the relative pose ``x_i^-1 x_j`` from the joint covariance of two
    poses.

    With right perturbations ``x_i Exp(a)`` and ``x_j Exp(b)`` the relative pose
    ``r = x_i^-1 x_j`` moves to ``r Exp(b - Ad_{r^-1} a)`` to first order, so its covariance
    is ``J C J^T`` with ``J = [-Ad_{r^-1}, I]``. What is left out is the uncertainty the two
    poses share: a rotation or shift of both together, such as the global heading far from a
    map's anchor. For a chain ``i -> j`` held by one between factor this is that factor's
    covariance exactly.

    Parameters
    ----------
    pose_i, pose_j
        The two estimates (map frame).
    joint
        Their 6x6 joint covariance, blocks ordered ``i`` then ``j``, each in its body frame
        (as :meth:`hsslam.backend.PoseGraph.joint_marginal` gives it).

    Returns
    -------
    3x3 covariance of ``r`` in its local frame (the frame of ``x_j``): m^2, rad^2.
    """
    c = np.array(joint, dtype=float)
    if c.shape != (6, 6) or not np.all(np.isfinite(c)):
        raise AssociationError(f"joint: expected a finite 6x6 covariance, got shape {c.shape}")
    r = pose_i.between(pose_j)
    jac = np.hstack([-np.asarray(r.inverse().AdjointMap(), dtype=float), np.eye(3)])
    out = jac @ c @ jac.T
    return 0.5 * (out + out.T)


def relative_measurement(
    odometry: object,
    covariance: object,
    depart_heading: float,
    arrive_heading: float,
    depart_heading_var: float = 0.0,
    arrive_heading_var: float = 0.0,
) -> tuple[gtsam.Pose2, np.ndarray]:
    """:func:`node_measurement` of a traversal record: ``covariance`` is the record's
    additive one (``Traversal.covariance``, departure frame), converted once with
    :func:`additive_to_local`. The SLAM's covariances are local already
    (:meth:`hsslam.odometry.OdometryModel.relative_pose`); it calls :func:`node_measurement`.
    """
    odo = _odometry3(odometry)
    return node_measurement(
        odo,
        additive_to_local(covariance, odo[2]),
        depart_heading,
        arrive_heading,
        depart_heading_var,
        arrive_heading_var,
    )


def _odometry3(odometry: object) -> np.ndarray:
    odo = np.asarray(odometry, dtype=float).reshape(-1)
    if odo.shape != (3,) or not np.all(np.isfinite(odo)):
        raise AssociationError(f"odometry: expected finite (dx, dy, dtheta), got {odometry!r}")
    return odo


def node_measurement(
    odometry: object,
    local_covariance: object,
    depart_heading: float,
    arrive_heading: float,
    depart_heading_var: float = 0.0,
    arrive_heading_var: float = 0.0,
) -> tuple[gtsam.Pose2, np.ndarray]:
    """The measured pose of the arrival node's frame in the departure node's frame.

    Parameters
    ----------
    odometry
        ``(dx, dy, dtheta)`` of the robot's arrival pose in the departure frame (metres,
        radians), as ``Traversal.odometry``.
    local_covariance
        Its 3x3 covariance in gtsam's local convention at ``odometry`` (m^2, rad^2), as
        :meth:`hsslam.odometry.OdometryModel.relative_pose` gives it.
    depart_heading
        Robot heading in the departure node's frame when it left (radians).
    arrive_heading
        Robot heading in the arrival (candidate) node's frame on arrival, e.g.
        ``Alignment.heading`` (radians).
    depart_heading_var, arrive_heading_var
        Variances of those two headings (rad^2), e.g. from
        :func:`~hsslam.associate.deterministic.heading_variance`; 0 for a node's first visit.

    Returns
    -------
    z, R
        ``z = Rot(depart_heading) * odometry * Rot(arrive_heading)^-1`` as a ``gtsam.Pose2``
        and its 3x3 covariance in gtsam's local convention. A depart-heading error ``e`` gives
        ``Rot(e) * z = z * Expmap(Ad_{z^-1} (0, 0, e))``; an arrive-heading error gives
        ``z * Expmap((0, 0, -e))``. Both are treated as independent of the odometry.
    """
    odo = _odometry3(odometry)
    for name, var in (
        ("depart_heading_var", depart_heading_var),
        ("arrive_heading_var", arrive_heading_var),
    ):
        if not (math.isfinite(var) and var >= 0.0):
            raise AssociationError(f"{name}: must be finite and >= 0, got {var!r}")
    o = gtsam.Pose2(*odo)
    right = gtsam.Pose2(0.0, 0.0, -arrive_heading)
    z = gtsam.Pose2(0.0, 0.0, depart_heading).compose(o).compose(right)
    r = compose_right(local_covariance, right)
    e3 = np.array([0.0, 0.0, 1.0])
    lever = np.asarray(z.inverse().AdjointMap(), dtype=float) @ e3
    r = r + depart_heading_var * np.outer(lever, lever) + arrive_heading_var * np.outer(e3, e3)
    return z, 0.5 * (r + r.T)
