"""The arrival frontend: how an observation aligns with a map node, and the factor's
measurement.

Frames. A map node's frame has its origin at the node and its x axis along the robot's
heading at the node's first visit (DESIGN.md puts it along an edge; the heading is simpler and
as good, because the edges' directions are stored in that frame anyway). An arrival's
alignment gives the robot's heading in the node frame, so a factor's measurement is
``Rot(depart heading) * odometry * Rot(arrive heading)^-1``, with the variances of both fitted
headings added (:func:`hsslam.geometry.node_measurement`). Covariances here are in gtsam's
local convention throughout (see :mod:`hsslam.geometry` for which layer uses which).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from hsslam.associate import Alignment, NodeSignature, deterministic_alignments
from hsslam.associate.deterministic import heading_variance
from hsslam.associate.odometry import GraphOdometryTest
from hsslam.backend import PoseGraph
from hsslam.geometry import additive_to_local, local_to_additive, node_measurement
from hsslam.robot.records import Observation
from hsslam.slam.records import Visit


class ArrivalFrontend:
    """Alignment of arrivals and measurements of traversals, for a sensor whose edge
    directions have angular noise ``angle_sigma`` (radians)."""

    def __init__(self, angle_sigma: float) -> None:
        self.angle_sigma = float(angle_sigma)

    def start_visit(self, node: int, degree: int) -> Visit:
        """The visit that creates ``node``: heading 0, slots in observation order."""
        return Visit(node, 0.0, tuple(range(degree)))

    def arrival_visit(self, node: int, alignment: Alignment, degree: int) -> Visit:
        """The robot at ``node`` under ``alignment``."""
        return Visit(
            node,
            alignment.heading,
            tuple(alignment.slot_of),
            heading_variance(self.angle_sigma, degree),
        )

    @staticmethod
    def known_alignment(obs: Observation, signature: NodeSignature, entry: int) -> Alignment | None:
        """The alignment of an arrival at a known node entered through slot ``entry`` (the
        entry fixes the cyclic shift; the loose tolerance only keeps the fit), or ``None``
        when the observation cannot be that node (another degree or type)."""
        alignments = deterministic_alignments(obs, signature, math.pi, entry_slots=(entry,))
        return min(alignments, key=lambda a: a.residual, default=None)

    @staticmethod
    def measurement(
        odo: np.ndarray,
        cov: np.ndarray,
        depart_heading: float,
        arrive_heading: float,
        depart_var: float,
        arrive_var: float,
    ) -> tuple[gtsam.Pose2, np.ndarray]:
        """``(z, R)``: the arrival node's frame in the departure node's frame, from the
        odometry ``odo`` with its covariance ``cov`` (gtsam's local convention) and the
        robot's headings (and their variances) in the two node frames."""
        return node_measurement(
            odo,
            _through_additive(cov, odo[2]),
            depart_heading,
            arrive_heading,
            depart_var,
            arrive_var,
        )

    def odometry_test(
        self,
        graph: PoseGraph,
        depart: Visit,
        odo: np.ndarray,
        cov: np.ndarray,
        degree: int,
        dof: float = math.inf,
    ) -> GraphOdometryTest:
        """MLDA's odometry test of this traversal against ``graph`` (log-likelihoods from a
        Student-t with ``dof`` degrees of freedom; Gaussian by default)."""
        return GraphOdometryTest(
            graph,
            depart.node,
            depart.heading,
            odo,
            _through_additive(cov, odo[2]),
            depart.heading_var,
            heading_variance(self.angle_sigma, degree),
            dof,
        )


def _through_additive(cov: np.ndarray, theta: float) -> np.ndarray:
    """The local covariance ``cov`` of an odometry with heading ``theta`` (radians) taken to
    additive coordinates and back: the identity up to rounding (about 1e-16 relative).

    Why it is kept. Every factor and gate was built through this round trip (the measurement
    took the record's additive convention) when the reference runs' decisions and summaries
    were pinned; without it the arithmetic differs in the last bits and iSAM2 carries that
    into the estimates (node ATE moves by about 1e-9 relative; the same decisions on the
    small-run replay and three generated worlds). Drop it in a change that may move numbers.
    """
    return additive_to_local(local_to_additive(cov, theta), theta)


__all__ = ["ArrivalFrontend"]
