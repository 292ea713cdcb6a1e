"""MLDA's odometry test: does the measured traversal agree with the map's estimate?

The test is the backend's Mahalanobis gate (:func:`hsslam.backend.mahalanobis_gate`): with
``z`` the measured pose of candidate node ``j``'s frame in departure node ``i``'s frame and
``R`` its local covariance, ``e = Logmap(z^-1 * x_i^-1 x_j)``, ``S = H J H^T + R`` (``J`` the
6x6 joint marginal of ``x_i, x_j``), ``d2 = e^T S^-1 e`` and the p-value is the chi-square(3)
survival function of ``d2``. This module adds the self-loop case (``i == j``, where the
prediction is the identity with no uncertainty) and the :class:`OdometryTest` protocol that
:func:`hsslam.associate.mlda` consumes, with its implementation over the pose graph
(:class:`GraphOdometryTest`, closed over one traversal) and an adapter for plain functions.

One gate, in layers that each add one thing: :func:`hsslam.backend.mahalanobis_gate` computes
it from two estimates and a joint marginal (the only implementation);
:meth:`PoseGraph.mahalanobis_gate` asks the graph for that marginal; :func:`odometry_gate` adds
the self-loop and a marginal prefetched for many candidates; :meth:`GraphOdometryTest.gate`
(what the SLAM calls, through MLDA and for known moves) builds ``z`` and ``R`` from the
traversal and an alignment.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import gtsam
import numpy as np

from hsslam.associate.records import Alignment
from hsslam.backend import PoseGraph, mahalanobis_gate
from hsslam.backend.gate import chi2_sf
from hsslam.backend.records import GateResult
from hsslam.geometry import node_measurement


class OdometryTest(Protocol):
    """What MLDA's odometry layer calls, for one traversal.

    ``prefetch(nodes)`` is called once per MLDA call, with the sorted distinct nodes of every
    hypothesis the deterministic layer kept, before any test (and not at all when it kept
    none): :class:`GraphOdometryTest` fetches all their joint marginals in one query there.
    ``test(node, alignment)`` gives ``(d2, p_value, log_likelihood)``: the squared
    Mahalanobis distance, its chi-square(3) p-value and the log density of the innovation
    (for the new-place test and for scoring map hypotheses; NaN when the test has none).
    :class:`FunctionOdometryTest` makes one of a plain function.
    """

    def prefetch(self, nodes: Sequence[int], /) -> None: ...

    def __call__(self, node: int, alignment: Alignment, /) -> tuple[float, float, float]: ...


@dataclass(frozen=True)
class FunctionOdometryTest:
    """An :class:`OdometryTest` of a function ``fn(node, alignment) -> (d2, p_value)`` or
    ``(d2, p_value, log_likelihood)`` (tests, analyses): nothing to prefetch, and a
    log-likelihood the function does not give is NaN."""

    fn: Callable[[int, Alignment], Sequence[float]]

    def prefetch(self, nodes: Sequence[int], /) -> None:
        """Nothing to fetch ahead."""

    def __call__(self, node: int, alignment: Alignment, /) -> tuple[float, float, float]:
        result = self.fn(node, alignment)
        loglik = float(result[2]) if len(result) > 2 else math.nan
        return float(result[0]), float(result[1]), loglik


def odometry_gate(
    graph: PoseGraph,
    i: int,
    j: int,
    z: gtsam.Pose2,
    cov: np.ndarray,
    joint: np.ndarray | None = None,
) -> GateResult:
    """The Mahalanobis gate of ``z`` against the graph, with the innovation and its covariance.

    Parameters
    ----------
    graph
        The pose graph (read only).
    i, j
        Departure node and candidate node ids.
    z
        Measured pose of ``j``'s frame in ``i``'s frame (metres, radians).
    cov
        3x3 covariance of ``z`` in gtsam's local convention (see
        :func:`hsslam.geometry.relative_measurement`).
    joint
        The 6x6 joint marginal of ``(x_i, x_j)`` if already at hand (e.g. from
        :meth:`PoseGraph.joint_marginals` for all candidates at once); by default the graph
        is asked for it.
    """
    if i == j:
        # A self-loop edge: x_i^-1 x_i is the identity whatever the estimate.
        r = np.asarray(cov, dtype=float)
        e = np.asarray(gtsam.Pose2.Logmap(z.inverse()), dtype=float)
        d2 = float(e @ np.linalg.solve(r, e))
        return GateResult(
            d2=d2, p_value=chi2_sf(d2, 3), dof=3, innovation=e, innovation_covariance=r
        )
    if joint is None:
        return graph.mahalanobis_gate(i, j, z, cov)
    return mahalanobis_gate(graph.estimate(i), graph.estimate(j), joint, z, cov)


@dataclass(frozen=True, eq=False)
class GraphOdometryTest:
    """The odometry test of one traversal against every candidate, over a ``PoseGraph``: the
    one implementation of the gate that the SLAM and the analysis share.

    Attributes
    ----------
    graph
        The pose graph (never modified).
    depart_node
        Map node the traversal left from.
    depart_heading
        Robot heading in that node's frame when it left (radians).
    odometry, covariance
        The traversal's relative pose ``(dx, dy, dtheta)`` (metres, radians; departure
        frame) and its 3x3 covariance in gtsam's local convention, as
        :meth:`hsslam.odometry.OdometryModel.relative_pose` gives them (a record's additive
        ``Traversal.covariance`` goes through :func:`hsslam.geometry.additive_to_local`).
    depart_heading_var, arrive_heading_var
        Variances (rad^2) of the departure heading and of an alignment's fitted heading.

    Calling it with ``(candidate, alignment)`` returns ``(d2, p_value, log_likelihood)``.
    :meth:`prefetch` asks the graph once for the joint marginals of the departure node with
    every candidate (same decisions as pair queries: they agree to ~1e-12 relative).
    """

    graph: PoseGraph
    depart_node: int
    depart_heading: float
    odometry: np.ndarray
    covariance: np.ndarray
    depart_heading_var: float = 0.0
    arrive_heading_var: float = 0.0
    dof: float = math.inf
    _joints: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def measurement(self, alignment: Alignment) -> tuple[gtsam.Pose2, np.ndarray]:
        """``(z, R)`` of the candidate's frame in the departure node's frame."""
        return node_measurement(
            self.odometry,
            self.covariance,
            self.depart_heading,
            alignment.heading,
            self.depart_heading_var,
            self.arrive_heading_var,
        )

    def prefetch(self, nodes: Sequence[int], /) -> None:
        """Fetch the joint marginals of the departure node with ``nodes`` in one query."""
        self._joints.update(self.graph.joint_marginals(self.depart_node, nodes))

    def gate(self, candidate: int, alignment: Alignment) -> GateResult:
        """The full gate result (innovation and its covariance included)."""
        z, r = self.measurement(alignment)
        joint = self._joints.get(candidate)
        return odometry_gate(self.graph, self.depart_node, candidate, z, r, joint=joint)

    def __call__(self, candidate: int, alignment: Alignment, /) -> tuple[float, float, float]:
        gate = self.gate(candidate, alignment)
        loglik = innovation_log_likelihood(gate.d2, gate.innovation_covariance, self.dof)
        return gate.d2, gate.p_value, loglik


def innovation_log_likelihood(d2: float, cov: np.ndarray, dof: float = math.inf) -> float:
    """The log density of an innovation with ``d2 = e^T S^-1 e``: a multivariate Student-t
    with ``dof`` degrees of freedom and scale ``S`` (Gaussian for ``dof`` infinite).

    Why heavy tails. Measured on the identical-block world (u = 0.1, 299 true revisits) the
    innovation's ``d2`` has median 2.29 (chi-square(3): 2.37) but mean 3.89 and 7 % beyond
    the 95 % point: a few true revisits come at ``d2`` of 20 or more, where a Gaussian puts
    odds of 1e-4 and a t with 8 degrees of freedom (whose mean ``d2``, ``3 nu / (nu - 2)``,
    is 4) puts 1e-2. Scored as Gaussian, such a true closure fell some 11 nats behind "a new
    place" and its hypothesis was pruned. (As the SLAM's default the t was not better over a
    whole sweep, see ``AssociationConfig.innovation_dof``: it is an option.)
    """
    if not math.isfinite(dof):
        return gaussian_log_likelihood(d2, cov)
    sign, logdet = np.linalg.slogdet(np.asarray(cov, dtype=float))
    if sign <= 0:
        return -math.inf
    p = 3
    return float(
        math.lgamma((dof + p) / 2)
        - math.lgamma(dof / 2)
        - 0.5 * p * math.log(dof * math.pi)
        - 0.5 * logdet
        - 0.5 * (dof + p) * math.log1p(d2 / dof)
    )


def gaussian_log_likelihood(d2: float, cov: np.ndarray) -> float:
    """``log N(e; 0, S)`` from ``d2 = e^T S^-1 e`` and ``S`` (for comparing hypotheses)."""
    sign, logdet = np.linalg.slogdet(2.0 * math.pi * np.asarray(cov, dtype=float))
    return float(-0.5 * d2 - 0.5 * logdet) if sign > 0 else -math.inf
