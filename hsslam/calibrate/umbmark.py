r"""UMBmark (Borenstein and Feng 1996): the bidirectional square test, as the classical baseline.

The robot drives ``n`` runs clockwise and ``n`` counter-clockwise around an ``L x L`` square
(turns in place at the corners, start and end at the same pose) and the return-position error
of each run is measured against ground truth.

Setting and signs (derived here, checked in simulation by ``tests/test_calibrate.py``)
-------------------------------------------------------------------------------------
In this simulation the robot drives the *true* square and its *odometry* is distorted (in the
paper the robot follows its odometry and the true path is distorted; the first-order signs of
the diameter term differ between the two settings). Frame: origin at the start, x along the
first leg; CCW turns left (+y). With odometric extra turn ``alpha = (E_b - 1) pi / 2`` per
corner (a turn in place of ``psi`` reads ``E_b psi``) and odometric drift
``beta = L (1/E_d - E_d) / (2 b)`` per leg (the right wheel reads ``1/c_R``, the left
``1/c_L``), the odometric end point is, to first order, ``sum_j (j (alpha_turn + beta) +
beta/2) perp(leg_j)``; with ``eps = x_true - x_odo``:

.. math::
   \epsilon_{cw} = 2L(\beta - \alpha)\,(1, 1),\qquad
   \epsilon_{ccw} = 2L(\alpha + \beta)\,(-1, 1),

so from the centroids ``alpha = (x_cw + x_ccw) / (-4L)`` (the paper's Type A form),
``beta = (x_cw - x_ccw) / (4L)`` (the paper's Type B form has ``-4L``: the other setting), and
the y-forms ``beta = (y_cw + y_ccw) / (4L)``, ``alpha = (y_ccw - y_cw) / (4L)``. Then
``E_b = (pi/2 + alpha) / (pi/2)`` and, the odometric leg being an arc of radius ``R = L / beta``
whose wheels read in the ratio ``(R + b/2) / (R - b/2) = 1 / E_d``,
``E_d = (R - b/2) / (R + b/2)``. First order in the errors: the classical method; a large
error leaves a second-order bias (the benchmark shows it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsslam.errors import CalibrationError
from hsslam.robot.kinematics import (
    SystematicError,
    encoder_readings,
    integrate,
    wheels_along_polyline,
)


@dataclass(frozen=True, eq=False)
class UMBmarkResult:
    """UMBmark estimate.

    Attributes
    ----------
    E_d, E_b
        Estimated diameter ratio and wheelbase factor.
    alpha, beta
        Odometric extra turn per corner and drift per leg (radians).
    centroid_cw, centroid_ccw
        ``(2,)`` centroids of the return-position errors (metres, start frame).
    e_max_syst
        The UMBmark score ``max(|centroid_cw|, |centroid_ccw|)`` (metres).
    driven_length
        Total distance driven: ``2 n * 4 L`` (metres).
    """

    E_d: float
    E_b: float
    alpha: float
    beta: float
    centroid_cw: np.ndarray
    centroid_ccw: np.ndarray
    e_max_syst: float
    driven_length: float


def _square(side: float, clockwise: bool) -> np.ndarray:
    sign = -1.0 if clockwise else 1.0
    return np.array([[0.0, 0.0], [side, 0.0], [side, sign * side], [0.0, sign * side], [0.0, 0.0]])


def _square_encoders(
    systematic: SystematicError,
    k_r: float,
    k_l: float,
    wheelbase: float,
    L: float,
    n: int,
    rng: np.random.Generator | None,
    step: float,
) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Encoder readings of ``n`` CW runs then ``n`` CCW runs: ``[cw_runs, ccw_runs]``."""
    if n < 1 or not (L > 0):
        raise CalibrationError(f"umbmark: need n >= 1 and L > 0, got n={n}, L={L}")
    if rng is None:
        if k_r or k_l:
            raise CalibrationError("umbmark: 'rng' is required with noise")
        rng = np.random.default_rng(0)
    b = systematic.E_b * wheelbase
    out = []
    for clockwise in (True, False):
        d_r, d_l, _ = wheels_along_polyline(_square(L, clockwise), b, 0.0, step)
        # The last corner: turn back onto the start heading (does not move the end point).
        turn = 0.5 * b * (-0.5 * np.pi if clockwise else 0.5 * np.pi)
        d_r, d_l = np.append(d_r, turn), np.append(d_l, -turn)
        out.append([encoder_readings(d_r, d_l, systematic, k_r, k_l, rng) for _ in range(n)])
    return out


def _return_errors(
    runs: list[tuple[np.ndarray, np.ndarray]], assumed: SystematicError, wheelbase: float
) -> np.ndarray:
    """``x_true - x_odo`` (the true end is the start) with odometry under ``assumed``."""
    b = assumed.E_b * wheelbase
    return np.array(
        [-integrate(*assumed.encoder_to_actual(m_r, m_l), b)[-1, :2] for m_r, m_l in runs]
    )


