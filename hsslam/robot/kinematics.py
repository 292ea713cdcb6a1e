"""Differential-drive kinematics, the systematic odometry error model and covariance propagation.

Conventions
-----------
A pose is ``(x, y, theta)`` in metres and radians. Wheel increments ``ds_r``, ``ds_l`` are the
distances (metres) each wheel rolls in one small step. One step of the *midpoint* integrator::

    ds = (ds_r + ds_l) / 2,   dtheta = (ds_r - ds_l) / b,   a = theta + dtheta / 2
    x += ds cos a,   y += ds sin a,   theta += dtheta

It is exact for a pure rotation in place and for a straight segment, which is how
:func:`wheels_along_polyline` drives a GVG edge: at each polyline vertex the robot turns in place
to the next segment's direction, then rolls straight. So the true path lies exactly on the
polyline and the true wheel distances reproduce the true motion bit for bit.

Systematic error (Borenstein and Feng 1996, the UMBmark parameters): ``E_d = D_R / D_L`` the
ratio of the actual wheel diameters with their mean kept, ``E_b = b_actual / b_nominal`` the
wheelbase factor, and an overall distance ``scale`` (actual mean diameter / nominal). A wheel
that the encoder says rolled ``m`` metres (computed with the nominal diameter) actually rolled
``c * m`` with ``c_R = scale * 2 / (1 / E_d + 1)`` and ``c_L = scale * 2 / (E_d + 1)``.

Random error (Chong and Kleeman 1997): each wheel's measured distance has zero-mean noise of
variance ``k_R |ds_R|`` and ``k_L |ds_L|`` (``k`` in metres), independent between steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsslam.errors import RobotError


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles (radians) to ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class SystematicError:
    """Systematic odometry error: ``E_d`` (diameter ratio D_R/D_L), ``E_b`` (wheelbase factor,
    actual / nominal) and ``scale`` (actual mean wheel diameter / nominal). 1, 1, 1 is none."""

    E_d: float = 1.0
    E_b: float = 1.0
    scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("E_d", "E_b", "scale"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise RobotError(f"systematic error: field '{name}' must be positive, got {value}")

    def wheel_factors(self) -> tuple[float, float]:
        """``(c_R, c_L)``: actual wheel distance per metre the encoder reports."""
        c_r = self.scale * 2.0 / (1.0 / self.E_d + 1.0)
        c_l = self.scale * 2.0 / (self.E_d + 1.0)
        return c_r, c_l

    def actual_to_encoder(
        self, ds_r: np.ndarray, ds_l: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free encoder readings (nominal-parameter metres) for actual wheel distances."""
        c_r, c_l = self.wheel_factors()
        return np.asarray(ds_r) / c_r, np.asarray(ds_l) / c_l

    def encoder_to_actual(self, m_r: np.ndarray, m_l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actual wheel distances for encoder readings, under this error model."""
        c_r, c_l = self.wheel_factors()
        return np.asarray(m_r) * c_r, np.asarray(m_l) * c_l


NO_ERROR = SystematicError()


def integrate(
    ds_r: np.ndarray,
    ds_l: np.ndarray,
    wheelbase: float,
    start: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Integrate wheel increments with the midpoint rule.

    Parameters
    ----------
    ds_r, ds_l
        ``(N,)`` wheel distances per step, metres.
    wheelbase
        Distance between the wheels, metres.
    start
        Initial pose ``(x, y, theta)``.

    Returns
    -------
    numpy.ndarray
        ``(N + 1, 3)`` poses, the first being ``start``; headings are not wrapped.
    """
    ds_r = np.asarray(ds_r, dtype=float)
    ds_l = np.asarray(ds_l, dtype=float)
    ds = 0.5 * (ds_r + ds_l)
    dth = (ds_r - ds_l) / wheelbase
    theta = start[2] + np.concatenate([[0.0], np.cumsum(dth)])
    mid = theta[:-1] + 0.5 * dth
    x = start[0] + np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    y = start[1] + np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    return np.stack([x, y, theta], axis=1)


def step_jacobian(ds: np.ndarray, angle: np.ndarray, wheelbase: float) -> np.ndarray:
    """``(N, 3, 2)`` Jacobian of each midpoint step's pose change with respect to its wheel
    distances ``(ds_r, ds_l)``, expressed in a frame where the step's chord has direction
    ``angle`` (radians): ``ds`` is the step's mean wheel distance (metres)."""
    c, s = np.cos(angle), np.sin(angle)
    h = ds / (2.0 * wheelbase)
    jac = np.empty((len(ds), 3, 2))
    jac[:, 0, 0] = 0.5 * c - h * s
    jac[:, 0, 1] = 0.5 * c + h * s
    jac[:, 1, 0] = 0.5 * s + h * c
    jac[:, 1, 1] = 0.5 * s - h * c
    jac[:, 2, 0] = 1.0 / wheelbase
    jac[:, 2, 1] = -1.0 / wheelbase
    return jac


def propagate(
    ds_r: np.ndarray,
    ds_l: np.ndarray,
    wheelbase: float,
    k_r: float,
    k_l: float,
) -> tuple[np.ndarray, np.ndarray]:
    """First-order (Jacobian) propagation of the odometry covariance along increments.

    Equivalent to the step recursion ``S' = F_p S F_p^T + F_u Q F_u^T`` with
    ``Q = diag(k_r |ds_r|, k_l |ds_l|)`` from ``S = 0`` (Siegwart and Nourbakhsh 2004, 5.2.4),
    computed in one vectorised pass: the Jacobian of the end pose with respect to step ``k``'s
    increments is ``G_k F_u,k`` where ``G_k`` carries a heading change at step ``k`` into the
    end position.

    Returns
    -------
    pose
        ``(3,)`` end pose relative to the start, in the departure frame (heading wrapped).
    cov
        ``(3, 3)`` covariance of that pose, in the departure frame.
    """
    ds_r = np.asarray(ds_r, dtype=float)
    ds_l = np.asarray(ds_l, dtype=float)
    poses = integrate(ds_r, ds_l, wheelbase)
    end = poses[-1]
    ds = 0.5 * (ds_r + ds_l)
    dth = (ds_r - ds_l) / wheelbase
    a = poses[:-1, 2] + 0.5 * dth
    # F_u: d(step pose change, world)/d(ds_r, ds_l)   shape (N, 3, 2)
    fu = step_jacobian(ds, a, wheelbase)
    # G_k: a heading error after step k moves the end position by d_theta x (end - p_{k+1}).
    rx = end[0] - poses[1:, 0]
    ry = end[1] - poses[1:, 1]
    j = fu.copy()
    j[:, 0, :] -= ry[:, None] * fu[:, 2, :]
    j[:, 1, :] += rx[:, None] * fu[:, 2, :]
    q = np.stack([k_r * np.abs(ds_r), k_l * np.abs(ds_l)], axis=1)  # (N, 2)
    cov = np.einsum("nik,nk,njk->ij", j, q, j)
    return np.array([end[0], end[1], float(wrap_angle(end[2]))]), 0.5 * (cov + cov.T)


def wheels_along_polyline(
    polyline: np.ndarray,
    wheelbase: float,
    start_heading: float,
    step: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True wheel distances to drive a polyline: turn in place, roll straight, repeat.

    Parameters
    ----------
    polyline
        ``(M, 2)`` world points (metres); the robot starts at the first.
    wheelbase
        Actual wheelbase (metres).
    start_heading
        The robot's world heading (radians) before it turns onto the first segment.
    step
        Longest straight step (metres); segments are split so that the error model sees many
        small steps.

    Returns
    -------
    ds_r, ds_l
        ``(N,)`` actual wheel distances per step (metres); turns are steps with ``ds_r = -ds_l``.
    poses
        ``(N + 1, 3)`` the true world poses after each step (``poses[0]`` is the start).
    """
    polyline = np.asarray(polyline, dtype=float)
    if step <= 0 or not np.isfinite(step):
        raise RobotError(f"wheels_along_polyline: 'step' must be positive, got {step}")
    seg = np.diff(polyline, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    keep = lengths > 1e-12
    seg, lengths = seg[keep], lengths[keep]
    directions = np.arctan2(seg[:, 1], seg[:, 0])
    previous = np.concatenate([[start_heading], directions[:-1]])
    turns = wrap_angle(directions - previous)
    pieces = np.maximum(1, np.ceil(lengths / step).astype(int))
    # Each segment: one turn step then `pieces` straight steps of equal length.
    n = len(seg) + int(pieces.sum())
    ds_r = np.empty(n)
    ds_l = np.empty(n)
    kinds = np.repeat(np.arange(len(seg)), pieces + 1)
    first = np.cumsum(pieces + 1) - (pieces + 1)  # empty, not [0], for a point polyline
    is_turn = np.zeros(n, dtype=bool)
    is_turn[first] = True
    straight = lengths[kinds] / pieces[kinds]
    half = 0.5 * wheelbase * turns[kinds]
    ds_r[:] = np.where(is_turn, half, straight)
    ds_l[:] = np.where(is_turn, -half, straight)
    start = (polyline[0, 0], polyline[0, 1], start_heading)
    return ds_r, ds_l, integrate(ds_r, ds_l, wheelbase, start)


def encoder_readings(
    ds_r: np.ndarray,
    ds_l: np.ndarray,
    systematic: SystematicError,
    k_r: float,
    k_l: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """What the encoders report for actual wheel distances: the systematic error model, then
    zero-mean Gaussian noise of variance ``k |m|`` on each wheel and step (metres)."""
    m_r, m_l = systematic.actual_to_encoder(ds_r, ds_l)
    noise = rng.standard_normal((2, len(m_r)))
    return (
        m_r + noise[0] * np.sqrt(k_r * np.abs(m_r)),
        m_l + noise[1] * np.sqrt(k_l * np.abs(m_l)),
    )
