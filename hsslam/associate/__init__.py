"""MLDA, the multi-layered data association, as a library the SLAM pipeline calls.

When the robot arrives at a node through an unexplored edge, :func:`mlda` decides whether the
node is new, one of the open candidate nodes (a loop closure), or ambiguous:

1. **Deterministic layer** (:mod:`~hsslam.associate.deterministic`): degree, node type, and the
   relative edge angles under every cyclic shift of the slots, with the robot heading in the
   candidate's frame fitted on the way (:class:`Alignment`). The arrival edge must map to one
   of the candidate's unexplored slots.
2. **Odometry layer** (:mod:`~hsslam.associate.odometry`): chi-square(3) p-value of the
   Mahalanobis distance between the measured relative pose of the candidate's frame and the
   backend's estimate, with the joint marginal and the traversal covariance (converted to
   gtsam's local convention in :mod:`~hsslam.geometry`, re-exported by
   :mod:`~hsslam.associate.covariance`).
3. **Scan layer** (:mod:`~hsslam.associate.scan`): trimmed chi-square test of the arrival scan
   against the stored scan under the hypothesised heading, with a fitted small sensor offset.

Ambiguity (the paper counts it as a failure) is the SLAM's to resolve: every hypothesis that
passed the scan layer (``Decision.scanned``) becomes a map hypothesis of its own
(:mod:`hsslam.slam.tracker`), re-scored as later traversals test its predictions. Everything here is pure: nothing mutates the backend or the map belief.
"""

from hsslam.associate.covariance import (
    additive_to_local,
    compose_right,
    local_to_additive,
    relative_measurement,
)
from hsslam.associate.deterministic import (
    DEFAULT_N_SIGMA,
    angle_tolerance,
    deterministic_alignments,
    heading_variance,
)
from hsslam.associate.mlda import mlda
from hsslam.associate.odometry import (
    FunctionOdometryTest,
    GraphOdometryTest,
    OdometryTest,
    gaussian_log_likelihood,
    innovation_log_likelihood,
    odometry_gate,
)
from hsslam.associate.records import (
    Alignment,
    AssociationError,
    Candidate,
    Decision,
    Hypothesis,
    NodeSignature,
)
from hsslam.associate.scan import ScanTest, scan_probability, scan_test

__all__ = [
    "DEFAULT_N_SIGMA",
    "Alignment",
    "AssociationError",
    "Candidate",
    "Decision",
    "FunctionOdometryTest",
    "GraphOdometryTest",
    "Hypothesis",
    "NodeSignature",
    "OdometryTest",
    "ScanTest",
    "additive_to_local",
    "angle_tolerance",
    "compose_right",
    "deterministic_alignments",
    "gaussian_log_likelihood",
    "heading_variance",
    "innovation_log_likelihood",
    "local_to_additive",
    "mlda",
    "odometry_gate",
    "relative_measurement",
    "scan_probability",
    "scan_test",
]
