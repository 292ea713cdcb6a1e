"""Immutable records that the pose graph hands out: factors and gate results."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class FactorKind(StrEnum):
    """What a factor constrains."""

    PRIOR = "prior"  #: an absolute pose of one node in the world frame
    BETWEEN = "between"  #: the pose of node ``j`` in the frame of node ``i``


@dataclass(frozen=True)
class FactorRecord:
    """One factor of the pose graph, as the caller gave it.

    Attributes
    ----------
    handle
        Stable integer handle of the factor (kept across :meth:`PoseGraph.optimize`).
    kind
        Prior or between factor.
    i
        For a prior, the node; for a between factor, the node whose frame ``measurement``
        is expressed in.
    j
        The second node of a between factor; ``None`` for a prior.
    measurement
        ``(x, y, theta)`` in metres and radians: a prior's world pose of ``i``, or the pose of
        ``j`` in the frame of ``i`` (theta normalised to (-pi, pi]).
    covariance
        3x3 covariance of ``measurement`` in the tangent space (x, y, theta) of the
        measured pose, right-perturbation convention of gtsam. Read-only.
    """

    handle: int
    kind: FactorKind
    i: int
    j: int | None
    measurement: tuple[float, float, float]
    covariance: np.ndarray

    @property
    def nodes(self) -> tuple[int, ...]:
        """The nodes this factor touches."""
        return (self.i,) if self.j is None else (self.i, self.j)


@dataclass(frozen=True)
class GateResult:
    """Outcome of a Mahalanobis gate on a hypothesised relative pose.

    Attributes
    ----------
    d2
        Squared Mahalanobis distance of the innovation (dimensionless).
    p_value
        Probability that a chi-square variable with ``dof`` degrees of freedom exceeds ``d2``.
    dof
        Degrees of freedom (3 for a Pose2).
    innovation
        ``Logmap(z^-1 * pred)`` as (x, y, theta), metres and radians, in the frame of the
        measured pose.
    innovation_covariance
        ``S = H J H^T + R`` (3x3).
    """

    d2: float
    p_value: float
    dof: int
    innovation: np.ndarray
    innovation_covariance: np.ndarray
