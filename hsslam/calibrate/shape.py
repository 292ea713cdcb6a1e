"""Optional rigid-fit (Procrustes) shape term of the PC-method.

The forward odometry path and the reversed backward odometry path of one edge, resampled at
equal arclength fractions, are rigidly aligned (rotation and translation, SVD); the remaining
position differences are the shape mismatch. A diameter-ratio error bends the two paths in
opposite directions (mismatch grows with it); a wheelbase error does not change either shape
(no information on E_b). Residuals are divided by ``sqrt(n_points * L**3 / (3 b**2))``, the
order of the lateral random-walk error per unit ``k`` of an edge of length ``L``, so that a
weight of 1 puts one round trip's shape term on the scale of one heading row.
"""

from __future__ import annotations

import numpy as np

from hsslam.robot.kinematics import SystematicError, integrate


def _resample(poses: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    xy = poses[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    t = fractions * s[-1]
    return np.stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])], axis=1)


def procrustes_mismatch(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``R q + t - p`` after the best proper rigid fit of ``q`` onto ``p`` (both ``(K, 2)``)."""
    pc, qc = p - p.mean(axis=0), q - q.mean(axis=0)
    u, _, vt = np.linalg.svd(qc.T @ pc)
    d = np.sign(np.linalg.det(u @ vt))
    rot = (u @ np.diag([1.0, d]) @ vt).T
    return qc @ rot.T - pc


def shape_residuals(
    params: np.ndarray,
    drives: list[tuple[np.ndarray, np.ndarray]],
    wheelbase_nominal: float,
    scale: float,
    n_points: int = 16,
) -> np.ndarray:
    """Stacked, normalised shape mismatches of all round trips for trial ``(E_d, E_b)``.

    ``drives`` holds each round trip's (forward drive, backward drive) encoder rows.
    """
    sys_err = SystematicError(E_d=float(params[0]), E_b=float(params[1]), scale=scale)
    b = sys_err.E_b * wheelbase_nominal
    fractions = np.linspace(0.0, 1.0, n_points)
    out = []
    for fwd, bwd in drives:
        pf = integrate(*sys_err.encoder_to_actual(fwd[:, 0], fwd[:, 1]), b)
        pb = integrate(*sys_err.encoder_to_actual(bwd[:, 0], bwd[:, 1]), b)
        p = _resample(pf, fractions)
        q = _resample(pb, fractions)[::-1]
        length = 0.5 * float(np.sum(fwd))
        norm = np.sqrt(n_points * max(length, 1e-9) ** 3 / (3.0 * wheelbase_nominal**2))
        out.append(procrustes_mismatch(p, q).ravel() / norm)
    return np.concatenate(out)
