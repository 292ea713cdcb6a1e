"""Input checks for the pose graph, run before anything reaches gtsam.

Every check raises :class:`~hsslam.errors.BackendError` with a one-line message naming the
field and the offending value, so that a bad call leaves the graph untouched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Integral, Real

import gtsam
import numpy as np

from hsslam.errors import BackendError

# gtsam keys are uint64; staying below 2**63 keeps them exact in numpy int64 arrays too.
_MAX_NODE = 2**63 - 1
# Relative tolerance of the symmetry check: covariances computed in floating point
# (J P J^T) are symmetric only to rounding.
_SYMMETRY_RTOL = 1e-9

PoseLike = gtsam.Pose2 | Sequence[float] | np.ndarray


def as_node(value: object, field: str) -> int:
    """Return ``value`` as a node id (a non-negative integer), or raise BackendError."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise BackendError(f"{field}: node id must be a non-negative integer, got {value!r}")
    node = int(value)
    if not 0 <= node <= _MAX_NODE:
        raise BackendError(f"{field}: node id must be in [0, 2**63), got {node}")
    return node


def as_pose2(value: object, field: str) -> gtsam.Pose2:
    """Return ``value`` as a finite ``gtsam.Pose2``.

    Parameters
    ----------
    value
        A ``gtsam.Pose2`` or a sequence ``(x, y, theta)`` in metres and radians.
    field
        Name used in the error message.
    """
    if isinstance(value, gtsam.Pose2):
        xyt = (value.x(), value.y(), value.theta())
    else:
        if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
            raise BackendError(
                f"{field}: expected a gtsam.Pose2 or (x, y, theta), got {type(value).__name__}"
            )
        if len(value) != 3:
            raise BackendError(f"{field}: expected 3 numbers (x, y, theta), got {len(value)}")
        for item in value:
            if isinstance(item, bool) or not isinstance(item, Real):
                raise BackendError(f"{field}: expected real numbers, got {item!r}")
        xyt = tuple(float(item) for item in value)
    if not all(math.isfinite(c) for c in xyt):
        raise BackendError(f"{field}: pose must be finite, got (x, y, theta) = {xyt}")
    return gtsam.Pose2(*xyt)


def as_covariance(value: object, field: str) -> np.ndarray:
    """Return ``value`` as a symmetric positive definite 3x3 float array (a fresh copy).

    The units are those of the pose tangent (x, y, theta): m^2, m^2, rad^2 on the diagonal.
    The result is exactly symmetrised, since gtsam takes the matrix as given.
    """
    try:
        cov = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BackendError(f"{field}: covariance is not a numeric array ({exc})") from None
    if cov.shape != (3, 3):
        raise BackendError(f"{field}: covariance must have shape (3, 3), got {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise BackendError(f"{field}: covariance must be finite, got {cov.tolist()}")
    scale = max(float(np.max(np.abs(cov))), np.finfo(float).tiny)
    asym = float(np.max(np.abs(cov - cov.T)))
    if asym > _SYMMETRY_RTOL * scale:
        raise BackendError(f"{field}: covariance is not symmetric (max |C - C^T| = {asym:.3g})")
    cov = 0.5 * (cov + cov.T)
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(cov)
        raise BackendError(
            f"{field}: covariance is not positive definite (eigenvalues {eig.tolist()})"
        ) from None
    return cov
