"""Robot parameters, and the odometry-uncertainty preset ``u``.

Odometry uncertainty ``u`` (the paper's "20 % odometry uncertainty", DESIGN.md "Modelling
decisions"): the random wheel error follows Chong and Kleeman (variance ``k |ds|`` on each
wheel, ``k_r = k_l = k``), and :meth:`RobotParams.from_uncertainty` chooses ``k`` so that the
1-sigma end-point position error ``sqrt(trace(cov[:2, :2]))`` of a traversal of the world's
median edge length is ``u`` times that length.

How ``k`` is calibrated (a decision recorded here): numerically, on the world's own
median-length edges. The edges whose length lies within 10 % of the median (at least the three
closest to it) are each driven from their start node, the robot already facing the edge (no
turn in place first: a turn of up to pi adds under 1 % to the position variance of a
100 m-scale edge with a 0.5 m wheelbase), with the simulator's step length. Their covariance
(see :mod:`hsslam.robot.covariance`: first-order propagation plus the second-order
heading-curvature term, which is ``k**2``-proportional) is ``a_e k + c_e k**2`` in trace, and
``k`` solves ``mean_e((a_e k + c_e k**2) / L_e**2) = u**2``. A straight edge would give the
closed form ``sigma_pos**2 = k s / 2 + 2 k s**3 / (3 b**2)`` at first order; real edges wobble
and bend, which lowers the lateral error a little, so calibrating on them keeps the preset true
where it is checked. ``u = 0`` gives ``k = 0``: no random error; the covariance is then the
floor (``cov_floor``) alone so that it stays invertible.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from hsslam.errors import RobotError
from hsslam.robot.faults import PerceptionFaults, first_unknown_field
from hsslam.robot.kinematics import SystematicError, wheels_along_polyline

#: The odometry uncertainty ``u`` a simulated robot may have: ``0 <= u < 1``. At ``u = 1`` the
#: 1-sigma end-point error of a median edge is as long as the edge itself: odometry no longer
#: tells the end of an edge from its neighbours', and the first-order covariance the SLAM
#: propagates is meaningless long before that (the paper's hardest setting is 0.2).
UNCERTAINTY_MAX = 1.0

#: The true systematic error a simulated robot may have: ``E_d`` (diameter ratio) and ``E_b``
#: (wheelbase factor) each within ``[1 / 2, 2]``. Real robots are within a few per cent
#: (UMBmark measures E_d within 1 % and E_b within 5 %); a factor of two either way is a wheel
#: of twice the other's diameter, kept so that the calibration can be stress-tested. Inside
#: the box a run never crashes: where the PC-method cannot use the robot's come-backs (their
#: turn reads ``pi E_b (1 + E_d)**2 / (4 E_d)``, outside ``(pi / 2, 3 pi / 2)`` from about
#: ``E_b = 1.5``) it drops them and the run goes on uncalibrated
#: (:mod:`hsslam.slam.calibration`).
SYSTEMATIC_BOUNDS = (0.5, 2.0)


def check_uncertainty(u: Any, field: str = "robot params: field 'u'") -> float:
    """``u`` as a float, or :class:`RobotError` (``FIELD: VALUE: why``) when it is not a
    number in ``[0, UNCERTAINTY_MAX)`` (see :data:`UNCERTAINTY_MAX`)."""
    if isinstance(u, bool) or not isinstance(u, int | float) or not math.isfinite(u):
        raise RobotError(f"{field}: {u!r}: must be a finite number")
    if not 0 <= u < UNCERTAINTY_MAX:
        raise RobotError(
            f"{field}: {u!r}: must be in [0, {UNCERTAINTY_MAX:g}) (at 1 the 1-sigma end "
            f"error of a median edge is as long as the edge)"
        )
    return float(u)


#: Seeds are what ``numpy.random.SeedSequence`` takes: integers in [0, 2**128) (it refuses a
#: negative one; far larger ones are only slower to hash).
SEED_MAX = 2**128


def check_seed(seed: Any, field: str = "robot params: field 'seed'") -> int:
    """``seed`` as an int, or :class:`RobotError` (``FIELD: VALUE: why``) when it is not an
    integer in ``[0, SEED_MAX)``."""
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise RobotError(f"{field}: {str(seed)[:40]!r}: must be an integer")
    if not 0 <= seed < SEED_MAX:
        raise RobotError(f"{field}: {str(seed)[:40]}: must be an integer in [0, 2**128)")
    return seed


def check_systematic(
    values: Any, field: str = "robot params: field 'systematic'"
) -> tuple[float, float]:
    """``(E_d, E_b)`` as floats, or :class:`RobotError` naming ``field`` when they are not two
    numbers within :data:`SYSTEMATIC_BOUNDS`."""
    low, high = SYSTEMATIC_BOUNDS
    pair = tuple(values) if isinstance(values, tuple | list) else ()
    ok = len(pair) == 2 and all(
        not isinstance(v, bool) and isinstance(v, int | float) and low <= v <= high for v in pair
    )
    if not ok:
        shown = repr(values)[:60]
        raise RobotError(
            f"{field}: {shown}: must be E_d,E_b each in [{low:g}, {high:g}] (a factor 2 "
            f"either way is far beyond any real wheel or wheelbase error)"
        )
    return float(pair[0]), float(pair[1])


def _positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RobotError(f"robot params: field '{name}' must be a finite number, got {value!r}")
    if value <= 0:
        raise RobotError(f"robot params: field '{name}' must be positive, got {value!r}")


def _non_negative(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RobotError(f"robot params: field '{name}' must be a finite number, got {value!r}")
    if value < 0:
        raise RobotError(f"robot params: field '{name}' must not be negative, got {value!r}")


@dataclass(frozen=True)
class RobotParams:
    """A differential-drive robot with wheel odometry and a range sensor.

    Attributes
    ----------
    wheelbase
        Nominal distance between the wheels (metres); the odometry integrates with it.
    wheel_radius
        Nominal wheel radius (metres); informational (encoders report metres here).
    k_r, k_l
        Chong-Kleeman random-error coefficients (metres): each step's wheel distance has
        variance ``k |ds|`` (metres squared).
    systematic
        The robot's TRUE systematic error (E_d, E_b, scale); the SLAM does not know it.
    step
        Longest straight simulation step (metres) along an edge.
    n_beams
        Range-scan beams over 2 pi.
    max_range
        Range-sensor reach (metres); no return within it reads ``inf``.
    range_sigma
        Gaussian range noise (metres, 1-sigma).
    angle_sigma
        Gaussian noise on each observed edge direction (radians, 1-sigma).
    second_order
        Add the second-order heading-curvature term to the traversal covariance (see
        :mod:`hsslam.robot.covariance`); without it the covariance of a long edge is far too
        small along the track.
    cov_floor
        ``(sigma_xy, sigma_theta)`` (metres, radians) added in quadrature to the covariance
        diagonal so that it is invertible even with ``k = 0``.
    speed_m_s
        The robot's driving speed (metres per second) that turns distance into simulated
        time: the simulator has no clock, so a pose's time stamp (``trajectory.tum``,
        ``trajectory_gt.tum``) is the distance its centre has truly driven since the start
        divided by this speed. 1 m/s by default, a walking-pace ground robot; it changes no
        estimate, only the time axis of exports. Logs written before it existed read with
        the default.
    faults
        The robot's perception faults (:class:`~hsslam.robot.faults.PerceptionFaults`:
        missed and spurious nodes, degree errors, stop jitter, clutter), all off by default;
        the SLAM is not told them. Logs written before they existed read with none.
    """

    wheelbase: float = 0.5
    wheel_radius: float = 0.1
    k_r: float = 0.0
    k_l: float = 0.0
    systematic: SystematicError = field(default_factory=SystematicError)
    step: float = 1.0
    n_beams: int = 360
    max_range: float = 80.0
    range_sigma: float = 0.05
    angle_sigma: float = 0.02
    second_order: bool = True
    cov_floor: tuple[float, float] = (1e-3, 1e-5)
    speed_m_s: float = 1.0
    faults: PerceptionFaults = field(default_factory=PerceptionFaults)

    def __post_init__(self) -> None:
        for name in ("wheelbase", "wheel_radius", "step", "max_range", "speed_m_s"):
            _positive(name, getattr(self, name))
        for name in ("k_r", "k_l", "range_sigma", "angle_sigma"):
            _non_negative(name, getattr(self, name))
        if isinstance(self.n_beams, bool) or not isinstance(self.n_beams, int | np.integer):
            raise RobotError(
                f"robot params: field 'n_beams' must be an integer, got {self.n_beams!r}"
            )
        if self.n_beams < 1:
            raise RobotError(
                f"robot params: field 'n_beams' must be at least 1, got {self.n_beams}"
            )
        if not isinstance(self.systematic, SystematicError):
            raise RobotError(
                f"robot params: field 'systematic' must be a SystematicError, got {self.systematic!r}"
            )
        if not isinstance(self.faults, PerceptionFaults):
            raise RobotError(
                f"robot params: field 'faults' must be PerceptionFaults, got {self.faults!r:.60}"
            )
        floor = tuple(self.cov_floor)
        if len(floor) != 2:
            raise RobotError(f"robot params: field 'cov_floor' must be 2 numbers, got {floor!r}")
        for value in floor:
            _positive("cov_floor", value)
        object.__setattr__(self, "cov_floor", tuple(float(v) for v in floor))
        object.__setattr__(self, "n_beams", int(self.n_beams))

    # --- serialisation ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (for the run-log header)."""
        out = asdict(self)
        out["systematic"] = asdict(self.systematic)
        out["cov_floor"] = list(self.cov_floor)
        out["faults"] = self.faults.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RobotParams:
        """Inverse of :meth:`to_dict`; unknown or malformed fields raise :class:`RobotError`."""
        if not isinstance(data, dict):
            raise RobotError(f"robot params: expected a mapping, got {type(data).__name__}")
        unknown = first_unknown_field(cls, data)
        if unknown is not None:
            raise RobotError(f"robot params: unknown field '{unknown}'")
        kwargs = dict(data)
        if "systematic" in kwargs:
            sys_data = kwargs["systematic"]
            if not isinstance(sys_data, dict):
                raise RobotError(
                    f"robot params: field 'systematic' must be a mapping, got {sys_data!r}"
                )
            try:
                kwargs["systematic"] = SystematicError(**sys_data)
            except TypeError as exc:
                raise RobotError(f"robot params: field 'systematic': {exc}") from None
        if "cov_floor" in kwargs:
            kwargs["cov_floor"] = tuple(kwargs["cov_floor"])
        if "faults" in kwargs:
            kwargs["faults"] = PerceptionFaults.from_dict(kwargs["faults"])
        return cls(**kwargs)

    # --- the u preset --------------------------------------------------------------------
    @classmethod
    def from_uncertainty(
        cls,
        u: float,
        gvg: Any,
        systematic: tuple[float, float] | tuple[float, float, float] | SystematicError = (1.0, 1.0),
        **kw: Any,
    ) -> RobotParams:
        """Parameters with ``k_r = k_l = k`` set from the odometry uncertainty ``u``.

        Parameters
        ----------
        u
            Odometry uncertainty (dimensionless, >= 0): the 1-sigma end-point position error
            of a median-length traversal as a fraction of its length (0.2 is the paper's 20 %).
        gvg
            The world's :class:`hsslam.gvg.graph.GVG` (k is calibrated on its median-length
            edges, see the module docstring), or a length in metres (a straight traversal of
            that length).
        systematic
            The robot's true ``(E_d, E_b)`` or ``(E_d, E_b, scale)``, or a ``SystematicError``.
        **kw
            Other :class:`RobotParams` fields (``k_r``/``k_l`` are not allowed here).
        """
        if isinstance(u, bool) or not isinstance(u, int | float) or not math.isfinite(u):
            raise RobotError(f"robot params: field 'u' must be a finite number, got {u!r}")
        if u < 0:
            raise RobotError(f"robot params: field 'u' must not be negative, got {u!r}")
        check_uncertainty(u)
        if "k_r" in kw or "k_l" in kw:
            raise RobotError("robot params: from_uncertainty sets 'k_r'/'k_l'; do not pass them")
        if not isinstance(systematic, SystematicError):
            values = tuple(systematic)
            if len(values) not in (2, 3):
                raise RobotError(
                    f"robot params: field 'systematic' must be (E_d, E_b[, scale]), got {values!r}"
                )
            systematic = SystematicError(*values)
        base = cls(systematic=systematic, **kw)
        k = calibrate_k(u, _calibration_paths(gvg), base) if u > 0 else 0.0
        return cls(k_r=k, k_l=k, systematic=systematic, **kw)


