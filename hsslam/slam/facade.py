"""HS-SLAM: the facade that turns traversal records into a map.

It consumes records one at a time, live from the simulator or from a run log, and never reads
ground truth (``Traversal.truth`` is left alone). Its parts, one job each:

- :class:`~hsslam.slam.frontend.ArrivalFrontend`: alignments and factor measurements;
- :class:`~hsslam.slam.association.Association`: MLDA and the rule for what passes;
- :class:`~hsslam.slam.mapping.MapBackEnd`: nodes, factors, closures accepted or undone;
- :class:`~hsslam.slam.tracker.HypothesisTracker`: the live map hypotheses
  (:class:`~hsslam.slam.hypothesis.MapHypothesis`), advanced by
  :class:`~hsslam.slam.stepper.HypothesisStepper`;
- :class:`~hsslam.slam.robust.RobustAssociator` (``association.associator: robust``):
  every deterministic candidate as a robust closure, instead of MLDA;
- :class:`~hsslam.slam.calibration.CalibrationSchedule`: when the PC-method re-estimates
  the odometry, after which every hypothesis re-integrates its factors;
- :class:`~hsslam.slam.injection.FalseClosureInjector` (``injection.false_closures``): wrong
  matches forced at chosen arrivals, and what became of them.

Watching decisions: every callable in ``HSSLAM.observers`` is called after each traversal
with ``(traversal, arrival, decision)``: the best hypothesis' arrival and MLDA's decision
for it (``None`` for a move along a known edge).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import gtsam
import numpy as np

from hsslam.associate import Decision
from hsslam.associate.novelty import EdgePrior, NewPlaceModel, edge_covariance, edge_frame
from hsslam.backend import PoseGraphConfig
from hsslam.config import SLAMConfig
from hsslam.explore import make_strategy
from hsslam.odometry import OdometryModel
from hsslam.records import Arrival
from hsslam.robot.records import Observation, Traversal
from hsslam.slam.association import Association
from hsslam.slam.calibration import CalibrationSchedule
from hsslam.slam.frontend import ArrivalFrontend
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.injection import FalseClosureInjector
from hsslam.slam.mapping import MapBackEnd
from hsslam.slam.records import SLAMError, Visit
from hsslam.slam.report import NewPlaceStats, SLAMReport
from hsslam.slam.robust import RobustAssociator
from hsslam.slam.separation import Separation
from hsslam.slam.stepper import HypothesisStepper
from hsslam.slam.tracker import HypothesisTracker

Observer = Callable[[Traversal, Arrival, Decision | None], None]


class HSSLAM:
    """The HS-SLAM pipeline: ``start``, then ``next_move`` / ``process`` until ``next_move``
    says the exploration is complete, then ``report``.

    Parameters
    ----------
    config
        Pipeline settings.
    odometry
        The initial odometry model: nominal wheelbase, the systematic error believed (none
        unless known), and the random-error coefficients (known, as in the paper, or
        re-estimated by the PC-method).
    angle_sigma
        The sensor's angular noise on an edge direction (radians).
    range_sigma
        The range sensor's noise (metres).
    seed
        The run's seed (an int or a ``SeedSequence``), from which the injected false
        closures' schedule is drawn (``injection.false_closures``; nothing else is random).
    """

    def __init__(
        self,
        config: SLAMConfig,
        odometry: OdometryModel,
        *,
        angle_sigma: float,
        range_sigma: float,
        seed: int | np.random.SeedSequence = 0,
    ) -> None:
        self.config = config
        self.odometry = odometry
        self.new_place = NewPlaceModel(config.association.new_place_min_tests)
        scored = config.association.multi_hypothesis
        edges = scored and config.association.new_place_prior == "edges"
        self.edge_prior = EdgePrior() if edges else None
        self._departure: Observation | None = None
        frontend = ArrivalFrontend(angle_sigma)
        self.association = Association(config, frontend, range_sigma, self.new_place)
        self.backend = MapBackEnd(
            frontend,
            config.resolved_closure_chi2(),
            config.backend.closure_iterations,
            config.naive.batch_backend,
        )
        graph_config = PoseGraphConfig(
            relinearize_threshold=config.backend.relinearize_threshold,
            relinearize_skip=config.backend.relinearize_skip,
        )
        first = MapHypothesis.empty(graph_config, make_strategy(config.exploration.strategy.value))
        self.robust = (
            RobustAssociator(config, frontend, self.association, self.backend)
            if config.association.associator == "robust"
            else None
        )
        self.injector = (
            FalseClosureInjector(config.injection, seed)
            if config.injection.false_closures
            else None
        )
        stepper = HypothesisStepper(
            config,
            frontend,
            self.association,
            self.backend,
            robust=self.robust,
            injector=self.injector,
        )
        self.hypotheses = HypothesisTracker(config, stepper, first)
        self.calibration = CalibrationSchedule(config, odometry.wheelbase)
        self.separation = Separation(
            config.exploration.separating_moves and config.association.multi_hypothesis,
            rivals=config.exploration.separation_rivals,
            target=config.exploration.separation_target,
        )
        self.observers: list[Observer] = []
        self.travel_m = 0.0
        self.step_times_s: list[float] = []

    def start(self, obs: Observation) -> None:
        """The first observation: map node 0 at the origin of the map frame."""
        if self.best.visit is not None:
            raise SLAMError("start: the run has already started")
        self.backend.start(self.best, obs)
        self._departure = obs

    def next_move(self) -> int | None:
        """The observation index the strategy wants to leave through, or ``None`` when the
        exploration is complete (live runs only; a replay follows the recorded moves)."""
        h = self.best
        visit = self._visit()
        slot = self.separation.next_slot(self.hypotheses.alive)
        if slot is None:
            slot = h.strategy.next_move(h.belief, visit.node, h.arrived_via)
        if slot is None:
            return None
        if slot not in visit.slot_of and h.arrived_via in visit.slot_of:
            # A branch not seen at this visit (association.degree_errors): drive back the
            # way the robot came, and the strategy plans again from there.
            h.strategy.reset()
            slot = h.arrived_via
        return visit.slot_of.index(slot)

    def process(self, traversal: Traversal) -> Arrival:
        """Take one traversal record: associate its arrival in every live hypothesis, prune,
        re-calibrate when due; returns the best hypothesis' arrival."""
        began = time.perf_counter()
        visit = self._visit()
        if not 0 <= traversal.slot < len(visit.slot_of):
            raise SLAMError(
                f"traversal {traversal.step}: slot {traversal.slot} is not an edge of the "
                f"current node (degree {len(visit.slot_of)})"
            )
        odo, cov = self.odometry.relative_pose(traversal.encoders)
        direction = float(self._departure.edge_angles[traversal.slot])
        edge = edge_frame(odo, direction)
        log_edge = None if self.edge_prior is None else self.edge_prior.log_density(edge, cov)
        # The edge's shape predicts a copy's (association.repeat_odometry); nothing reads it
        # otherwise.
        shape = (
            (edge, edge_covariance(cov, direction))
            if self.config.association.repeat_odometry
            else None
        )
        self.hypotheses.stepper.odometry = self.odometry
        prior = self.edge_prior
        self.hypotheses.stepper.edge_density = (
            None if prior is None else lambda o, c: prior.log_density(edge_frame(o, direction), c)
        )
        self._step_hypotheses(traversal, visit, odo, cov, log_edge, shape)
        if self.hypotheses.revived and self.calibration.calibrations:
            # Revived hypotheses were pruned under an older odometry model, perhaps.
            memo: dict = {}
            for h in self.hypotheses.alive:
                self.backend.reintegrate(h, self.odometry, memo)
        if self.edge_prior is not None:
            self.edge_prior.record(edge)
        self._departure = traversal.arrival
        self.travel_m += traversal.length
        if self.calibration.observe(traversal):
            model = self.calibration.recalibrate(self.odometry, traversal.step)
            if model is not None:
                self.odometry = model
                memo = {}
                for h in self.hypotheses.alive:
                    self.backend.reintegrate(h, self.odometry, memo)
                if self.robust is not None:
                    self.robust.reintegrate(self.odometry)
        arrival = self.best.arrivals[-1]
        decision = self.best.last_decision if arrival.through_unexplored else None
        for observer in self.observers:
            observer(traversal, arrival, decision)
        self.step_times_s.append(time.perf_counter() - began)
        return arrival

    def _step_hypotheses(
        self,
        traversal: Traversal,
        visit: Visit,
        odo: np.ndarray,
        cov: np.ndarray,
        log_edge: float | None,
        shape: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """The tracker's step, with the injector told before which arrival it is and after
        what the step dropped."""
        if self.injector is None:
            self.hypotheses.step(traversal, odo, cov, log_edge, shape)
            return
        exploring = self.best.belief.neighbour(visit.node, visit.slot_of[traversal.slot]) is None
        self.injector.before(traversal.step, exploring)
        self.hypotheses.step(traversal, odo, cov, log_edge, shape)
        tracker = self.hypotheses
        self.injector.after(traversal.step, tracker.alive, tracker.dropped, tracker.revived)

    def report(self) -> SLAMReport:
        """The run so far, from the best hypothesis."""
        h = self.best
        return SLAMReport(
            arrivals=tuple(h.arrivals),
            open_after_new=tuple(h.open_after_new),
            step_times_s=tuple(self.step_times_s),
            odometric_travel_m=self.travel_m,
            mapped_nodes=len(h.belief),
            open_nodes=h.belief.n_open(),
            map_edges=tuple(self.map_edges()),
            estimates=self.estimates(),
            rejected_closures=h.counts.rejected_closures,
            new_place=NewPlaceStats(
                self.new_place.tests,
                self.new_place.passes,
                self.new_place.look_alike,
                h.counts.new_place_rejections,
                self.association.repeat.tests,
                self.association.repeat.passes,
                self.association.repeat.rate,
            ),
            calibrations=tuple(self.calibration.calibrations),
            calibration_drops=tuple(self.calibration.drops),
            odometry=self.odometry,
            hypotheses=self.hypotheses.stats(),
            robust=None if self.robust is None else self.robust.stats(),
            injection=None if self.injector is None else self.injector.stats(h),
        )

    # --- the best hypothesis, for plots, exports and analysis -------------------------------
    @property
    def best(self) -> MapHypothesis:
        """The likeliest live map hypothesis."""
        return self.hypotheses.best

    @property
    def belief(self):
        """The best hypothesis' topological map (:class:`hsslam.explore.MapBelief`)."""
        return self.best.belief

    @property
    def graph(self):
        """The best hypothesis' pose graph (:class:`hsslam.backend.PoseGraph`)."""
        return self.best.graph

    @property
    def arrivals(self) -> list[Arrival]:
        """The best hypothesis' arrivals so far (read only: a copy)."""
        return list(self.best.arrivals)

    @property
    def last_decision(self) -> Decision | None:
        """MLDA's decision of the best hypothesis' latest exploring arrival."""
        return self.best.last_decision

    @property
    def current_node(self) -> int:
        """The map node the robot is at (in the best hypothesis)."""
        return self._visit().node

    def estimates(self) -> dict[int, np.ndarray]:
        """Map node -> estimated ``(x, y, theta)`` in the map frame."""
        poses = self.graph.estimates()
        return {n: poses[k] for k, n in enumerate(self.graph.nodes())}

    def map_edges(self) -> list[tuple[int, int]]:
        """The topological map's edges as ``(node, node)`` pairs."""
        return [(e.a, e.b) for e in self.belief.edges()]

    def trajectory(self) -> np.ndarray:
        """The robot's estimated pose at every node it reached, ``(M, 3)`` in the map frame."""
        est = self.estimates()
        out = []
        for v in self.best.visits:
            p = gtsam.Pose2(*est[v.node]).compose(gtsam.Pose2(0.0, 0.0, v.heading))
            out.append([p.x(), p.y(), p.theta()])
        return np.array(out).reshape(-1, 3)

    def _visit(self) -> Visit:
        visit = self.best.visit
        if visit is None:
            raise SLAMError("no start observation: call start() first")
        return visit


__all__ = ["HSSLAM", "Observer"]
