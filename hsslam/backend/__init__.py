"""The gtsam pose graph: one Pose2 per map node, iSAM2, marginals, closure undo, g2o/TUM I/O.

Public API: :class:`PoseGraph` (with :class:`PoseGraphConfig`), the records it returns
(:class:`FactorRecord`, :class:`GateResult`, :class:`OptimizationResult`), the pure gate
:func:`mahalanobis_gate`, and the g2o reader :func:`read_g2o`.
"""

from hsslam.backend.g2o import G2oEdge, G2oGraph, G2oVertex, read_g2o
from hsslam.backend.gate import mahalanobis_gate
from hsslam.backend.pose_graph import (
    DEFAULT_GAUGE_COV,
    OptimizationResult,
    PoseGraph,
    PoseGraphConfig,
)
from hsslam.backend.records import FactorKind, FactorRecord, GateResult

__all__ = [
    "DEFAULT_GAUGE_COV",
    "FactorKind",
    "FactorRecord",
    "G2oEdge",
    "G2oGraph",
    "G2oVertex",
    "GateResult",
    "OptimizationResult",
    "PoseGraph",
    "PoseGraphConfig",
    "mahalanobis_gate",
    "read_g2o",
]
