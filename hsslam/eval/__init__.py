"""Evaluation against ground truth: metrics of a run (and, later, Monte Carlo sweeps)."""

from hsslam.eval.metrics import (
    Arrival,
    AssociationCounts,
    RunMetrics,
    classify_associations,
    evaluate_run,
    map_equals_gvg,
    se2_alignment_rmse,
)

__all__ = [
    "Arrival",
    "AssociationCounts",
    "RunMetrics",
    "classify_associations",
    "evaluate_run",
    "map_equals_gvg",
    "se2_alignment_rmse",
]
