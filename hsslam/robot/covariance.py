"""The traversal covariance: first-order propagation plus the second-order heading term.

Why a second-order term. With Chong-Kleeman wheel noise the first-order covariance of a long
edge is a needle: the lateral 1-sigma is about ``1.15 s / b`` times the along-track one (550
times for a 240 m edge and a 0.5 m wheelbase). The along-track error, though, is dominated by
a second-order effect the Jacobian cannot see: a heading error ``phi`` shortens each step's
projection by ``ds (1 - cos phi) ~ ds phi**2 / 2``. Over the edge that is metres, against an
along-track first-order sigma of centimetres, so the first-order covariance alone gives a mean
squared Mahalanobis error of about 40 instead of 3 at u = 0.2 (and still 16 at u = 0.01).

The second-order term. Let ``w_j`` be step ``j``'s displacement in the departure frame and
``phi_j`` the accumulated heading noise at its midpoint (``phi_j = sum_{i<j} e_i + e_j / 2``
with ``e_i = (n_r,i - n_l,i) / b``). The position error's quadratic part is
``Q = -1/2 sum_j w_j phi_j**2``. For Gaussian noise ``E[Q] = -1/2 sum_j w_j V_j`` and
``Cov(Q) = 1/2 sum_{j,l} w_j w_l^T C_jl**2`` with ``V_j = Var(phi_j)``, ``C_jl = Cov(phi_j,
phi_l)``; the double sum is computed in O(N) with suffix sums. ``Q`` is uncorrelated with the
first-order error (odd moments vanish), so it only adds to the 2 x 2 position block.

The record's covariance is ``J S J^T + Cov(Q)``, with ``J`` and ``Q`` evaluated along the
encoder path, i.e. at the estimate, as an EKF would. The bias ``E[Q]`` is not removed from
``.odometry`` (which stays the plain integration of the encoders) and ``E[Q] E[Q]^T`` is not
added either: measured, it double counts. The estimate's own path wanders in heading like the
noise does, so its first-order needle is already turned along the track by about the bias's
share (straight 240 m edge at u = 0.2: along-track variance 99 m^2 in Monte Carlo, 115 m^2
from the first order at the estimate, 217 m^2 with ``Cov(Q) + E[Q] E[Q]^T`` added). With
``Cov(Q)`` alone the mean squared Mahalanobis error of 1000 noisy runs is 3.0 to 3.3 on
straight, arc and S-shaped edges at u = 0.05 and 0.2 (first order alone: 16 to 43 on a
straight edge).
"""

from __future__ import annotations

import numpy as np

from hsslam.robot.kinematics import integrate, propagate, wrap_angle


def second_order_terms(
    ds_r: np.ndarray, ds_l: np.ndarray, wheelbase: float, k_r: float, k_l: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``E[Q]`` (2,) and covariance ``Cov(Q)`` (2, 2) of the second-order position error
    (metres, departure frame) of integrating noisy increments ``ds_r``, ``ds_l`` (metres)."""
    ds_r = np.asarray(ds_r, dtype=float)
    ds_l = np.asarray(ds_l, dtype=float)
    poses = integrate(ds_r, ds_l, wheelbase)
    ds = 0.5 * (ds_r + ds_l)
    dth = (ds_r - ds_l) / wheelbase
    a = poses[:-1, 2] + 0.5 * dth
    w = np.stack([ds * np.cos(a), ds * np.sin(a)], axis=1)
    v = (k_r * np.abs(ds_r) + k_l * np.abs(ds_l)) / wheelbase**2  # heading variance per step
    before = np.concatenate([[0.0], np.cumsum(v)[:-1]])
    var_mid = before + 0.25 * v  # Var(phi_j)
    cov_later = before + 0.5 * v  # Cov(phi_j, phi_l) for every l > j
    later = np.cumsum(w[::-1], axis=0)[::-1] - w  # sum_{l>j} w_l
    mean = -0.5 * (w * var_mid[:, None]).sum(axis=0)
    c2 = cov_later**2
    cross = np.einsum("j,ji,jk->ik", c2, w, later)
    double = np.einsum("j,ji,jk->ik", var_mid**2, w, w) + cross + cross.T
    return mean, 0.5 * double


def odometry_covariance(
    ds_r: np.ndarray,
    ds_l: np.ndarray,
    wheelbase: float,
    k_r: float,
    k_l: float,
    second_order: bool = True,
    floor: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The odometry end pose and its covariance (departure frame).

    Parameters
    ----------
    ds_r, ds_l
        ``(N,)`` encoder wheel distances per step (metres).
    wheelbase
        The wheelbase used to integrate (metres).
    k_r, k_l
        Chong-Kleeman coefficients (metres).
    second_order
        Add ``Cov(Q)`` (module docstring) to the position block.
    floor
        ``(sigma_xy, sigma_theta)`` (metres, radians) added in quadrature to the diagonal.

    Returns
    -------
    pose
        ``(3,)`` ``(dx, dy, dtheta)``, heading wrapped.
    cov
        ``(3, 3)`` covariance (metres, radians).
    """
    pose, cov = propagate(ds_r, ds_l, wheelbase, k_r, k_l)
    if second_order:
        _, extra = second_order_terms(ds_r, ds_l, wheelbase, k_r, k_l)
        cov[:2, :2] += extra
    if floor is not None:
        cov[np.diag_indices(3)] += np.array([floor[0] ** 2, floor[0] ** 2, floor[1] ** 2])
    return pose, cov


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``estimate - truth`` for ``(..., 3)`` poses in one frame, heading difference wrapped to
    ``[-pi, pi)``."""
    err = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    err[..., 2] = wrap_angle(err[..., 2])
    return err


def mahalanobis2(error: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance ``e^T C^-1 e`` for ``(..., 3)`` errors and ``(..., 3, 3)``
    covariances."""
    error = np.asarray(error, dtype=float)
    sol = np.linalg.solve(np.asarray(cov, dtype=float), error[..., None])[..., 0]
    return np.einsum("...i,...i->...", error, sol)
