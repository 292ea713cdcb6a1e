"""The SLAM side's odometry model: encoders -> relative pose and covariance for the factor graph.

The SLAM re-integrates every traversal from its raw encoder increments with its *current*
belief about the robot (nominal wheelbase, the PC-method's estimate of E_d and E_b, and the
random-error coefficients k_R, k_L), so that a re-calibration can replace past factors.

Why exponential coordinates. gtsam's ``BetweenFactorPose2`` models the error
``Logmap(z^-1 x_i^-1 x_j)`` as Gaussian, i.e. the measurement's covariance lives in the tangent
space of SE(2) at ``z`` (right perturbation). The odometry of a long edge under 20 %
uncertainty is a banana in (x, y): heading errors of tens of degrees bend and shorten the end
point. In additive (x, y, theta) coordinates a first-order covariance is a needle that misses
the shortening, while in exponential coordinates the same first-order propagation is close to
the true distribution (Long, Wolfe, Mashner and Chirikjian, "The banana distribution is
Gaussian", RSS 2012). So the covariance is propagated on the group:

    T = U_1 U_2 ... U_N,   U_k = (ds_k cos(dth_k / 2), ds_k sin(dth_k / 2), dth_k)

with each increment perturbed in its own frame, ``U_k Exp(B_k du_k)``, ``du_k`` the wheel noise
of covariance ``diag(k_R |ds_R|, k_L |ds_L|)``. Moving all perturbations to the end,
``T Exp(sum_k Ad(S_k^-1) B_k du_k)`` with ``S_k = U_{k+1} ... U_N`` the motion left after step
``k``, gives ``Sigma = sum_k A_k B_k Q_k B_k^T A_k^T`` with ``A_k = Ad(T^-1 P_k)`` (``P_k`` the
pose after step ``k``). One vectorised pass; ``tests/test_odometry.py`` checks it against
Monte Carlo at u = 0.2.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hsslam.robot.kinematics import NO_ERROR, SystematicError, integrate, wrap_angle


def lie_covariance(
    ds_r: np.ndarray, ds_l: np.ndarray, wheelbase: float, k_r: float, k_l: float
) -> tuple[np.ndarray, np.ndarray]:
    """End pose and its covariance in gtsam's tangent space at the end pose.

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
    half = 0.5 * dth
    c, s = np.cos(half), np.sin(half)
    h = ds / (2.0 * wheelbase)
    # d(increment, in the start-of-step frame)/d(ds_r, ds_l)
    du = np.empty((len(ds), 3, 2))
    du[:, 0, 0] = 0.5 * c - h * s
    du[:, 0, 1] = 0.5 * c + h * s
    du[:, 1, 0] = 0.5 * s + h * c
    du[:, 1, 1] = 0.5 * s - h * c
    du[:, 2, 0] = 1.0 / wheelbase
    du[:, 2, 1] = -1.0 / wheelbase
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
    """

    wheelbase: float
    systematic: SystematicError = NO_ERROR
    k_r: float = 0.0
    k_l: float = 0.0
    floor: tuple[float, float] = (1e-3, 1e-5)

    def relative_pose(self, encoders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Relative pose ``(x, y, theta)`` and tangent-space covariance of a traversal from
        its raw ``(N, 2)`` encoder increments (right, left; nominal-parameter metres)."""
        encoders = np.asarray(encoders, dtype=float)
        ds_r, ds_l = self.systematic.encoder_to_actual(encoders[:, 0], encoders[:, 1])
        pose, cov = lie_covariance(
            ds_r, ds_l, self.wheelbase * self.systematic.E_b, self.k_r, self.k_l
        )
        sxy, sth = self.floor
        return pose, cov + np.diag([sxy**2, sxy**2, sth**2])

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
