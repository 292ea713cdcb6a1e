"""Mahalanobis gate of a measured relative pose against two estimated poses.

Used by the data-association stage: the question is whether the measured displacement ``z``
from node ``i`` to a candidate node ``j`` agrees with the current estimates of both, given
their joint uncertainty and the measurement's.
"""

from __future__ import annotations

import gtsam
import numpy as np
from scipy.special import chdtrc

from hsslam.backend.records import GateResult


def chi2_sf(x: float, dof: float) -> float:
    """Chi-square survival function ``P(X > x)`` with ``dof`` degrees of freedom.

    The same number as ``scipy.stats.chi2.sf(x, dof)`` (which calls the same special
    function, bit for bit) without its argument handling, which costs about 30 times the
    function itself and was a visible share of an association's odometry test. ``x < 0``
    gives 1, NaN gives NaN, as there.
    """
    if x < 0.0:
        return 1.0
    return float(chdtrc(dof, x))


def mahalanobis_gate(
    xi: gtsam.Pose2,
    xj: gtsam.Pose2,
    joint_cov: np.ndarray,
    z: gtsam.Pose2,
    z_cov: np.ndarray,
) -> GateResult:
    """Squared Mahalanobis distance between a measured and a predicted relative pose.

    Parameters
    ----------
    xi, xj
        Estimated world poses of the two nodes (metres, radians).
    joint_cov
        6x6 joint covariance of (xi, xj), each block in that pose's own body frame, as
        ``ISAM2.jointMarginalCovariance`` returns it.
    z
        Measured pose of ``j`` in the frame of ``i``.
    z_cov
        3x3 covariance of ``z`` in its own tangent space.

    Returns
    -------
    GateResult
        ``d2 = e^T S^-1 e`` with ``e = Logmap(z^-1 * between(xi, xj))`` and
        ``S = H J H^T + R``, ``H = [dpred/dxi, dpred/dxj]``; p-value from chi-square(3).

    Notes
    -----
    The Jacobian of ``Logmap`` at ``e`` is taken as the identity, which is exact at ``e = 0``
    and accurate to second order in ``|e|`` (the regime where a gate matters).
    """
    h1 = np.zeros((3, 3), order="F")
    h2 = np.zeros((3, 3), order="F")
    pred = xi.between(xj, h1, h2)
    e = np.asarray(gtsam.Pose2.Logmap(z.between(pred)), dtype=float)
    h = np.hstack([h1, h2])
    s = h @ joint_cov @ h.T + z_cov
    s = 0.5 * (s + s.T)
    d2 = float(e @ np.linalg.solve(s, e))
    return GateResult(
        d2=d2,
        p_value=chi2_sf(d2, 3),
        dof=3,
        innovation=e,
        innovation_covariance=s,
    )
