"""HS-SLAM: the pipeline facade that turns traversal records into a map.

It consumes records one at a time, live from the simulator or from a run log, and never reads
ground truth (``Traversal.truth`` is left alone). For each traversal:

1. the departure slot of the current map node is the observation index the robot took,
   mapped through the current node alignment;
2. through a **known** edge the arrival node is known: the arrival observation is aligned with
   it (the entry slot fixes the cyclic shift) and an odometry factor is added;
3. through an **unexplored** edge MLDA (:func:`hsslam.associate.mlda`) tests the open nodes:
   none passes, a new node (a new ``Pose2`` with the traversal as its factor); one, a loop
   closure (a factor between existing nodes; gtsam re-optimises, and a closure that raises the
   graph's chi-square by more than the gate allows is undone); several, ambiguous (see below);
4. a come-back along the edge just explored completes a round trip; when it is the longest
   so far, or the number of round trips has doubled, the PC-method re-estimates the odometry
   and every factor is re-integrated from its raw encoders in one iSAM2 update.

Frames. A map node's frame has its origin at the node and its x axis along the robot's
heading at the node's first visit (DESIGN.md puts it along an edge; the heading is simpler and
as good, because the edges' directions are stored in that frame anyway). An arrival's
alignment gives the robot's heading in the node frame, so a factor's measurement is
``Rot(depart heading) * odometry * Rot(arrive heading)^-1``.

Ambiguity. The paper counts an ambiguous arrival as a failure. Here the hypotheses that passed
every layer are ranked by likelihood (odometry Mahalanobis distance and scan p-value); when the
best is ``defer_ratio`` times likelier than the second the match is taken (``outcome`` stays
``match``, and ``candidates`` shows how many passed). Otherwise a new provisional node is made
and the arrival is recorded as ``ambiguous``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from hsslam.associate import (
    Alignment,
    Candidate,
    Decision,
    NodeSignature,
    deterministic_alignments,
    mlda,
)
from hsslam.associate.covariance import local_to_additive, relative_measurement
from hsslam.associate.deterministic import heading_variance
from hsslam.associate.novelty import NewPlaceModel, place_density
from hsslam.associate.odometry import gaussian_log_likelihood, odometry_gate
from hsslam.backend import PoseGraph, PoseGraphConfig
from hsslam.calibrate import RoundTrip, pc_method
from hsslam.config import SLAMConfig, Strategy
from hsslam.errors import HSSLAMError
from hsslam.eval.metrics import Arrival
from hsslam.explore import MapBelief, make_strategy
from hsslam.odometry import OdometryModel
from hsslam.robot.kinematics import SystematicError
from hsslam.robot.records import Observation, Traversal

__all__ = ["HSSLAM", "SLAMConfig", "Strategy"]

_PRIOR_COV = np.diag([1e-6, 1e-6, 1e-8])


class SLAMError(HSSLAMError):
    """The record stream cannot be interpreted (e.g. a traversal before the start)."""


@dataclass
class _Visit:
    """Where the robot is: map node, heading in its frame, observation index -> node slot."""

    node: int
    heading: float
    slot_of: tuple[int, ...]
    heading_var: float = 0.0


@dataclass
class _Factor:
    """A traversal factor and what re-integrating it needs."""

    handle: int
    i: int
    j: int
    encoders: np.ndarray
    depart_heading: float
    arrive_heading: float
    depart_var: float
    arrive_var: float


@dataclass
class Calibration:
    """One PC-method re-calibration: when, from how many round trips, and the estimate."""

    step: int
    round_trips: int
    E_d: float
    E_b: float
    k_r: float
    k_l: float


@dataclass
class SLAMState:
    """What the pipeline has recorded so far (read by metrics and outputs)."""

    arrivals: list[Arrival] = field(default_factory=list)
    open_after_new: list[int] = field(default_factory=list)
    step_times_s: list[float] = field(default_factory=list)
    travel_m: float = 0.0
    calibrations: list[Calibration] = field(default_factory=list)
    rejected_closures: int = 0
    #: Hypotheses that passed every layer and that the new-place test then removed.
    new_place_rejections: int = 0
    visits: list[tuple[int, float]] = field(default_factory=list)


class HSSLAM:
    """The HS-SLAM pipeline.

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
    """

    def __init__(
        self,
        config: SLAMConfig,
        odometry: OdometryModel,
        *,
        angle_sigma: float,
        range_sigma: float,
    ) -> None:
        self.config = config
        self.odometry = odometry
        self.angle_sigma = float(angle_sigma)
        self.range_sigma = float(range_sigma)
        self.angle_tol = config.resolved_angle_tolerance(self.angle_sigma)
        self._closure_chi2 = config.resolved_closure_chi2()
        self.graph = PoseGraph(
            PoseGraphConfig(
                relinearize_threshold=config.relinearize_threshold,
                relinearize_skip=config.relinearize_skip,
            )
        )
        self.belief = MapBelief()
        self.signatures: dict[int, NodeSignature] = {}
        #: How often certainly different places pass the scan test (the new-place test).
        self.new_place = NewPlaceModel(config.new_place_min_tests)
        self.state = SLAMState()
        self._strategy = make_strategy(config.strategy.value)
        self._factors: list[_Factor] = []
        self._round_trips: list[RoundTrip] = []
        self._longest_round_trip = 0.0
        self._visit: _Visit | None = None
        self._last: tuple[_Visit, Traversal, _Visit] | None = None
        self._arrived_via: int | None = None
        #: MLDA's decision for the latest arrival through an unexplored edge (for analysis:
        #: every hypothesis that passed, with its d2 and scan p-value, and the layer counts).
        self.last_decision: Decision | None = None

    # --- the record stream ----------------------------------------------------------------
    def start(self, obs: Observation) -> None:
        """The first observation: map node 0 at the origin of the map frame."""
        if self._visit is not None:
            raise SLAMError("start: the run has already started")
        node = self._create_node(obs)
        self.graph.add_first(node, (0.0, 0.0, 0.0), _PRIOR_COV)
        self._visit = _Visit(node, 0.0, tuple(range(obs.degree)))
        self.state.visits.append((node, 0.0))

    def next_move(self) -> int | None:
        """The observation index the strategy wants to leave through, or ``None`` when the
        exploration is complete (live runs only; a replay follows the recorded moves)."""
        visit = self._require_visit()
        slot = self._strategy.next_move(self.belief, visit.node, self._arrived_via)
        if slot is None:
            return None
        return visit.slot_of.index(slot)

    def process(self, traversal: Traversal) -> Arrival:
        """Take one traversal record: associate its arrival and update the map."""
        began = time.perf_counter()
        visit = self._require_visit()
        if not 0 <= traversal.slot < len(visit.slot_of):
            raise SLAMError(
                f"traversal {traversal.step}: slot {traversal.slot} is not an edge of the "
                f"current node (degree {len(visit.slot_of)})"
            )
        depart_slot = visit.slot_of[traversal.slot]
        odo, cov = self.odometry.relative_pose(traversal.encoders)
        known = self.belief.neighbour(visit.node, depart_slot)
        if known is not None:
            arrival, new_visit = self._known_move(traversal, visit, known, odo, cov)
        else:
            arrival, new_visit = self._explore_move(traversal, visit, depart_slot, odo, cov)
        self.state.arrivals.append(arrival)
        self.state.travel_m += traversal.length
        self._arrived_via = new_visit.slot_of[traversal.arrival.arrival_index]
        self._maybe_calibrate(traversal, visit, new_visit)
        self._last = (visit, traversal, new_visit)
        self._visit = new_visit
        self.state.visits.append((new_visit.node, new_visit.heading))
        self.state.step_times_s.append(time.perf_counter() - began)
        return arrival

    # --- moves ----------------------------------------------------------------------------
    def _known_move(
        self,
        t: Traversal,
        visit: _Visit,
        known: tuple[int, int],
        odo: np.ndarray,
        cov: np.ndarray,
    ) -> tuple[Arrival, _Visit]:
        node, entry = known
        alignments = deterministic_alignments(
            t.arrival, self.signatures[node], math.pi, entry_slots=(entry,)
        )
        # The entry slot fixes the cyclic shift; the loose tolerance only keeps the fit.
        alignment = min(
            alignments,  # entry_slots=(entry,) already fixed the arrival edge's slot
            key=lambda a: a.residual,
            default=None,
        )
        if alignment is None:
            raise SLAMError(
                f"traversal {t.step}: arrival at known node {node} (degree "
                f"{self.signatures[node].degree}) shows degree {t.arrival.degree}"
            )
        arrive = self._arrival_visit(node, alignment, t.arrival.degree)
        self._add_factor(t, visit, arrive, odo, cov, new_node=False)
        return Arrival(t.step, False, "known", node), arrive

    def _explore_move(
        self,
        t: Traversal,
        visit: _Visit,
        depart_slot: int,
        odo: np.ndarray,
        cov: np.ndarray,
    ) -> tuple[Arrival, _Visit]:
        candidates = self._candidates(visit.node, depart_slot)
        decision = mlda(
            t.arrival,
            candidates,
            self._odometry_test(visit, odo, cov, t.arrival.degree),
            angle_tol=self.angle_tol,
            sigma_range=self.range_sigma,
            gamma_o=self.config.gamma_o,
            gamma_s=self.config.gamma_s,
            use_scan=self.config.scan_test,
            log_new_place=self._log_new_place(),
            far_scan_tests=self.config.far_scan_tests if self.config.new_place_test else 0,
        )
        self.new_place.record(decision.far_scan)
        self.state.new_place_rejections += decision.counts["scan"] - decision.counts["place"]
        self.last_decision = decision
        counts = dict(decision.counts)
        match = decision.match
        outcome = decision.kind
        if decision.kind == "ambiguous":
            match = self._resolve_ambiguity(decision.passing)
            outcome = "match" if match is not None else "ambiguous"
        length = float(np.abs(t.encoders.sum(axis=1)).sum() / 2.0)
        if match is not None and self.belief.is_explored(
            match[0], match[1].entry_slot(t.arrival.arrival_index)
        ):
            # Only the naive variant (candidates="all") can propose this: a node entered
            # through an edge it already knows cannot be reached through an unexplored one.
            match, outcome = None, "new"
        if match is not None:
            node, alignment = match
            arrive = self._arrival_visit(node, alignment, t.arrival.degree)
            before = 2.0 * self.graph.error()
            factor = self._add_factor(t, visit, arrive, odo, cov, new_node=False)
            # A closure moves many poses at once; one Gauss-Newton step of iSAM2 is not enough.
            if self.config.batch_backend:
                self.graph.optimize()
            else:
                self.graph.update(self.config.closure_iterations)
            if self._closure_increase(before) <= self._closure_chi2:
                entry = alignment.entry_slot(t.arrival.arrival_index)
                self.belief.link(visit.node, depart_slot, node, entry, length)
                return Arrival(t.step, True, outcome, node, counts), arrive
            self._undo_factor(factor)
            self.state.rejected_closures += 1
            outcome = "new"
        node = self._create_node(t.arrival)
        arrive = _Visit(node, 0.0, tuple(range(t.arrival.degree)))
        self._add_factor(t, visit, arrive, odo, cov, new_node=True)
        self.belief.link(visit.node, depart_slot, node, t.arrival.arrival_index, length)
        self.state.open_after_new.append(self.belief.n_open())
        return Arrival(t.step, True, outcome, node, counts), arrive

    def _log_new_place(self) -> float | None:
        """``log(lambda * f)`` for MLDA's new-place test, or ``None`` while it cannot reject
        anything (off, too few tests, or ``f`` still 0: the map's density is then not needed)."""
        if not (self.config.new_place_test and self.config.scan_test and self.new_place.active):
            return None
        lengths = [e.length for e in self.belief.edges()]
        if not lengths:
            return None
        density = place_density(self.graph.estimates()[:, :2], float(np.median(lengths)))
        return None if density is None else self.new_place.log_threshold(density)

    def _closure_increase(self, before: float) -> float:
        """The chi-square increase a closure caused, iterating iSAM2 further while it looks
        too large and is still falling (a big closure needs several Gauss-Newton steps; one
        not yet converged must not be mistaken for an inconsistent one)."""
        increase = 2.0 * self.graph.error() - before
        for _ in range(10):
            if increase <= self._closure_chi2 or self.config.batch_backend:
                break
            self.graph.update(1)
            now = 2.0 * self.graph.error() - before
            if now > increase - 1e-6 * max(1.0, abs(increase)):
                break
            increase = now
        return increase

    def _candidates(self, here: int, depart_slot: int) -> list[Candidate]:
        """Open nodes with an unexplored slot the robot may have entered through (RNNA's
        point: only open nodes can be reached through an unexplored edge). The naive variant
        (``candidates="all"``) offers every mapped node with no slot restriction."""
        if self.config.candidates == "all":
            return [Candidate(n, self.signatures[n], None) for n in self.belief.node_ids]
        out = []
        for node in self.belief.open_nodes():
            entries = [
                s for s in self.belief.unexplored_slots(node) if node != here or s != depart_slot
            ]
            if entries:
                out.append(Candidate(node, self.signatures[node], tuple(entries)))
        return out

    def _resolve_ambiguity(self, passing: tuple) -> tuple[int, Alignment] | None:
        """Take the likeliest hypothesis when it beats the runner-up by ``defer_ratio``."""
        if not self.config.defer_ambiguous or len(passing) < 2:
            return None
        scores = sorted(
            (
                -0.5 * h.d2
                + (math.log(h.p_scan) if h.p_scan == h.p_scan and h.p_scan > 0 else 0.0),
                k,
            )
            for k, h in enumerate(passing)
        )
        (best, k_best), (second, _) = scores[-1], scores[-2]
        if best - second >= math.log(self.config.defer_ratio):
            h = passing[k_best]
            return h.node, h.alignment
        return None

    # --- pieces ---------------------------------------------------------------------------
    def _create_node(self, obs: Observation) -> int:
        node = self.belief.add_node(obs.edge_angles, obs.node_type)
        self.signatures[node] = NodeSignature.from_observation(obs)
        return node

    def _arrival_visit(self, node: int, alignment: Alignment, degree: int) -> _Visit:
        return _Visit(
            node,
            alignment.heading,
            tuple(alignment.slot_of),
            heading_variance(self.angle_sigma, degree),
        )

    def _measurement(
        self,
        odo: np.ndarray,
        cov: np.ndarray,
        depart: float,
        arrive: float,
        dvar: float,
        avar: float,
    ) -> tuple[gtsam.Pose2, np.ndarray]:
        # relative_measurement takes the additive covariance of the odometry; ours is local.
        return relative_measurement(odo, local_to_additive(cov, odo[2]), depart, arrive, dvar, avar)

    def _odometry_test(
        self, visit: _Visit, odo: np.ndarray, cov: np.ndarray, degree: int
    ) -> Callable[[int, Alignment], tuple[float, float, float]]:
        avar = heading_variance(self.angle_sigma, degree)
        # (performance) One iSAM2 joint-marginal query per arrival for all candidate nodes:
        # mlda calls test.prefetch(nodes) once before the tests; every alignment of a node then
        # shares its joint. Same decisions as pair queries (they agree to ~1e-12 relative).
        joints: dict[int, np.ndarray] = {}

        def test(node: int, alignment: Alignment) -> tuple[float, float, float]:
            z, r = self._measurement(
                odo, cov, visit.heading, alignment.heading, visit.heading_var, avar
            )
            gate = odometry_gate(self.graph, visit.node, node, z, r, joint=joints.get(node))
            loglik = gaussian_log_likelihood(gate.d2, gate.innovation_covariance)
            return gate.d2, gate.p_value, loglik

        def prefetch(nodes: list[int]) -> None:
            joints.update(self.graph.joint_marginals(visit.node, nodes))

        test.prefetch = prefetch  # type: ignore[attr-defined]
        return test

    def _add_factor(
        self,
        t: Traversal,
        visit: _Visit,
        arrive: _Visit,
        odo: np.ndarray,
        cov: np.ndarray,
        *,
        new_node: bool,
    ) -> _Factor:
        z, r = self._measurement(
            odo, cov, visit.heading, arrive.heading, visit.heading_var, arrive.heading_var
        )
        if new_node:
            handle = self.graph.add_node(arrive.node, visit.node, z, r)
        else:
            handle = self.graph.add_between(visit.node, arrive.node, z, r)
        factor = _Factor(
            handle,
            visit.node,
            arrive.node,
            np.asarray(t.encoders),
            visit.heading,
            arrive.heading,
            visit.heading_var,
            arrive.heading_var,
        )
        self._factors.append(factor)
        return factor

    def _undo_factor(self, factor: _Factor) -> None:
        self.graph.remove_factor(factor.handle)
        self._factors.remove(factor)

    # --- calibration ----------------------------------------------------------------------
    def _maybe_calibrate(self, t: Traversal, visit: _Visit, arrive: _Visit) -> None:
        """A come-back along the edge just driven completes a round trip for the PC-method."""
        if self._last is None:
            return
        prev_visit, prev_t, prev_arrive = self._last
        came_back = (
            prev_arrive.node == visit.node
            and visit.slot_of[t.slot] == prev_arrive.slot_of[prev_t.arrival.arrival_index]
            and arrive.node == prev_visit.node
        )
        if not came_back:
            return
        trip = RoundTrip(forward=np.asarray(prev_t.encoders), backward=np.asarray(t.encoders))
        self._round_trips.append(trip)
        length = prev_t.length + t.length
        longest = length > self._longest_round_trip
        self._longest_round_trip = max(self._longest_round_trip, length)
        count = len(self._round_trips)
        if not self.config.calibration or count < self.config.calibration_min_round_trips:
            return
        # The paper re-calibrates on each new longest round trip. Those come rarely after the
        # start, so the estimate is also refreshed whenever the number of round trips doubles
        # (at the minimum, twice it, four times, ...): O(log n) re-calibrations in all.
        doubling = (
            count % self.config.calibration_min_round_trips == 0
            and (
                (count // self.config.calibration_min_round_trips)
                & (count // self.config.calibration_min_round_trips - 1)
            )
            == 0
        )
        if longest or doubling:
            self._recalibrate(t.step)

    def _recalibrate(self, step: int) -> None:
        result = pc_method(self._round_trips, self.odometry.wheelbase)
        estimate = SystematicError(result.E_d, result.E_b)
        noise_ok = len(self._round_trips) >= self.config.calibration_noise_round_trips
        self.odometry = self.odometry.with_calibration(
            estimate,
            k_r=result.k_r if noise_ok else None,
            k_l=result.k_l if noise_ok else None,
        )
        items = []
        for f in self._factors:
            odo, cov = self.odometry.relative_pose(f.encoders)
            z, r = self._measurement(
                odo, cov, f.depart_heading, f.arrive_heading, f.depart_var, f.arrive_var
            )
            items.append((f.handle, z, r))
        for f, handle in zip(self._factors, self.graph.replace_factors(items), strict=True):
            f.handle = handle
        self.state.calibrations.append(
            Calibration(
                step,
                len(self._round_trips),
                result.E_d,
                result.E_b,
                self.odometry.k_r,
                self.odometry.k_l,
            )
        )

    # --- results --------------------------------------------------------------------------
    def _require_visit(self) -> _Visit:
        if self._visit is None:
            raise SLAMError("no start observation: call start() first")
        return self._visit

    @property
    def current_node(self) -> int:
        """The map node the robot is at."""
        return self._require_visit().node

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
        for node, heading in self.state.visits:
            p = gtsam.Pose2(*est[node]).compose(gtsam.Pose2(0.0, 0.0, heading))
            out.append([p.x(), p.y(), p.theta()])
        return np.array(out).reshape(-1, 3)