def _calibration_paths(gvg: Any) -> list[np.ndarray]:
    """Polylines of the median-length edges (or one straight line of the given length)."""
    if isinstance(gvg, int | float) and not isinstance(gvg, bool):
        _positive("length", gvg)
        return [np.array([[0.0, 0.0], [float(gvg), 0.0]])]
    try:
        edges = gvg.edges
        median = gvg.median_edge_length()
    except AttributeError:
        raise RobotError(
            f"robot params: 'gvg' must be a GVG or a length in metres, got {type(gvg).__name__}"
        ) from None
    lengths = np.array([e.length for e in edges])
    order = np.argsort(np.abs(lengths - median), kind="stable")
    band = [i for i in order if abs(lengths[i] - median) <= 0.1 * median]
    chosen = band if len(band) >= 3 else list(order[:3])
    return [edges[i].polyline for i in chosen]


def calibrate_k(u: float, polylines: list[np.ndarray], params: RobotParams) -> float:
    """The ``k`` (metres) for which the mean of ``trace(cov_xy) / L**2`` over the given
    polylines (world metres, each driven facing its first segment) equals ``u**2``."""
    from hsslam.robot.covariance import odometry_covariance

    a_terms, c_terms = [], []
    for poly in polylines:
        seg = np.diff(poly, axis=0)
        length = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
        if length <= 0:
            continue
        heading = float(np.arctan2(seg[0, 1], seg[0, 0]))
        ds_r, ds_l, _ = wheels_along_polyline(poly, params.wheelbase, heading, params.step)
        # trace(k) = a k + c k^2: the first-order part is linear in k, the second-order
        # heading-curvature part quadratic, so two evaluations pin both down.
        t1 = _trace_xy(odometry_covariance(ds_r, ds_l, params.wheelbase, 1.0, 1.0, False)[1])
        t2 = _trace_xy(odometry_covariance(ds_r, ds_l, params.wheelbase, 1.0, 1.0, True)[1]) - t1
        a_terms.append(t1 / length**2)
        c_terms.append((t2 if params.second_order else 0.0) / length**2)
    if not a_terms:
        raise RobotError("robot params: no edge of positive length to calibrate 'u' on")
    a, c = float(np.mean(a_terms)), float(np.mean(c_terms))
    target = u * u
    if c <= 0:
        return target / a
    return (-a + math.sqrt(a * a + 4 * c * target)) / (2 * c)


def _trace_xy(cov: np.ndarray) -> float:
    return float(cov[0, 0] + cov[1, 1])
