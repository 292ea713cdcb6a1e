"""The SLAM side's odometry model: encoders -> relative pose and covariance for the factor graph.

The SLAM re-integrates every traversal from its raw encoder increments with its *current*
belief about the robot (nominal wheelbase, the PC-method's estimate of E_d and E_b, and the
random-error coefficients k_R, k_L), so that a re-calibration can replace past factors.

Which covariance. gtsam's ``BetweenFactorPose2`` models ``Logmap(z^-1 x_i^-1 x_j)`` as
Gaussian: the measurement covariance lives in the tangent space at ``z``. Two ways to get it
were measured on 400 traversals of the default HSE (mean squared Mahalanobis distance of
``Logmap(odometry^-1 truth)``, 3 if consistent; share beyond the 99.9 % chi-square bound,
0.1 % if Gaussian):

- first-order propagation on the group (:func:`lie_covariance`; the "banana is Gaussian in
  exponential coordinates" idea of Long et al., RSS 2012): mean 9.5 at u = 0.05 and 13.1 at
  u = 0.2, 15-21 % beyond the bound: over-confident;
- the simulator's additive covariance with the second-order heading term
  (:func:`hsslam.robot.covariance.odometry_covariance`), rotated into the tangent space:
  mean 2.4 at both, 0.8 % beyond the bound.

So the model uses the second, and :func:`lie_covariance` is kept for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hsslam.geometry import additive_to_local
from hsslam.robot.covariance import odometry_covariance
from hsslam.robot.kinematics import (
    NO_ERROR,
    SystematicError,
    integrate,
    step_jacobian,
    wrap_angle,
)


def lie_covariance(
    ds_r: np.ndarray, ds_l: np.ndarray, wheelbase: float, k_r: float, k_l: float
) -> tuple[np.ndarray, np.ndarray]:
    """End pose and its first-order covariance propagated on SE(2), in gtsam's tangent space
    at the end pose.

    ``T = U_1 ... U_N`` with ``U_k = (ds_k cos(dth_k / 2), ds_k sin(dth_k / 2), dth_k)``; each
    increment is perturbed in its own frame, ``U_k Exp(B_k du_k)``, and moving the
    perturbations to the end gives ``Sigma = sum_k A_k B_k Q_k B_k^T A_k^T`` with
    ``A_k = Ad(T^-1 P_k)`` (``P_k`` the pose after step ``k``).

    Parameters
    ----------
    ds_r, ds_l
        ``(N,)`` wheel distances per step (metres), as the odometry believes them.
    wheelbase
        The wheelbase the odometry integrates with (metres).
    k_r, k_l
        Random-error coefficients (metres): variance ``k |ds|`` per wheel and step.

    Returns
    -------
    pose
        ``(3,)`` ``(x, y, theta)`` of the end in the start frame (heading wrapped).
    cov
        ``(3, 3)`` covariance of ``Logmap(pose^-1 * true_end)``.
    """
    ds_r = np.asarray(ds_r, dtype=float)
    ds_l = np.asarray(ds_l, dtype=float)
    poses = integrate(ds_r, ds_l, wheelbase)
    end = poses[-1]
    ds = 0.5 * (ds_r + ds_l)
    dth = (ds_r - ds_l) / wheelbase
    # d(increment, in the start-of-step frame)/d(ds_r, ds_l): the chord is at dth / 2.
    du = step_jacobian(ds, 0.5 * dth, wheelbase)
    # B_k: rotate the translation part into the end-of-step frame (right perturbation).
    cd, sd = np.cos(dth), np.sin(dth)
    b = du.copy()
    b[:, 0, :] = cd[:, None] * du[:, 0, :] + sd[:, None] * du[:, 1, :]
    b[:, 1, :] = -sd[:, None] * du[:, 0, :] + cd[:, None] * du[:, 1, :]
    # A_k = Ad(T^-1 P_k), P_k the pose after step k.
    after = poses[1:]
    ce, se = np.cos(end[2]), np.sin(end[2])
    dx, dy = after[:, 0] - end[0], after[:, 1] - end[1]
    tx, ty = ce * dx + se * dy, -se * dx + ce * dy
    rel = after[:, 2] - end[2]
    cr, sr = np.cos(rel), np.sin(rel)
    a = np.zeros((len(ds), 3, 3))
    a[:, 0, 0], a[:, 0, 1], a[:, 0, 2] = cr, -sr, ty
    a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = sr, cr, -tx
    a[:, 2, 2] = 1.0
    j = np.einsum("nij,njk->nik", a, b)
    q = np.stack([k_r * np.abs(ds_r), k_l * np.abs(ds_l)], axis=1)
    cov = np.einsum("nik,nk,njk->ij", j, q, j)
    return np.array([end[0], end[1], float(wrap_angle(end[2]))]), 0.5 * (cov + cov.T)


@dataclass(frozen=True)
class OdometryModel:
    """What the SLAM believes about the robot's odometry.

    Attributes
    ----------
    wheelbase
        Nominal wheelbase (metres).
    systematic
        Estimated systematic error (E_d, E_b; the scale is not observable and stays 1).
    k_r, k_l
        Random-error coefficients (metres).
    floor
        ``(sigma_xy, sigma_theta)`` (metres, radians) added in quadrature to the covariance
        diagonal, so that it stays invertible with ``k = 0``.
    stop_sigma
        How far the robot stops from a meet point, 1 sigma per axis (metres): the relative
        pose of two meet points is the odometry between the two stops plus an isotropic
        position error of ``2 stop_sigma^2`` (both ends; isotropic in every frame, so added
        to the local covariance as it is).
    """

    wheelbase: float
    systematic: SystematicError = NO_ERROR
    k_r: float = 0.0
    k_l: float = 0.0
    floor: tuple[float, float] = (1e-3, 1e-5)
    stop_sigma: float = 0.0

    def relative_pose(self, encoders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Relative pose ``(x, y, theta)`` and its covariance in gtsam's tangent space at that
        pose, from the raw ``(N, 2)`` encoder increments (right, left; nominal metres)."""
        encoders = np.asarray(encoders, dtype=float)
        ds_r, ds_l = self.systematic.encoder_to_actual(encoders[:, 0], encoders[:, 1])
        pose, cov = odometry_covariance(
            ds_r,
            ds_l,
            self.wheelbase * self.systematic.E_b,
            self.k_r,
            self.k_l,
            second_order=True,
            floor=self.floor,
        )
        local = additive_to_local(cov, pose[2])
        if self.stop_sigma > 0.0:
            stops = 2.0 * self.stop_sigma**2
            local = local + np.diag([stops, stops, 0.0])
        return pose, local

    def with_calibration(
        self, systematic: SystematicError, k_r: float | None = None, k_l: float | None = None
    ) -> OdometryModel:
        """A copy with a new systematic estimate (and, if given, new random coefficients)."""
        return replace(
            self,
            systematic=systematic,
            k_r=self.k_r if k_r is None else float(k_r),
            k_l=self.k_l if k_l is None else float(k_l),
        )