def simulate_umbmark_runs(
    systematic: SystematicError,
    k_r: float,
    k_l: float,
    wheelbase: float,
    L: float = 4.0,
    n: int = 5,
    rng: np.random.Generator | None = None,
    step: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Return-position errors ``x_true - x_odo`` of ``n`` CW and ``n`` CCW square runs.

    Parameters
    ----------
    systematic
        The robot's true systematic error; the actual wheelbase is ``E_b * wheelbase``.
    k_r, k_l
        Chong-Kleeman coefficients (metres).
    wheelbase
        Nominal wheelbase (metres), used by the odometry.
    L, n
        Square side (metres) and runs per direction.
    rng
        Source of the encoder noise (required when ``k_r`` or ``k_l`` is non-zero).
    step
        Longest straight step (metres).

    Returns
    -------
    errors_cw, errors_ccw
        ``(n, 2)`` each, metres, in the start frame (x along the first leg), odometry with
        the nominal parameters.
    """
    cw, ccw = _square_encoders(systematic, k_r, k_l, wheelbase, L, n, rng, step)
    return _return_errors(cw, SystematicError(), wheelbase), _return_errors(
        ccw, SystematicError(), wheelbase
    )


def umbmark_estimate(
    errors_cw: np.ndarray, errors_ccw: np.ndarray, L: float, wheelbase: float, axes: str = "x"
) -> UMBmarkResult:
    """E_d, E_b from the return-position errors (see the module docstring for the signs).

    ``axes="x"`` uses the classical x-forms; ``"xy"`` averages the x- and y-forms.
    """
    cw = np.asarray(errors_cw, dtype=float)
    ccw = np.asarray(errors_ccw, dtype=float)
    for name, arr in (("errors_cw", cw), ("errors_ccw", ccw)):
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
            raise CalibrationError(f"umbmark_estimate: '{name}' must be (n, 2), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise CalibrationError(f"umbmark_estimate: '{name}' has non-finite values")
    if axes not in ("x", "xy"):
        raise CalibrationError(f"umbmark_estimate: 'axes' must be 'x' or 'xy', got {axes!r}")
    c_cw, c_ccw = cw.mean(axis=0), ccw.mean(axis=0)
    alpha = (c_cw[0] + c_ccw[0]) / (-4.0 * L)
    beta = (c_cw[0] - c_ccw[0]) / (4.0 * L)
    if axes == "xy":
        alpha = 0.5 * (alpha + (c_ccw[1] - c_cw[1]) / (4.0 * L))
        beta = 0.5 * (beta + (c_cw[1] + c_ccw[1]) / (4.0 * L))
    E_b = (0.5 * np.pi + alpha) / (0.5 * np.pi)
    half = 0.5 * beta * wheelbase / L  # (b/2) / R without dividing by a small beta
    E_d = (1.0 - half) / (1.0 + half)
    return UMBmarkResult(
        E_d=float(E_d),
        E_b=float(E_b),
        alpha=float(alpha),
        beta=float(beta),
        centroid_cw=c_cw,
        centroid_ccw=c_ccw,
        e_max_syst=float(max(np.hypot(*c_cw), np.hypot(*c_ccw))),
        driven_length=float((len(cw) + len(ccw)) * 4 * L),
    )


def umbmark(
    systematic: SystematicError,
    k_r: float,
    k_l: float,
    wheelbase: float,
    L: float = 4.0,
    n: int = 5,
    rng: np.random.Generator | None = None,
    axes: str = "x",
    iterations: int = 1,
    step: float = 0.1,
) -> UMBmarkResult:
    """Simulate the bidirectional square test on a robot and estimate E_d, E_b from it.

    ``iterations=1`` is the classical one-shot correction. More iterations re-integrate the
    same recorded encoders with the current estimate and apply the residual correction
    (``E_d <- E_d * E_d_res``, ``E_b <- E_b * E_b_res``), which removes the second-order bias
    of large errors without driving further.
    """
    cw, ccw = _square_encoders(systematic, k_r, k_l, wheelbase, L, n, rng, step)
    estimate = SystematicError()
    result = None
    for _ in range(max(1, iterations)):
        res = umbmark_estimate(
            _return_errors(cw, estimate, wheelbase),
            _return_errors(ccw, estimate, wheelbase),
            L,
            wheelbase * estimate.E_b,
            axes,
        )
        estimate = SystematicError(E_d=estimate.E_d * res.E_d, E_b=estimate.E_b * res.E_b)
        result = res
    assert result is not None
    return UMBmarkResult(
        E_d=estimate.E_d,
        E_b=estimate.E_b,
        alpha=result.alpha,
        beta=result.beta,
        centroid_cw=result.centroid_cw,
        centroid_ccw=result.centroid_ccw,
        e_max_syst=result.e_max_syst,
        driven_length=result.driven_length,
    )
