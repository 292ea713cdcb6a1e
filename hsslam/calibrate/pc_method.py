r"""PC-method (path comparison): odometry calibration from edges driven out and straight back.

The original (Doh, Choset, Chung, ICRA 2003) is not available; this estimator is derived from
the physics below. Data: the raw encoder readings of round trips (see
:mod:`hsslam.calibrate.roundtrip` for exactly which turns belong to which run). No ground truth.

Model
-----
Encoders report ``m`` metres per wheel and step (computed with the nominal diameters and
wheelbase ``b``). Under a systematic error ``(E_d, E_b, scale)`` (:class:`SystematicError`) the
wheels actually rolled ``c_R m_R`` and ``c_L m_L`` and the wheelbase is ``E_b b``, so the
corrected heading change of any set of steps is

.. math:: \Theta = (u_R \sum m_R - u_L \sum m_L) / b,\qquad u = c / E_b,

*linear* in ``(u_R, u_L)``, and also linear in the encoder noise (Chong-Kleeman, variance
``k_R |m_R|``, ``k_L |m_L|`` per step), so ``Theta`` is exactly Gaussian with variance
``(u_R^2 k_R sum|m_R| + u_L^2 k_L sum|m_L|) / b^2``. Positions are not linear in the noise.

What the physics gives (derivation)
-----------------------------------
1. *Drive pieces.* The backward drive retraces the forward curve, so every turn ``tau`` of the
   forward drive is met as ``-tau`` on the way back: the heading change of any stretch driven
   forward plus that of the same stretch driven back is physically **0**. With trial parameters
   a straight stretch of length ``s`` drifts by ``s (u_R/c_R - u_L/c_L) / b`` in *both*
   directions (a diameter ratio error bends both runs the same way), so the piece closure is
   ``2 s (u_R/c_R - u_L/c_L) / b``: zero iff ``u_R / u_L = c_R / c_L = E_d``. A wheelbase error
   scales ``tau`` and ``-tau`` alike and cancels. So drive pieces identify **E_d** and carry
   no information on E_b (the notes' "E_d from shape, any E_b fits the shape").
2. *Reversal.* The turn in place at the far node is physically exactly ``+-pi``; its corrected
   angle is ``pi (u_R/c_R + u_L/c_L) / 2``, which fixes the overall size of ``u``, i.e.
   **E_b** (given E_d). This is where the round-trip heading closure gets its E_b information.
3. *Scale.* Multiplying both ``c`` by a common factor multiplies ``u`` by it; ``E_b`` by the
   same factor gives the same ``u``, so every heading (and every closed path) is unchanged: the
   overall scale is **not observable** from out-and-back paths, and a scale error is absorbed
   into E_b: the estimate is ``E_b * scale_assumed / scale_true`` (``scale`` = actual / nominal
   mean wheel diameter; wheels 3 % larger read a pi turn as pi / 1.03, like a 3 % shorter
   wheelbase). It is fixed at the value passed in (default 1).

So the round-trip heading closure (loop heading change = +-pi) splits into the reversal row and
the drive rows, with *independent* noise (disjoint steps). The heading error along the edge is a
random walk, for which the end-point difference is a sufficient statistic of the drift, so
comparing the two paths' *shapes* adds essentially no information on E_d beyond the drive
closures; cutting the drives into mirror-matched pieces keeps the same systematic information
and adds independent degrees of freedom for the random-error fit. The reversal row is far less
noisy than the whole loop (one pi turn vs two edge lengths of heading random walk), so using it
as its own row rather than the whole-loop closure makes E_b far more precise on long edges
(benchmark, 20 round trips at u = 0.1: 0.07 % against 2.0 % rms). The round-trip *pose* closure (x, y) was considered and rejected: at realistic noise
its along-track component is dominated by the second-order (heading-squared) shortening that a
first-order covariance does not model, which would mis-weight the fit. A rigid (Procrustes) fit
of the forward path to the reversed backward path is available as an optional term
(``shape_weight``); with the rigid fit it cannot see E_b, and the benchmark shows it does not
improve E_d (``benchmarks/bench_calibrate.py``).

Estimation
----------
Rows ``j`` (reversal and pieces of all round trips) give ``Theta_j(E_d, E_b) - target_j``,
whitened by ``sqrt(v_j)`` with ``v_j`` the variance per unit ``k``. Start: the closed-form
weighted linear least squares in ``(u_R, u_L)``; then ``scipy.optimize.least_squares`` over
``(E_d, E_b)`` (weights fixed at the start, so the variance model does not pull the estimate).
Standard errors: ``k_hat (J^T J)^-1``.

Random error: with the systematic part removed each whitened row is ``N(0, k)``, so the maximum
likelihood estimate (restricted: minus the 2 fitted parameters) is
``k_hat = sum_j e_j^2 / (n_rows - 2)``, relative standard error ``sqrt(2 / (n_rows - 2))``.
**Only k_R + k_L is observable** from these data: every step that matters has
``|m_R| = |m_L|`` (straight steps and turns in place), so the heading variances depend on
``k_R + k_L`` alone; the along-track / heading correlation ``(k_R - k_L)`` cancels between a
stretch and its mirror. ``k_R / k_L`` is therefore an assumption (``k_ratio``, default 1) that
splits the estimated sum.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from hsslam.calibrate.roundtrip import (
    HeadingPieces,
    RoundTrip,
    as_round_trips,
    heading_pieces,
    split_round_trip,
)
from hsslam.calibrate.shape import shape_residuals
from hsslam.errors import CalibrationError, RoundTripError
from hsslam.robot.kinematics import SystematicError, propagate

logger = logging.getLogger(__name__)

#: Noise floor (metres) for the robust outlier check, so that noise-free data do not make
#: rounding errors look like outliers.
_K_FLOOR = 1e-16


@dataclass(frozen=True, eq=False)
class PCResult:
    """Result of :func:`pc_method`.

    Attributes
    ----------
    E_d, E_b
        Estimated diameter ratio ``D_R / D_L`` and wheelbase factor (actual / nominal).
    scale
        The overall distance scale assumed (not estimated: unobservable on out-and-back paths;
        a wrong value is absorbed into ``E_b``, which becomes ``E_b * scale / scale_true``).
    E_d_se, E_b_se
        First-order standard errors.
    k_r, k_l
        Random-error coefficients (metres; per-step variance ``k |m|``); only their sum is
        observable, split with the assumed ``k_ratio = k_r / k_l``.
    k_r_se, k_l_se
        Standard errors (from the sum; the split is an assumption).
    k_ratio
        The assumed ``k_r / k_l``.
    n_round_trips, n_rows
        Round trips and heading rows (reversals + pieces) used.
    driven_length
        Sum of forward and backward drive lengths (metres, nominal odometry).
    trip_chi2
        ``(n_round_trips,)`` heading-closure chi-square of each round trip with the estimated
        parameters (degrees of freedom: its rows).
    trip_rows
        ``(n_round_trips,)`` rows of each round trip.
    """

    E_d: float
    E_b: float
    scale: float
    E_d_se: float
    E_b_se: float
    k_r: float
    k_l: float
    k_r_se: float
    k_l_se: float
    k_ratio: float
    n_round_trips: int
    n_rows: int
    driven_length: float
    trip_chi2: np.ndarray
    trip_rows: np.ndarray

    @property
    def systematic(self) -> SystematicError:
        """The estimate as a :class:`SystematicError`."""
        return SystematicError(E_d=self.E_d, E_b=self.E_b, scale=self.scale)


@dataclass(frozen=True, eq=False)
class _Rows:
    sum_r: np.ndarray
    sum_l: np.ndarray
    abs_r: np.ndarray
    abs_l: np.ndarray
    target: np.ndarray
    trip: np.ndarray

    @classmethod
    def stack(cls, pieces: list[HeadingPieces]) -> _Rows:
        """The rows of every round trip, without those in which the wheels did not turn: a
        stretch left empty (a cut at the trimmed end of a short round trip, as on a false
        branch's few-metre dead end with the stops' margin) says nothing of the heading, and
        its zero variance made every weight infinite."""
        rows = cls(
            sum_r=np.concatenate([p.sum_r for p in pieces]),
            sum_l=np.concatenate([p.sum_l for p in pieces]),
            abs_r=np.concatenate([p.abs_r for p in pieces]),
            abs_l=np.concatenate([p.abs_l for p in pieces]),
            target=np.concatenate([p.target for p in pieces]),
            trip=np.concatenate([np.full(len(p.target), i) for i, p in enumerate(pieces)]),
        )
        moved = rows.abs_r + rows.abs_l > 0.0
        if moved.all():
            return rows
        return cls(*(getattr(rows, f)[moved] for f in cls.__dataclass_fields__))


def _u(E_d: float, E_b: float, scale: float) -> tuple[float, float]:
    c_r, c_l = SystematicError(E_d=E_d, E_b=E_b, scale=scale).wheel_factors()
    return c_r / E_b, c_l / E_b


def _variance(rows: _Rows, u_r: float, u_l: float, b: float, ratio: float) -> np.ndarray:
    """Per-row heading variance per unit mean coefficient ``(k_r + k_l) / 2``."""
    w_r, w_l = 2.0 * ratio / (1.0 + ratio), 2.0 / (1.0 + ratio)
    return (u_r**2 * w_r * rows.abs_r + u_l**2 * w_l * rows.abs_l) / b**2


def _linear_start(rows: _Rows, b: float, scale: float, ratio: float) -> tuple[float, float]:
    """Closed-form weighted least squares in ``(u_R, u_L)``, mapped to ``(E_d, E_b)``."""
    v = _variance(rows, 1.0, 1.0, b, ratio)
    w = 1.0 / np.sqrt(v)
    a = np.stack([rows.sum_r / b, -rows.sum_l / b], axis=1) * w[:, None]
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(rows.target))):
        raise CalibrationError("pc_method: the heading rows are not finite")
    try:
        (u_r, u_l), *_ = np.linalg.lstsq(a, rows.target * w, rcond=None)
    except np.linalg.LinAlgError as exc:
        raise CalibrationError(f"pc_method: the heading rows have no solution ({exc})") from exc
    if not (u_r > 0 and u_l > 0):
        raise CalibrationError(
            f"pc_method: the heading data give no positive wheel factors (u_R={u_r:.3g}, "
            f"u_L={u_l:.3g}); are the encoder columns (right, left) swapped?"
        )
    E_d = u_r / u_l
    c_r, _ = SystematicError(E_d=E_d, scale=scale).wheel_factors()
    return float(E_d), float(c_r / u_r)


def _heading_residuals(
    params: np.ndarray, rows: _Rows, b: float, scale: float, sd: np.ndarray
) -> np.ndarray:
    u_r, u_l = _u(float(params[0]), float(params[1]), scale)
    theta = (u_r * rows.sum_r - u_l * rows.sum_l) / b
    return (theta - rows.target) / sd


def pc_method(
    round_trips: Sequence[RoundTrip | tuple[np.ndarray, np.ndarray]],
    wheelbase_nominal: float,
    *,
    scale: float = 1.0,
    k_ratio: float = 1.0,
    pieces: int = 8,
    shape_weight: float = 0.0,
    rows_mode: str = "pieces",
    min_round_trips: int = 3,
    outlier_p: float = 1e-9,
    end_margin: float = 0.0,
) -> PCResult:
    """Estimate E_d, E_b and the random-error coefficients from edges driven out and back.

    Parameters
    ----------
    round_trips
        :class:`RoundTrip` objects or ``(forward, backward)`` encoder pairs, ``(N, 2)`` right,
        left, nominal metres; turns as documented in :mod:`hsslam.calibrate.roundtrip`.
    wheelbase_nominal
        The wheelbase the odometry integrates with (metres).
    scale
        The overall distance scale to assume (unobservable here; see the module docstring).
    k_ratio
        Assumed ``k_R / k_L`` (only the sum is observable).
    pieces
        Mirror-matched pieces per drive (more degrees of freedom for the random-error fit;
        cuts that would straddle a turn are skipped).
    shape_weight
        Weight of the optional rigid-fit shape term (0: off).
    rows_mode
        ``"pieces"`` (default): reversal and mirror-matched drive pieces as separate rows;
        ``"loop"``: one row per round trip, the whole-loop heading closure (for comparison).
    min_round_trips
        Fewer round trips raise.
    outlier_p
        A round trip whose heading-closure chi-square (with a robust noise level) has a p-value
        below this raises: its forward and backward runs are not of the same edge.
    end_margin
        Metres; > 0 for a robot that stops off the meet points: the manoeuvre within this of
        the far end is the reversal, the stretch next to the start is left out
        (:mod:`hsslam.calibrate.roundtrip`).

    Returns
    -------
    PCResult

    Raises
    ------
    CalibrationError
        Bad arrays (empty, NaN, wrong shape), too few round trips, a backward run without a
        reversal, or forward and backward runs that are not of the same edge. The message names
        the round trip index and the field; a fault of one round trip is a
        :class:`~hsslam.errors.RoundTripError` whose ``index`` names it (drop it and call
        again, as :class:`hsslam.slam.calibration.CalibrationSchedule` does).
    """
    if not (np.isfinite(wheelbase_nominal) and wheelbase_nominal > 0):
        raise CalibrationError(
            f"pc_method: 'wheelbase_nominal' must be positive, got {wheelbase_nominal}"
        )
    if not (np.isfinite(k_ratio) and k_ratio > 0):
        raise CalibrationError(f"pc_method: 'k_ratio' must be positive, got {k_ratio}")
    trips = as_round_trips(round_trips)
    if len(trips) < min_round_trips:
        raise CalibrationError(
            f"pc_method: 'round_trips' has {len(trips)} round trips, need at least {min_round_trips}"
        )
    b = float(wheelbase_nominal)
    if rows_mode not in ("pieces", "loop"):
        raise CalibrationError(
            f"pc_method: 'rows_mode' must be 'pieces' or 'loop', got {rows_mode!r}"
        )
    per_trip = [heading_pieces(t, i, b, pieces, end_margin=end_margin) for i, t in enumerate(trips)]
    if rows_mode == "loop":
        per_trip = [p.collapsed() for p in per_trip]
    rows = _Rows.stack(per_trip)

    E_d0, E_b0 = _linear_start(rows, b, scale, k_ratio)
    sd = np.sqrt(_variance(rows, *_u(E_d0, E_b0, scale), b, k_ratio))
    drives = []
    if shape_weight > 0:
        for i, t in enumerate(trips):
            fwd, _, bwd = split_round_trip(t, i, b, end_margin=end_margin)
            drives.append((fwd, bwd))

    def residuals(params: np.ndarray) -> np.ndarray:
        r = _heading_residuals(params, rows, b, scale, sd)
        if shape_weight > 0:
            r = np.concatenate([r, shape_weight * shape_residuals(params, drives, b, scale)])
        return r

    fit = optimize.least_squares(residuals, x0=[E_d0, E_b0], x_scale=[1e-3, 1e-3], xtol=1e-14)
    E_d, E_b = (float(v) for v in fit.x)
    e = _heading_residuals(fit.x, rows, b, scale, sd)
    n_rows = len(e)
    dof = max(n_rows - 2, 1)
    k_mean = float(np.sum(e**2) / dof)
    if len(trips) >= 3:  # a robust noise level needs a few round trips to compare
        _check_outliers(e, rows.trip, outlier_p)

    jac = fit.jac[:n_rows] if shape_weight > 0 else fit.jac
    try:
        cov = k_mean * np.linalg.inv(jac.T @ jac)
        E_d_se, E_b_se = (float(np.sqrt(max(c, 0.0))) for c in np.diag(cov))
    except np.linalg.LinAlgError:
        E_d_se = E_b_se = float("inf")
    k_se = k_mean * np.sqrt(2.0 / dof)
    w_r, w_l = 2.0 * k_ratio / (1.0 + k_ratio), 2.0 / (1.0 + k_ratio)
    chi2 = np.bincount(rows.trip, weights=e**2, minlength=len(trips)) / max(k_mean, _K_FLOOR)
    logger.debug(
        "pc_method: %d round trips, %d rows: E_d %.5f +- %.1g, E_b %.5f +- %.1g, k %.3g m",
        len(trips),
        n_rows,
        E_d,
        E_d_se,
        E_b,
        E_b_se,
        k_mean,
    )
    return PCResult(
        E_d=E_d,
        E_b=E_b,
        scale=float(scale),
        E_d_se=E_d_se,
        E_b_se=E_b_se,
        k_r=w_r * k_mean,
        k_l=w_l * k_mean,
        k_r_se=w_r * k_se,
        k_l_se=w_l * k_se,
        k_ratio=float(k_ratio),
        n_round_trips=len(trips),
        n_rows=n_rows,
        driven_length=float(sum(p.forward_length + p.backward_length for p in per_trip)),
        trip_chi2=chi2,
        trip_rows=np.bincount(rows.trip, minlength=len(trips)),
    )


def _check_outliers(e: np.ndarray, trip: np.ndarray, outlier_p: float) -> None:
    """Raise for a round trip whose closure is impossible under a robust noise level."""
    k_robust = max(float(np.median(e**2)) / stats.chi2.median(1), _K_FLOOR)
    chi2 = np.bincount(trip, weights=e**2) / k_robust
    dof = np.bincount(trip)
    p = stats.chi2.sf(chi2, dof)
    worst = int(np.argmin(p))
    if p[worst] < outlier_p:
        raise RoundTripError(
            f"round trip {worst}: fields 'forward' and 'backward' do not retrace the same edge: "
            f"heading-closure chi-square {chi2[worst]:.3g} on {dof[worst]} rows "
            f"(p = {p[worst]:.1e})",
            worst,
            "outlier",
        )


def recalibrate(
    traversal_encoders: np.ndarray, result: PCResult, wheelbase_nominal: float
) -> tuple[np.ndarray, np.ndarray]:
    """Re-integrate one past traversal with the calibrated parameters.

    Parameters
    ----------
    traversal_encoders
        ``(N, 2)`` raw encoder distances (right, left; nominal metres), turns included, as in
        :attr:`hsslam.robot.records.Traversal.encoders`.
    result
        The calibration.
    wheelbase_nominal
        Nominal wheelbase (metres); the corrected one is ``result.E_b * wheelbase_nominal``.

    Returns
    -------
    odometry
        ``(3,)`` arrival pose ``(dx, dy, dtheta)`` in the departure frame (metres, radians).
    covariance
        ``(3, 3)`` first-order covariance with the estimated ``k_r``, ``k_l``. The encoder noise
        has variance ``k |m|``; in actual wheel distance ``d = c m`` that is ``c k |d|``.
    """
    enc = np.asarray(traversal_encoders, dtype=float)
    if enc.ndim != 2 or enc.shape[1] != 2 or enc.shape[0] == 0:
        raise CalibrationError(f"recalibrate: 'traversal_encoders' must be (N, 2), got {enc.shape}")
    if not np.isfinite(enc).all():
        raise CalibrationError("recalibrate: 'traversal_encoders' has non-finite values")
    sys_err = result.systematic
    d_r, d_l = sys_err.encoder_to_actual(enc[:, 0], enc[:, 1])
    c_r, c_l = sys_err.wheel_factors()
    b = result.E_b * wheelbase_nominal
    return propagate(d_r, d_l, b, result.k_r * c_r, result.k_l * c_l)
