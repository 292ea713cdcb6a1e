"""What a run or replay produced, as one frozen value: :class:`RunReport`.

:func:`hsslam.pipeline.run` and :func:`~hsslam.pipeline.replay` return it; ``summary.json``
is :meth:`RunReport.to_summary` (written by :meth:`RunReport.summary_json`), and the CLI's
run line, the sweep record (:func:`hsslam.eval.sweep_table.record_from_report`) and the
map's title read its typed fields. It holds three accounts side by side, each typed where it
is made:

- the SLAM's own (:class:`hsslam.slam.SLAMReport`, no ground truth in it): mapped nodes,
  odometric travel, open nodes, closures, the new-place test, map hypotheses, calibrations,
  the final odometry model, step times;
- the evaluation against ground truth (:class:`hsslam.eval.metrics.RunMetrics` and the true
  travel), ``None`` for a log without ground truth (then ``ground_truth_note`` says why);
- how the run was made (:class:`RunSetup`) and how it ended (``status``, ``truncated_log``),
  with the config, the wall time and the package versions.

It also keeps what a caller goes on with: the SLAM itself, the grid, the GVG piece, the
traversals and the output directory.

``summary.json`` keeps every key it had when it was a dict built in the pipeline, in the same
order (``tests/test_report.py`` pins them): add keys, never rename. Times are seconds and
milliseconds, distances metres.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hsslam.config import SLAMConfig
    from hsslam.eval.metrics import RunMetrics
    from hsslam.gvg.graph import GVG
    from hsslam.gvg.pieces import Piece
    from hsslam.robot import RobotParams
    from hsslam.robot.records import Traversal
    from hsslam.slam import HSSLAM, SLAMReport
    from hsslam.world import OccupancyGrid

#: Drops listed one by one in ``summary.json`` (the counts cover all of them).
DROPS_LISTED = 20


@dataclass(frozen=True)
class RunSetup:
    """How a run was made.

    Attributes
    ----------
    uncertainty
        Odometry uncertainty ``u`` of the simulated robot (a replay: the log's, ``None``
        when its header has none).
    seed
        The simulation's seed (a replay: the log header's).
    systematic
        The robot's true ``(E_d, E_b)``, unknown to the SLAM.
    world
        The world's reference as a run log's header holds it (:meth:`hsslam.pipeline.
        WorldSpec.reference`, or the replayed log's).
    piece
        The piece of the GVG that was explored.
    robot
        The robot's parameters.
    replay_of
        The replayed log's path; ``None`` for a live run.
    """

    uncertainty: float | None
    seed: int | None
    systematic: tuple[float, float]
    world: dict[str, Any]
    piece: Piece
    robot: RobotParams
    replay_of: str | None = None

    def to_summary(self) -> dict[str, Any]:
        """The setup's ``summary.json`` entries, in the order the file has them."""
        world = {**self.world, "piece": self.piece.summary()}
        head: dict[str, Any]
        if self.replay_of is None:
            head = {"uncertainty": self.uncertainty, "seed": self.seed}
        else:
            head = {"replay_of": self.replay_of, "seed": self.seed, "uncertainty": self.uncertainty}
        return {**head, "systematic": list(self.systematic), "world": world}


@dataclass(frozen=True)
class StepTimes:
    """Median and 95th percentile of the SLAM's time per arrival (milliseconds; NaN
    without arrivals)."""

    median: float
    p95: float

    @classmethod
    def of(cls, step_times_s: tuple[float, ...]) -> StepTimes:
        times = np.array(step_times_s) * 1000.0
        if not len(times):
            return cls(math.nan, math.nan)
        return cls(float(np.median(times)), float(np.percentile(times, 95)))


@dataclass(frozen=True)
class RunReport:
    """What a run or replay produced (see the module docstring).

    Attributes
    ----------
    slam_report
        The SLAM's own account (best hypothesis).
    metrics
        The evaluation against the GVG; ``None`` without ground truth.
    travel_length_m
        The distance the robot truly drove (metres); ``None`` without ground truth.
    setup
        How the run was made.
    status
        ``complete``, ``step_limit``, ``diverged: ...`` or ``truncated log: ...``.
    truncated_log
        Whether a replayed log was cut short.
    config
        The SLAM config the run used.
    wall_time_s
        Wall time of the run up to its evaluation (seconds; outputs not included).
    versions
        Package versions (``hsslam``, ``python``, ``numpy``, ...).
    ground_truth_note
        Why the run was not evaluated; ``None`` when it was.
    slam, grid, gvg, traversals, truths, out
        The SLAM at the end, the world's grid, the explored GVG piece, the traversals the
        SLAM took, their true arrival nodes (empty without ground truth) and the output
        directory (``None`` when nothing was written).
    """

    slam_report: SLAMReport
    metrics: RunMetrics | None
    travel_length_m: float | None
    setup: RunSetup
    status: str
    truncated_log: bool
    config: SLAMConfig
    wall_time_s: float
    versions: dict[str, str]
    ground_truth_note: str | None
    slam: HSSLAM
    grid: OccupancyGrid
    gvg: GVG
    traversals: tuple[Traversal, ...] = ()
    truths: tuple[int, ...] = ()
    out: Path | None = None

    @property
    def ground_truth(self) -> bool:
        """Whether the run was evaluated against ground truth."""
        return self.ground_truth_note is None

    @property
    def gvg_nodes(self) -> int:
        """Nodes of the explored GVG piece."""
        return len(self.gvg)

    @property
    def gvg_edges(self) -> int:
        """Edges of the explored GVG piece."""
        return len(self.gvg.edges)

    @property
    def arrivals(self) -> int:
        """Traversals the SLAM took (one arrival each)."""
        return len(self.traversals)

    @property
    def step_time_ms(self) -> StepTimes:
        """The SLAM's time per arrival."""
        return StepTimes.of(self.slam_report.step_times_s)

    @property
    def summary(self) -> dict[str, Any]:
        """:meth:`to_summary` (a new dict on each access)."""
        return self.to_summary()

    def to_summary(self) -> dict[str, Any]:
        """The contents of ``summary.json`` (before JSON encoding: NaN stays NaN here and
        is ``null`` in the file), keys in the file's order (:data:`SUMMARY_KEYS`)."""
        r = self.slam_report
        steps = self.step_time_ms
        return {
            "gvg_nodes": self.gvg_nodes,
            "gvg_edges": self.gvg_edges,
            "mapped_nodes": r.mapped_nodes,
            "arrivals": self.arrivals,
            **self._truth_summary(),
            "wall_time_s": self.wall_time_s,
            "step_time_ms": {"median": steps.median, "p95": steps.p95},
            "rejected_closures": r.rejected_closures,
            "new_place_test": {
                "far_scan_tests": r.new_place.far_scan_tests,
                "far_scan_passes": r.new_place.far_scan_passes,
                "look_alike": r.new_place.look_alike,
                "rejections": r.new_place.rejections,
                "repeat_tests": r.new_place.repeat_tests,
                "repeat_passes": r.new_place.repeat_passes,
                "repeat_rate": r.new_place.repeat_rate,
            },
            "hypotheses": {
                "max_alive": r.hypotheses.max_alive,
                "forks": r.hypotheses.forks,
                "commits": r.hypotheses.commits,
                "pruned": dict(r.hypotheses.pruned),
                "revivals": r.hypotheses.revivals,
                "reserved": r.hypotheses.reserved,
                "restored": r.hypotheses.restored,
            },
            **self._robust_summary(),
            "calibrations": [dict(vars(c)) for c in r.calibrations],
            "calibration": self._calibration_summary(),
            "odometry_model": {
                "E_d": r.odometry.systematic.E_d,
                "E_b": r.odometry.systematic.E_b,
                "k_r": r.odometry.k_r,
                "k_l": r.odometry.k_l,
            },
            "config": self.config.model_dump(mode="json"),
            **self.setup.to_summary(),
            "status": self.status,
            "truncated_log": self.truncated_log,
            "robot": self.setup.robot.to_dict(),
            "versions": dict(self.versions),
            "ground_truth": self.ground_truth,
            "perception_faults": self._faults_summary(),
            "injected_false_closures": self._injection_summary(),
            **self._note(),
        }

    def _faults_summary(self) -> dict[str, Any]:
        """The robot's fault rates and, from ground truth, what they did in this run
        (``drawn``; ``None`` without truth): meet nodes driven through and stops at meet
        nodes (the chances to miss one), spurious places reached by kind, misread branches,
        the stops' RMS offset (metres) and the cluttered beams; the known moves that ended
        elsewhere than the map said; the GVG nodes the robot never stopped at, and whether
        the map is right where observed (:mod:`hsslam.eval.metrics`)."""
        rates = self.setup.robot.faults.to_dict()
        m = self.metrics
        if m is None:
            return {
                "rates": rates,
                "drawn": None,
                "known_moves_wrong": None,
                "unobserved_nodes": None,
                "map_correct_observed": None,
            }
        truths = [t.truth for t in self.traversals if t.truth is not None]
        meet = set(self.gvg.meet_nodes)
        offsets = np.array([t.stop_offset for t in truths], dtype=float).reshape(-1, 2)
        phantoms = {t.phantom.place: t.phantom.kind for t in truths if t.phantom is not None}
        drawn = {
            "meet_nodes_passed": sum(len(t.passed) for t in truths),
            "meet_node_stops": sum(t.to_node in meet for t in truths),
            "spurious_nodes": sum(k == "pass" for k in phantoms.values()),
            "false_branch_dead_ends": sum(k == "dead_end" for k in phantoms.values()),
            "branches_missed": sum(t.degree_error < 0 for t in truths),
            "false_branches": sum(t.degree_error > 0 for t in truths),
            "stop_offset_rms_m": float(np.sqrt(np.mean(np.sum(offsets**2, axis=1))))
            if len(offsets)
            else 0.0,
            "cluttered_beams": sum(t.clutter_beams for t in truths),
            "beams": sum(len(t.arrival.scan.ranges) for t in self.traversals),
        }
        return {
            "rates": rates,
            "drawn": drawn,
            "known_moves_wrong": m.known_wrong,
            "unobserved_nodes": m.unobserved_nodes,
            "map_correct_observed": m.map_correct_observed,
        }

    def _injection_summary(self) -> dict[str, Any]:
        """What became of the injected false closures (:mod:`hsslam.slam.injection`; all 0
        without injection) and, from ground truth, how many of the forced matches were
        truly wrong (``None`` without truth)."""
        inj = self.slam_report.injection
        if inj is None:
            empty: list[Any] = []
            return {"injected": 0, "detected": 0, "undone": 0, "arrivals_to_detect": empty,
                    "detected_by": [], "steps": [], "map_nodes": [], "wrong_by_truth": None}  # fmt: skip
        wrong = None
        m = self.metrics
        if m is not None:
            truth = dict(zip((t.step for t in self.traversals), self.truths, strict=True))
            corr = m.correspondence
            wrong = sum(
                corr.get(node, truth.get(step)) != truth.get(step)
                for step, node in zip(inj.steps, inj.nodes, strict=True)
            )
        return {
            "injected": inj.injected,
            "detected": inj.detected,
            "undone": inj.undone,
            "arrivals_to_detect": list(inj.arrivals_to_detect),
            "detected_by": list(inj.detected_by),
            "steps": list(inj.steps),
            "map_nodes": list(inj.nodes),
            "wrong_by_truth": wrong,
        }

    def _robust_summary(self) -> dict[str, Any]:
        """``robust`` (the robust associator's closures, flips and CPU), only in its runs."""
        robust = self.slam_report.robust
        return {} if robust is None else {"robust": dict(vars(robust))}

    def _note(self) -> dict[str, str]:
        note = self.ground_truth_note
        return {} if note is None else {"ground_truth_note": note}

    def summary_json(self) -> str:
        """``summary.json``'s text: :meth:`to_summary` as indented JSON, non-finite numbers
        as ``null``."""
        return json.dumps(jsonable(self.to_summary()), indent=2) + "\n"

    def _truth_summary(self) -> dict[str, Any]:
        """The ground-truth figures and, in the file's order between them, the SLAM's
        travel and open nodes; every ground-truth figure ``None`` without ground truth."""
        r = self.slam_report
        m = self.metrics
        a = None if m is None else m.associations
        return {
            "associations": None
            if a is None
            else {
                "correct": a.correct,
                "false_match": a.false_match,
                "missed_match": a.missed_match,
                "ambiguous": a.ambiguous,
            },
            "success_rate": None if m is None else m.success_rate,
            "map_correct": None if m is None else m.map_correct,
            "first_error_association": None if m is None else m.first_error,
            "clean_fraction": None if m is None else m.clean_fraction,
            "travel_length_m": None if m is None else self.travel_length_m,
            "odometric_travel_m": r.odometric_travel_m,
            "max_open_nodes": r.max_open_nodes,
            "open_nodes_after_new": list(r.open_after_new),
            "node_ate_m": None if m is None else m.node_ate_m,
            "map_node_ate_m": None if m is None else m.map_node_ate_m,
        }

    def _calibration_summary(self) -> dict[str, Any]:
        """Round trips the PC-method dropped and re-calibrations that failed, counted by
        reason, with the first :data:`DROPS_LISTED` (see :mod:`hsslam.slam.calibration`)."""
        drops = self.slam_report.calibration_drops
        reasons: dict[str, int] = {}
        for d in drops:
            reasons[d.reason] = reasons.get(d.reason, 0) + 1
        return {
            "dropped_round_trips": sum(d.round_trip for d in drops),
            "failed_calibrations": sum(not d.round_trip for d in drops),
            "reasons": reasons,
            "drops": [dict(vars(d)) for d in drops[:DROPS_LISTED]],
        }


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars, tuples, paths and non-finite floats made plain JSON
    (non-finite floats become ``None``)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


__all__ = ["DROPS_LISTED", "RunReport", "RunSetup", "StepTimes", "jsonable"]
