"""Evaluation against ground truth: metrics of a run, its frozen report, Monte Carlo sweeps."""

from hsslam.eval.metrics import (
    Arrival,
    AssociationCounts,
    PlaceTruth,
    RunMetrics,
    classify_associations,
    evaluate_run,
    map_equals_gvg,
    se2_alignment_rmse,
)
from hsslam.eval.report import RunReport, RunSetup, StepTimes
from hsslam.eval.sweep import SweepResult, run_one, run_sweep
from hsslam.eval.sweep_spec import RunSpec, SweepSpec
from hsslam.eval.sweep_table import SweepError, SweepRecord, read_table

__all__ = [
    "Arrival",
    "AssociationCounts",
    "PlaceTruth",
    "RunMetrics",
    "RunReport",
    "RunSetup",
    "RunSpec",
    "StepTimes",
    "SweepError",
    "SweepRecord",
    "SweepResult",
    "SweepSpec",
    "classify_associations",
    "evaluate_run",
    "map_equals_gvg",
    "read_table",
    "run_one",
    "run_sweep",
    "se2_alignment_rmse",
]
