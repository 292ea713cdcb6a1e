"""The SLAM's parts one at a time, on hand-made maps that force each decision: the single rule's
``defer_ratio``, the chi-square undo of a closure, the arrival heading's variance in the gate,
the flags a known move outside the gate and a non-planar closure put on a hypothesis, the
multi-hypothesis tracker's forks, topology drops, commits and pruning; then an end-to-end
run and the shipped replay, whose decisions are pinned.

The hand-made maps: node 0 (signature ``ANGLES_A``) at the origin and look-alike nodes
(``ANGLES_B``, not rotation-symmetric, so each has one alignment) ten metres east, their poses
held by near-certain factors so that the odometry test sees the traversal's covariance alone.
"""

from __future__ import annotations

import csv
import math
from collections import Counter

import numpy as np
import pytest
from scipy.stats import beta

from hsslam.associate import Alignment
from hsslam.associate.novelty import NewPlaceModel
from hsslam.backend import PoseGraph, PoseGraphConfig
from hsslam.config import SLAMConfig
from hsslam.explore import make_strategy
from hsslam.pipeline import WorldSpec, replay, run
from hsslam.records import Arrival
from hsslam.robot.records import Observation, Scan, Traversal
from hsslam.slam import MapHypothesis, Visit
from hsslam.slam.association import Association
from hsslam.slam.frontend import ArrivalFrontend
from hsslam.slam.mapping import MapBackEnd
from hsslam.slam.records import SLAMError
from hsslam.slam.stepper import HypothesisStepper, _Move
from hsslam.slam.tracker import HypothesisTracker

from .helpers import ROOT

ANGLE_SIGMA = 0.01  # sensor edge-direction noise (rad)
ANGLES_A = (-2.0, 0.5, 2.5)
ANGLES_B = (-2.5, -0.3, 1.2)
ANGLES_C = (-2.5, -1.0, 0.4, 1.9)  # a degree-4 node: no mapped node looks like it
TIGHT = np.eye(3) * 1e-12  # a near-certain factor (m^2, rad^2)
SCAN = Scan(np.full(16, 5.0), -math.pi, 2 * math.pi / 16, 10.0)


def obs(angles: tuple[float, ...], arrival_index: int | None) -> Observation:
    return Observation(len(angles), "meet", np.array(angles), arrival_index, SCAN)


def traversal(step: int, slot: int, arrival: Observation) -> Traversal:
    # Only the encoders (for the edge length and the factor ledger) and the arrival are read:
    # the odometry and its covariance are passed to the parts directly.
    enc = np.array([[5.0, 5.0], [5.0, 5.0]])
    return Traversal(step, slot, np.zeros(3), np.eye(3), enc, 10.0, arrival, None)


class Parts:
    """The parts the facade wires, for one config."""

    def __init__(self, config: SLAMConfig) -> None:
        self.config = config
        self.frontend = ArrivalFrontend(ANGLE_SIGMA)
        self.association = Association(
            config, self.frontend, 0.05, NewPlaceModel(config.association.new_place_min_tests)
        )
        self.backend = MapBackEnd(self.frontend, config.resolved_closure_chi2(), 2, False)
        self.stepper = HypothesisStepper(config, self.frontend, self.association, self.backend)

    def hypothesis(self, places: list[tuple[float, float]]) -> MapHypothesis:
        """Node 0 (``ANGLES_A``) at the origin and a node (``ANGLES_B``) at each of ``places``,
        node 0's slot ``k`` joined to slot 0 of node ``k + 1``; the robot at node 0, heading 0."""
        h = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
        self.backend.start(h, obs(ANGLES_A, None))
        for k, (x, y) in enumerate(places):
            node = self.backend.create_node(h, obs(ANGLES_B, 0))
            h.graph.add_node(node, 0, (x, y, 0.0), TIGHT)
            h.belief.link(0, k, node, 0, 10.0)
        return h


ODO_COV = np.diag([1.0, 1.0, 1e-2])  # the traversal's covariance (gtsam local, m^2 and rad^2)


# --- Association: the single rule's deferral ------------------------------------------------


def _single_arrival(y: float):
    """Two look-alikes at (10, +-2); the robot leaves node 0 by its unexplored slot 2 and its
    odometry says (10, y): d2 = (y -+ 2)^2, a log-likelihood margin of 4 y between them."""
    parts = Parts(SLAMConfig(scan_test=False, multi_hypothesis=False))
    h = parts.hypothesis([(10.0, 2.0), (10.0, -2.0)])
    t = traversal(0, 2, obs(ANGLES_B, 1))
    (h,) = parts.stepper.advance(
        h, t, np.array([10.0, y, 0.0]), ODO_COV, several=False, record=True
    )
    assert h.last_decision.kind == "ambiguous"  # both passed every layer
    assert [p.node for p in h.last_decision.passing] == ([1, 2] if y > 0 else [2, 1])
    return h


def test_a_small_likelihood_margin_defers_to_a_new_node():
    h = _single_arrival(0.25)  # margin e^1, below defer_ratio = 100
    d2 = sorted(p.d2 for p in h.last_decision.passing)
    assert d2 == pytest.approx([1.75**2, 2.25**2], rel=1e-3)
    arrival = h.arrivals[-1]
    assert (arrival.outcome, arrival.map_node) == ("ambiguous", 3)
    assert len(h.belief) == 4 and h.graph.num_nodes == 4
    assert h.belief.neighbour(0, 2) == (3, 1)


def test_a_large_likelihood_margin_takes_the_likeliest():
    h = _single_arrival(1.5)  # margin e^6 > defer_ratio = 100
    arrival = h.arrivals[-1]
    assert (arrival.outcome, arrival.map_node) == ("match", 1)
    assert len(h.belief) == 3 and h.graph.num_nodes == 3
    assert h.belief.neighbour(0, 2) == (1, 1)
    assert h.visit.node == 1


# --- MapBackEnd: closures accepted or undone by the chi-square ------------------------------


def _closure(dy: float):
    """A closure from node 1 (10, 2) to node 2 (10, -2) measured (0, -4 + dy, 0) with 0.1 m
    sigma: ``dy`` = 5 m is 50 sigma off a graph that cannot give."""
    parts = Parts(SLAMConfig())
    h = parts.hypothesis([(10.0, 2.0), (10.0, -2.0)])
    factors, ledger = h.graph.num_factors, len(h.factors)
    depart, arrive = Visit(1, 0.0, (0, 1, 2)), Visit(2, 0.0, (0, 1, 2))
    cov = np.diag([0.01, 0.01, 1e-4])
    t = traversal(0, 1, obs(ANGLES_B, 1))
    ok = parts.backend.close(h, t, depart, arrive, np.array([0.0, -4.0 + dy, 0.0]), cov)
    return ok, h, factors, ledger


def test_a_contradicting_closure_is_undone():
    ok, h, factors, ledger = _closure(5.0)
    assert ok is False
    assert h.graph.num_factors == factors and len(h.factors) == ledger
    assert h.counts.rejected_closures == 1
    assert h.graph.estimate(2).y() == pytest.approx(-2.0, abs=1e-3)


def test_a_consistent_closure_is_kept():
    ok, h, factors, ledger = _closure(0.05)  # half a sigma
    assert ok is True
    assert h.graph.num_factors == factors + 1 and len(h.factors) == ledger + 1
    assert h.counts.rejected_closures == 0
    assert h.factors[-1].i == 1 and h.factors[-1].j == 2


def test_a_self_loop_closure_adds_no_factor_and_links_the_loop():
    """A street that leaves a crossing and comes back to it (a GVG self-loop): the relative
    pose of a node in its own frame is the identity whatever its pose, so the closure is
    accepted without a factor (gtsam has no between factor of a node with itself; this used
    to raise BackendError in the sparse world, seed 1) and the loop is linked."""
    parts = Parts(SLAMConfig())
    h = parts.hypothesis([(10.0, 0.0)])
    factors, ledger = h.graph.num_factors, len(h.factors)
    t = traversal(0, 1, obs(ANGLES_A, 2))
    match = (0, Alignment(0.0, (0, 1, 2), 0.0))
    arrival = parts.stepper._close(
        h,
        _Move(t, h.visit, 1, np.zeros(3), ODO_COV),
        match,
        Arrival(0, True, "match", -1),
    )
    assert arrival is True
    assert h.graph.num_factors == factors and len(h.factors) == ledger
    assert h.belief.neighbour(0, 1) == (0, 2) and h.belief.neighbour(0, 2) == (0, 1)
    assert h.arrivals[-1].map_node == 0 and h.visit.node == 0


# --- Association: the world repeating around a look-alike ---------------------------------


def _aliased(parts: Parts) -> MapHypothesis:
    """Node 0 with slots 0 and 1 mapped (to nodes 1 and 2, entered through their slot 0) and
    node 3, a new place of node 0's shape noted as looking like node 0, slot for slot."""
    h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
    node = parts.backend.create_node(h, obs(ANGLES_A, 0))
    h.graph.add_node(node, 0, (500.0, 0.0, 0.0), TIGHT)
    h.alias[node] = (0, (0, 1, 2))
    return h


def test_a_continuation_is_the_look_alikes_neighbour_through_the_counterpart_edge():
    """Leaving node 3 by its slot 0 continues the look-alike through node 0's slot 0, to node
    1: the arrival is aligned with node 1 through that edge's entry (slot 0) and scan-tested
    there (the same scan passes, another fails); a slot whose counterpart is unexplored, a
    node with no look-alike and an arrival of another degree continue nothing."""
    parts = Parts(SLAMConfig(multi_hypothesis=True))
    h = _aliased(parts)
    c = parts.association.continuation(h, 3, 0, obs(ANGLES_B, 0))
    assert (c.of, c.node, c.passed) == (0, 1, True)
    assert c.alignment.entry_slot(0) == 0 and c.alignment.heading == pytest.approx(0.0, abs=1e-9)
    other = Observation(
        3, "meet", np.array(ANGLES_B), 0, Scan(np.full(16, 2.0), -math.pi, 2 * math.pi / 16, 10.0)
    )
    assert parts.association.continuation(h, 3, 0, other).passed is False
    assert parts.association.continuation(h, 3, 2, obs(ANGLES_B, 0)) is None  # unexplored
    assert parts.association.continuation(h, 0, 0, obs(ANGLES_B, 0)) is None  # no look-alike
    assert parts.association.continuation(h, 3, 0, obs(ANGLES_C, 0)) is None  # degree 4
    # A node number whose node has no such slot (another hypothesis' numbering): nothing.
    assert parts.association.counterpart(h, 1, 3, obs(ANGLES_B, 0)) is None


def test_a_passing_continuation_earns_a_new_place_the_repeat_credit():
    """With ``rho`` shown (20 of 20 chain tests) and ``f`` learned (30 of 100), a new place
    that passes its continuation's scan scores ``log((1 - rho) + rho / f)`` more, a failed
    continuation nothing; with ``repeat_credit`` off nothing either."""
    from hsslam.associate import Decision
    from hsslam.associate.novelty import RepeatModel
    from hsslam.slam.association import Continuation

    def new_place(chain, repeat_credit=True):
        parts = Parts(SLAMConfig(multi_hypothesis=True, repeat_credit=repeat_credit))
        parts.association.new_place.record([True] * 30 + [False] * 70)
        parts.association.repeat = RepeatModel(tests=20, passes=20)
        h = _aliased(parts)
        (out,), log_new = parts.association.interpretations(h, Decision("new", None), None, chain)
        assert out.node is None and out.log_likelihood == log_new
        return log_new, parts.association

    align = Alignment(0.0, (0, 1, 2), 0.0)
    base, assoc = new_place(None)
    f, rho = assoc.new_place.look_alike, assoc.repeat.rate
    assert rho == pytest.approx(0.1 ** (1 / 20)) and 0.2 < f < 0.3
    passed, _ = new_place(Continuation(0, 1, align, True))
    assert passed - base == pytest.approx(math.log((1 - rho) + rho / f), rel=1e-9)
    assert new_place(Continuation(0, 1, align, False))[0] == base
    assert new_place(Continuation(0, 1, align, True), repeat_credit=False)[0] == base


# --- ArrivalFrontend: the arrival heading's variance ----------------------------------------


def test_the_gate_carries_the_arrival_headings_variance():
    """Two near-certain nodes 10 m apart, a near-certain odometry that agrees, and an
    alignment heading off by ``delta``: the innovation is a rotation ``delta`` alone, so
    ``d2 = delta^2 / (2 sigma^2 / degree)``, the variance of the fitted heading."""
    frontend = ArrivalFrontend(0.05)
    g = PoseGraph()
    g.add_first(0, (0.0, 0.0, 0.0), TIGHT)
    g.add_node(1, 0, (10.0, 0.0, 0.0), TIGHT)
    delta = 0.05
    test = frontend.odometry_test(g, Visit(0, 0.0, (0, 1, 2)), np.array([10.0, 0, 0]), TIGHT, 3)
    gate = test.gate(1, Alignment(delta, (0, 1, 2), 0.0))
    assert gate.innovation == pytest.approx([0.0, 0.0, delta], abs=1e-9)
    assert gate.d2 == pytest.approx(delta**2 / (2 * 0.05**2 / 3), rel=1e-6)  # = 1.5


def test_an_arrival_visit_carries_the_headings_variance_into_its_factor():
    frontend = ArrivalFrontend(0.05)
    visit = frontend.arrival_visit(1, Alignment(0.3, (1, 2, 0), 0.0), 3)
    assert (visit.node, visit.heading, visit.slot_of) == (1, 0.3, (1, 2, 0))
    assert visit.heading_var == pytest.approx(2 * 0.05**2 / 3, rel=1e-12)
    backend = MapBackEnd(frontend, 60.0, 2, False)
    h = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    h.graph.add_first(0, (0.0, 0.0, 0.0), TIGHT)
    h.graph.add_node(1, 0, (10.0, 0.0, -0.3), TIGHT)
    entry = backend.add_factor(
        h, traversal(0, 0, obs(ANGLES_B, 0)), Visit(0, 0.0, (0, 1, 2)), visit,
        np.array([10.0, 0.0, 0.0]), TIGHT, new_node=False,
    )  # fmt: skip
    assert entry.arrive_var == visit.heading_var
    assert h.graph.factor(entry.handle).covariance[2, 2] == pytest.approx(
        1e-12 + 2 * 0.05**2 / 3, rel=1e-9
    )


# --- Association: how the multi rule scores an arrival ------------------------------------


def _scored(f_passes: int, scanned: bool, log_edge: float | None = None, **config):
    """The interpretations of an arrival in a two-node map where ``f_passes`` of 100 scan
    tests against certainly other places passed; with ``scanned`` node 1 passed MLDA with an
    odometry log-likelihood of -5."""
    from hsslam.associate import Decision
    from hsslam.associate.records import Hypothesis

    parts = Parts(SLAMConfig(multi_hypothesis=True, **config))
    parts.association.new_place.record([True] * f_passes + [False] * (100 - f_passes))
    h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
    match = Hypothesis(1, Alignment(0.0, (0, 1, 2), 0.0), 1.0, 0.6, 1.0, -5.0)
    decision = Decision("match" if scanned else "new", None, scanned=(match,) if scanned else ())
    out, log_new = parts.association.interpretations(h, decision, log_edge)
    return parts, h, {i.node: i.log_likelihood for i in out}, log_new


def test_a_new_place_scores_the_same_whether_or_not_a_look_alike_passed():
    """The scan term sits on the match (``-log f``), so "a new place" is ``log lambda`` in
    every hypothesis alike: one where a look-alike passed, one where nothing did."""
    parts, h, with_match, log_new = _scored(30, scanned=True)
    f = parts.association.new_place.look_alike
    assert 0.2 < f < 0.3
    assert log_new == pytest.approx(parts.association.log_place(h), rel=1e-12)
    assert with_match == {1: pytest.approx(-5.0 - math.log(f)), None: pytest.approx(log_new)}
    _, _, without, log_new_too = _scored(30, scanned=False)
    assert without == {None: pytest.approx(log_new)} and log_new_too == log_new


def test_where_scans_are_unique_a_passing_scan_is_no_new_place():
    _, _, scores, _ = _scored(0, scanned=True)
    assert scores == {1: -5.0}


@pytest.mark.parametrize(("tests", "doubted"), [(20, True), (75, True), (76, False), (300, False)])
def test_until_scans_are_shown_unique_a_passing_scan_is_doubted(tests, doubted):
    """No look-alike in ``tests`` tests against other places: until the upper bound of f
    falls to 3 % (76 tests), the match earns -log of it beside "a new place"; from then on
    the passing scan is the place."""
    from hsslam.associate import Decision
    from hsslam.associate.records import Hypothesis

    parts = Parts(SLAMConfig(multi_hypothesis=True))
    parts.association.new_place.record([False] * tests)
    h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
    match = Hypothesis(1, Alignment(0.0, (0, 1, 2), 0.0), 1.0, 0.6, 1.0, -5.0)
    out, log_new = parts.association.interpretations(h, Decision("match", None, scanned=(match,)))
    scores = {i.node: i.log_likelihood for i in out}
    if doubted:
        f_up = 1.0 - 0.1 ** (1 / tests)
        assert scores == {1: pytest.approx(-5.0 - math.log(f_up)), None: pytest.approx(log_new)}
    else:
        assert scores == {1: -5.0}


@pytest.mark.parametrize(("tests", "unique"), [(100, False), (200, True)])
def test_one_accidental_look_alike_among_many_tests_leaves_scans_unique(tests, unique):
    """One pass in 200 tests: f's upper bound is 1.9 %, scans stay unique (the passing match
    is certain; a rival whose scan failed is no interpretation). One in 100 (upper bound
    3.8 %) makes places look alike: the match earns -log f beside "a new place", and the
    failed rival stays, scored by the failure floor."""
    from hsslam.associate import Decision
    from hsslam.associate.records import Hypothesis

    parts = Parts(SLAMConfig(multi_hypothesis=True))
    parts.association.new_place.record([True] + [False] * (tests - 1))
    assert parts.association.new_place.unique == unique
    f = parts.association.new_place.look_alike
    assert f > 0.0
    h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
    match = Hypothesis(1, Alignment(0.0, (0, 1, 2), 0.0), 1.0, 0.6, 1.0, -5.0)
    failed = Hypothesis(2, Alignment(0.0, (0, 1, 2), 0.0), 1.0, 0.6, 0.0, -5.0)
    decision = Decision("match", None, scanned=(match,), scan_missed=(failed,))
    out, log_new = parts.association.interpretations(h, decision)
    scores = {i.node: i.log_likelihood for i in out}
    if unique:
        assert scores == {1: -5.0}
    else:
        gamma_s = parts.config.association.gamma_s
        assert scores[1] == pytest.approx(-5.0 - math.log(f))
        assert scores[2] == pytest.approx(-5.0 + math.log(gamma_s / (1 - f)))
        assert scores[None] == pytest.approx(log_new)


def test_doubting_unique_scans_keeps_the_new_place_at_the_upper_bound_of_f():
    """0 of 100 tests passed: f's 90 % upper bound solves (1 - f)^100 = 0.1, and the match
    earns -log of it (2.6 nats) beside "a new place"."""
    parts, _, scores, log_new = _scored(0, scanned=True, doubt_unique_scans=True)
    f_up = 1.0 - 0.1 ** (1 / 100)
    assert parts.association.new_place.look_alike_upper == pytest.approx(f_up, rel=1e-9)
    assert scores == {1: pytest.approx(-5.0 - math.log(f_up)), None: pytest.approx(log_new)}
    # Once a look-alike is seen the lower bound rules, doubting or not.
    _, _, seen, _ = _scored(30, scanned=True, doubt_unique_scans=True)
    _, _, plain, _ = _scored(30, scanned=True)
    assert seen == plain


def test_the_edge_prior_scores_the_new_place():
    parts, h, scores, log_new = _scored(30, scanned=True, log_edge=-4.0)
    want = math.log(0.9 * math.exp(-4.0) + 0.1 * math.exp(parts.association.log_place(h)))
    assert log_new == pytest.approx(want) and scores[None] == pytest.approx(want)


def test_a_known_move_earns_the_scan_term_a_match_earns():
    """An arrival that a hypothesis says is mapped node 1 (a known move) repeats node 1's scan
    as a match would: ``-log f`` when the scan passes, ``log(p / gamma_s)`` less (down to the
    near-miss floor) when it fails, nothing where scans are unique. (Without the failure
    floor; with it, see the next test.)"""
    from hsslam.associate import NodeSignature

    parts, h, _, _ = _scored(30, scanned=False, scan_failure_floor=False)
    f = parts.association.new_place.look_alike
    arrival = obs(ANGLES_B, 0)
    assert parts.association.known_scan(arrival, h.signatures[1], 0.0) == pytest.approx(
        -math.log(f), rel=1e-12
    )
    other = Scan(np.full(16, 8.0), -math.pi, 2 * math.pi / 16, 10.0)
    unlike = NodeSignature(np.array(ANGLES_B), "meet", other)
    cfg = parts.config.association
    floor = math.log(cfg.scan_near_miss)
    assert parts.association.known_scan(arrival, unlike, 0.0) == pytest.approx(
        -math.log(f) + floor, rel=1e-12
    )
    unique, h2, _, _ = _scored(0, scanned=False)
    assert unique.association.known_scan(arrival, h2.signatures[1], 0.0) == 0.0


def test_with_the_failure_floor_a_known_moves_failed_scan_scores_a_clear_failure():
    """The default ``scan_failure_floor``: a known move whose scan fails outright scores the
    likelihood ratio of a clear failure, ``log(gamma_s / (1 - f))`` (the same place fails with
    probability ``gamma_s``, another with ``1 - f``), not ``-log f`` plus the near-miss floor."""
    from hsslam.associate import NodeSignature

    parts, h, _, _ = _scored(30, scanned=False)
    assert parts.config.association.scan_failure_floor
    f = parts.association.new_place.look_alike
    arrival = obs(ANGLES_B, 0)
    other = Scan(np.full(16, 8.0), -math.pi, 2 * math.pi / 16, 10.0)
    unlike = NodeSignature(np.array(ANGLES_B), "meet", other)
    gamma_s = parts.config.association.gamma_s
    assert parts.association.known_scan(arrival, unlike, 0.0) == pytest.approx(
        math.log(gamma_s / (1 - f)), rel=1e-12
    )
    assert parts.association.known_scan(arrival, h.signatures[1], 0.0) == pytest.approx(
        -math.log(f), rel=1e-12
    )


def test_a_known_move_among_several_hypotheses_scores_odometry_and_scan():
    parts, h, _, _ = _scored(30, scanned=False)
    f = parts.association.new_place.look_alike
    # In h, node 0's slot 0 leads to node 1 (entered by its slot 0), 10 m east.
    t = traversal(0, 0, obs(ANGLES_B, 0))
    odo = np.array([10.0, 0.0, 0.0])
    (moved,) = parts.stepper.advance(h, t, odo, ODO_COV, several=True, record=False)
    assert moved.arrivals[-1].outcome == "known" and moved.arrivals[-1].map_node == 1
    # The innovation is 0; its covariance the traversal's (node poses near-certain) with the
    # variances of the two fitted headings (each angle_sigma^2 / 3 for three edges).
    s = ODO_COV + np.diag([0.0, 0.0, 2 * ANGLE_SIGMA**2 / 3])
    want = -0.5 * math.log(np.linalg.det(2 * math.pi * s)) - math.log(f)
    assert moved.score == pytest.approx(want, abs=1e-6)


@pytest.mark.parametrize("on", [True, False])
def test_a_drive_leaves_its_edge_shape_for_a_copys_prediction(on):
    """With ``repeat_odometry`` every drive records its edge-frame odometry and covariance
    under the (node, slot) it left; a continuation through that slot's counterpart is then
    credited with the density of "the same edge" over the new place's odometry density
    (``log r``), and with nothing (0) without the option, the shape, or a drive there."""
    from hsslam.associate.novelty import log_same_edge
    from hsslam.slam.association import Continuation

    parts, h, _, _ = _scored(30, scanned=False, repeat_credit=True, repeat_odometry=on)
    t = traversal(0, 0, obs(ANGLES_B, 0))
    odo = np.array([10.0, 0.0, 0.0])
    shape = (np.array([10.0, 0.1, 0.0]), np.diag([1.0, 1.0, 1e-2]))
    (moved,) = parts.stepper.advance(h, t, odo, ODO_COV, several=True, record=False, shape=shape)
    assert (moved.edge_shapes.get((0, 0)) is shape) == on
    chain = Continuation(0, 1, Alignment(0.0, (0, 1, 2), 0.0), True, slot=0)
    here = (np.array([10.3, -0.2, 0.05]), np.diag([0.5, 0.5, 1e-2]))
    got = parts.association._copy_odometry(moved, chain, here, -4.0)
    want = log_same_edge(here[0], here[1], shape[0], shape[1]) + 4.0 if on else 0.0
    assert got == pytest.approx(want, rel=1e-12)
    assert parts.association._copy_odometry(moved, chain, None, -4.0) == 0.0
    other = Continuation(0, 1, Alignment(0.0, (0, 1, 2), 0.0), True, slot=1)
    assert parts.association._copy_odometry(moved, other, here, -4.0) == 0.0


@pytest.mark.parametrize(("dy", "flag"), [(5.4, None), (5.7, "chi2")])
def test_a_known_move_outside_the_gate_flags_its_hypothesis(dy, flag):
    """A known move to node 1 (10 m east) whose odometry says ``(10, dy)``: the innovation is
    ``dy`` across the 1 m sigma (the departure is node 0's first visit, whose heading is exact;
    the arrival heading's variance turns about node 1 and adds nothing across), so ``d2`` is
    29 at 5.4 m (p = 3e-6, inside the gate of ``gamma_o = 1e-6``, d2 < 30.7) and 32 at 5.7 m
    (outside: the hypothesis is flagged ``chi2`` for the tracker to drop). With one hypothesis
    alive the move is not tested at all."""
    from scipy.stats import chi2

    for several in (True, False):
        parts, h, _, _ = _scored(30, scanned=False)
        t = traversal(0, 0, obs(ANGLES_B, 0))
        odo = np.array([10.0, dy, 0.0])
        test = parts.frontend.odometry_test(h.graph, h.visit, odo, ODO_COV, 3)
        gate = test.gate(1, Alignment(0.0, (0, 1, 2), 0.0))
        (moved,) = parts.stepper.advance(h, t, odo, ODO_COV, several=several, record=False)
        assert moved.arrivals[-1].outcome == "known" and moved.arrivals[-1].map_node == 1
        assert moved.flag == (flag if several else None)
    assert gate.d2 == pytest.approx(dy**2, rel=1e-6)
    assert (gate.p_value <= parts.config.association.gamma_o) == (flag == "chi2")
    assert gate.p_value == pytest.approx(chi2.sf(gate.d2, 3), rel=1e-9)


@pytest.mark.parametrize(
    ("loop", "slots", "flag"),
    [((0, 2), (1, 3), "planarity"), ((0, 1), (2, 3), None)],
    ids=["interleaved", "nested"],
)
def test_a_closure_that_makes_the_map_non_planar_flags_its_fork(loop, slots, flag):
    """A degree-4 node with a street that leaves by one slot and comes back by another (a
    self-loop, ``loop``); the robot leaves by ``slots[0]`` and an interpretation says it came
    back by ``slots[1]``. Two loops whose slots interleave (0-2 and 1-3) cannot be drawn in
    the plane without crossing (genus 1): the fork is flagged ``planarity``; nested loops
    (0-1, 2-3) are planar and the fork is clean. The parent is never changed."""
    from hsslam.associate import Decision
    from hsslam.slam import genus
    from hsslam.slam.association import Interpretation

    parts = Parts(SLAMConfig(multi_hypothesis=True))
    h = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    parts.backend.start(h, obs(ANGLES_C, None))
    h.belief.link(0, loop[0], 0, loop[1], 10.0)
    t = traversal(0, slots[0], obs(ANGLES_C, slots[1]))
    move = _Move(t, h.visit, slots[0], np.zeros(3), ODO_COV)
    back = Interpretation(0, Alignment(0.0, (0, 1, 2, 3), 0.0), -2.0)
    child = parts.stepper._child(h, move, Decision("match", None), back)
    assert child is not None and child is not h
    assert child.belief.neighbour(0, slots[0]) == (0, slots[1])
    assert genus(child.belief) == (1 if flag else 0)
    assert child.flag == flag and child.score == -2.0
    assert h.flag is None and h.belief.neighbour(0, slots[0]) is None


def test_with_the_failure_floor_a_clearly_failed_scan_is_still_an_interpretation():
    """``scan_failure_floor``: a match whose scan failed outright (p = 0) is scored at the
    ratio of a clear failure, ``log(gamma_s / (1 - f))``, as is a known move whose scan fails;
    without it the match is no interpretation."""
    from hsslam.associate import Decision, NodeSignature
    from hsslam.associate.records import Hypothesis

    failed = Hypothesis(1, Alignment(0.0, (0, 1, 2), 0.0), 1.0, 0.6, 0.0, -5.0)
    decision = Decision("new", None, scan_missed=(failed,))
    for floor in (False, True):
        parts = Parts(SLAMConfig(multi_hypothesis=True, scan_failure_floor=floor))
        parts.association.new_place.record([True] * 30 + [False] * 70)
        f = parts.association.new_place.look_alike
        h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
        out, _ = parts.association.interpretations(h, decision)
        scores = {i.node: i.log_likelihood for i in out}
        gamma_s = parts.config.association.gamma_s
        if floor:
            assert scores[1] == pytest.approx(-5.0 + math.log(gamma_s / (1 - f)), rel=1e-12)
        else:
            assert 1 not in scores
        other = Scan(np.full(16, 8.0), -math.pi, 2 * math.pi / 16, 10.0)
        unlike = NodeSignature(np.array(ANGLES_B), "meet", other)
        known = parts.association.known_scan(obs(ANGLES_B, 0), unlike, 0.0)
        near = -math.log(f) + math.log(parts.config.association.scan_near_miss)
        want = math.log(gamma_s / (1 - f)) if floor else near
        assert known == pytest.approx(want, rel=1e-12)


# --- HypothesisTracker: forks, a topology drop, a commit; ratio and bound --------------------


def test_two_interpretations_fork_and_a_known_move_commits_one():
    """An arrival that looks like open node 1 (at its pose) is a match or a new place: two
    hypotheses. The robot then leaves by the edge that, in the match, leads back to node 0
    (degree 3) and arrives at a degree-4 node: the match is contradicted and dropped, the new
    place is committed."""
    parts = Parts(SLAMConfig(scan_test=False, multi_hypothesis=True))
    first = parts.hypothesis([(10.0, 0.0)])
    tracker = HypothesisTracker(parts.config, parts.stepper, first)
    tracker.step(traversal(0, 1, obs(ANGLES_B, 1)), np.array([10.0, 0.0, 0.0]), ODO_COV)
    assert len(tracker.alive) == 2
    match, new = tracker.alive
    assert [(a.outcome, a.map_node) for a in match.arrivals] == [("match", 1)]
    assert [(a.outcome, a.map_node) for a in new.arrivals] == [("new", 2)]
    assert match.score > new.score
    stats = tracker.stats()
    assert (stats.forks, stats.max_alive, stats.commits) == (1, 2, 0)

    tracker.step(traversal(1, 0, obs(ANGLES_C, 0)), np.array([10.0, 0.0, 0.0]), ODO_COV)
    (best,) = tracker.alive
    assert [(a.outcome, a.map_node) for a in best.arrivals] == [("new", 2), ("new", 3)]
    assert best.score == 0.0
    stats = tracker.stats()
    assert stats.pruned["topology"] == 1 and stats.commits == 1
    assert sum(stats.pruned.values()) == 1


class _Scripted:
    """A stepper that turns the first live hypothesis into hand-scored, hand-flagged ones."""

    def __init__(self, children: list[tuple[float, str | None]]) -> None:
        self.children = children
        self.pruned: Counter[str] = Counter()
        self.forks = 0
        self.superseded = []
        self.scans_unique = False

    def settle_far(self, look_alike):
        pass

    def advance(
        self, h, t, odo, cov, *, several, record, log_edge=None, live=True, rivals=None, shape=None
    ):
        if not record:
            return []
        out = []
        for score, flag in self.children:
            c = h.fork()
            c.score, c.flag = score, flag
            out.append(c)
        return out


def _tracked(children, **config):
    first = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    stepper = _Scripted(children)
    tracker = HypothesisTracker(SLAMConfig(**config), stepper, first)
    tracker.step(traversal(0, 0, obs(ANGLES_B, 0)), np.zeros(3), ODO_COV)
    return tracker, stepper.pruned


def test_ratio_and_bound_prune_on_scores():
    # log(100) = 4.6: -5 and -20 fall below the ratio; of the three left the bound keeps two.
    tracker, pruned = _tracked(
        [(-4.0, None), (0.0, None), (-20.0, None), (-1.0, None), (-5.0, None)],
        hypothesis_ratio=100.0,
        max_hypotheses=2,
    )
    assert [h.score for h in tracker.alive] == [0.0, -1.0]
    assert (pruned["ratio"], pruned["bound"]) == (2, 1)


def test_flagged_hypotheses_go_first_and_a_lone_survivor_is_committed():
    tracker, pruned = _tracked([(5.0, "chi2"), (3.0, "planarity"), (-1.0, None)])
    (h,) = tracker.alive
    assert h.flag is None and h.score == 0.0  # committed: the score is reset
    assert (pruned["chi2"], pruned["planarity"], pruned["ratio"]) == (1, 1, 0)
    assert tracker.commits == 1
    # Only flagged ones: they are kept (some interpretation must remain), ranked by score.
    tracker, pruned = _tracked([(1.0, "chi2"), (2.0, "planarity")])
    assert [h.flag for h in tracker.alive] == ["planarity", "chi2"]
    assert sum(pruned.values()) == 0


class _Story:
    """A stepper that follows a script: ``(label, move) -> [(child label, score added)]``,
    ``[]`` a contradiction (labels ride on the hypotheses as an attribute)."""

    def __init__(self, script: dict[tuple[str, int], list[tuple[str, float]]]) -> None:
        self.script = script
        self.pruned: Counter[str] = Counter()
        self.forks = 0
        self.superseded = []
        self.last_contradiction = "scripted"
        self.move = 0
        #: Moves from which scans count as shown unique.
        self.unique_from: int | None = None
        self.scans_unique = False

    def settle_far(self, look_alike):
        pass

    def advance(
        self, h, t, odo, cov, *, several, record, log_edge=None, live=True, rivals=None, shape=None
    ):
        out = []
        self.scans_unique = self.unique_from is not None and t.step >= self.unique_from
        for label, delta, *flag in self.script[(h.label, t.step)]:
            c = h.fork()
            c.label, c.score = label, h.score + delta
            c.flag = None if not flag or flag[0] == "doubted" else flag[0]
            c.doubted = c.doubted or flag == ["doubted"]
            out.append(c)
        if not out:
            self.pruned["topology"] += 1
        return out


def _story(script, moves: int, unique_from: int | None = None, **config) -> HypothesisTracker:
    first = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    first.label = "root"
    story = _Story(script)
    story.unique_from = unique_from
    tracker = HypothesisTracker(SLAMConfig(**config), story, first)
    for k in range(moves):
        tracker.step(traversal(k, 0, obs(ANGLES_B, 0)), np.zeros(3), ODO_COV)
    return tracker


def test_a_contradiction_of_every_live_hypothesis_revives_the_latest_pruned_and_replays():
    """Move 0 forks A, B, C; A is 20 nats behind and the ratio (13.8 nats) prunes it. Move 1
    forks B into B1 and D (30 behind: pruned). Move 2 contradicts B1, C1 and (on replay) D: the
    latest pruned, D, fails, and A, pruned before it, is replayed through moves 1 and 2."""
    script = {
        ("root", 0): [("A", -20.0), ("B", 0.0), ("C", -1.0)],
        ("B", 1): [("B1", 0.0), ("D", -30.0)],
        ("C", 1): [("C1", 0.0)],
        ("B1", 2): [],
        ("C1", 2): [],
        ("D", 2): [],
        ("A", 1): [("A1", -2.0)],
        ("A1", 2): [("A2", -1.0)],
    }
    tracker = _story(script, 3)
    (h,) = tracker.alive
    assert h.label == "A2" and h.score == 0.0  # the lone survivor is committed
    stats = tracker.stats()
    assert stats.revivals == 1
    assert stats.pruned["ratio"] == 2 and stats.pruned["topology"] == 3
    assert not tracker._pool  # both groups were used up


def test_revived_scores_stay_comparable_across_a_commit():
    """A and B are pruned together at move 0 (A 1 nat ahead of B); move 1 commits C (its
    score goes to the offset), move 2 contradicts it. On revival A and B are both alive again,
    replayed through moves 1 and 2, and keep their order and their 1-nat gap."""
    script = {
        ("root", 0): [("C", 0.0), ("A", -15.0), ("B", -16.0)],
        ("C", 1): [("C1", -3.0)],
        ("C1", 2): [],
        ("A", 1): [("A1", 0.0)],
        ("B", 1): [("B1", 0.0)],
        ("A1", 2): [("A2", 0.0)],
        ("B1", 2): [("B2", 0.0)],
    }
    tracker = _story(script, 3)
    assert [h.label for h in tracker.alive] == ["A2", "B2"]
    a, b = tracker.alive
    assert a.score - b.score == pytest.approx(1.0)
    assert a.score == pytest.approx(-15.0 - (-3.0))  # against C1's committed score


def test_when_every_live_hypothesis_is_flagged_the_pool_is_asked_and_a_clean_one_wins():
    """Move 0 forks B (kept) and A (20 nats behind: pruned). At move 2 B's only child is
    flagged (a known move's scan failed): A, replayed through moves 1 and 2, is clean and
    takes over although its score is lower; B2 goes to the pool in its place."""
    script = {
        ("root", 0): [("B", 0.0), ("A", -20.0)],
        ("B", 1): [("B1", 0.0)],
        ("B1", 2): [("B2", 0.0, "scan")],
        ("A", 1): [("A1", -1.0)],
        ("A1", 2): [("A2", -1.0)],
    }
    tracker = _story(script, 3)
    (h,) = tracker.alive
    assert h.label == "A2" and h.flag is None
    stats = tracker.stats()
    assert stats.revivals == 1 and stats.pruned["scan"] == 1 and stats.pruned["ratio"] == 1
    assert [g.hypothesis.label for g in tracker._pool] == ["B2"]


def test_a_flagged_lone_hypothesis_is_kept_when_the_pool_has_nothing_better():
    """A (pruned by its flag at move 0) is replayed at move 1 and flagged too: it is no
    better explanation, so B1 is kept alone and A1 goes back to the pool."""
    script = {
        ("root", 0): [("B", 0.0), ("A", -1.0, "planarity")],
        ("B", 1): [("B1", -5.0, "scan")],
        ("A", 1): [("A1", 0.0, "chi2")],
    }
    tracker = _story(script, 2)
    assert [h.label for h in tracker.alive] == ["B1"]
    assert tracker.stats().revivals == 0
    assert [(g.move, g.hypothesis.label) for g in tracker._pool] == [(1, "A1")]


def test_a_hypothesis_a_forced_closure_replaced_is_pooled_as_before_the_move():
    """The stepper sets aside the hypothesis it forced a closure on; the tracker pools it as
    pruned by the move before, so that a revival replays the forced move itself."""

    class _Forcing(_Story):
        def advance(
            self,
            h,
            t,
            odo,
            cov,
            *,
            several,
            record,
            log_edge=None,
            live=True,
            rivals=None,
            shape=None,
        ):
            if live and t.step == 1:
                self.superseded.append(h)
                c = h.fork()
                c.label = "forced"
                return [c]
            return super().advance(h, t, odo, cov, several=several, record=record, live=live)

    first = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    first.label = "root"
    script = {
        ("root", 0): [("A", 0.0)],
        ("forced", 2): [("F2", 0.0, "scan")],
        ("A", 1): [("A1", 0.0)],  # the move unforced, on replay
        ("A1", 2): [("A2", 0.0)],
    }
    tracker = HypothesisTracker(SLAMConfig(), _Forcing(script), first)
    for k in range(3):
        tracker.step(traversal(k, 0, obs(ANGLES_B, 0)), np.zeros(3), ODO_COV)
    assert [h.label for h in tracker.alive] == ["A2"]


@pytest.mark.parametrize("pool", [0, 64])
def test_a_run_ends_when_no_pruned_hypothesis_survives(pool):
    script = {
        ("root", 0): [("A", 0.0), ("B", -20.0)],
        ("A", 1): [],
        ("B", 1): [],
    }
    with pytest.raises(SLAMError, match="traversal 1: every map hypothesis was contradicted"):
        _story(script, 2, revival_pool=pool)


def test_the_pool_keeps_only_the_moves_a_replay_needs():
    script = {("root", 0): [("A", 0.0)]}
    script.update({("A", k): [("A", 0.0)] for k in range(1, 6)})
    tracker = _story(script, 6)
    assert not tracker._pool and not tracker._moves and tracker._first_move == 6


# --- End to end -----------------------------------------------------------------------------


def test_a_100_node_world_at_u_02_is_mapped_right():
    """Seeds 0-5 all map this world right (481-503 arrivals); seed 0 is pinned so that a change
    of any decision shows in the arrival count."""
    r = run(
        WorldSpec(size_m=2400, nodes=100, seed=0), uncertainty=0.2, seed=0, out=None, progress=False
    )
    s = r.summary
    assert s["success_rate"] == 1.0 and s["map_correct"] is True
    assert (s["gvg_nodes"], s["mapped_nodes"], s["arrivals"]) == (106, 106, 482)
    assert s["associations"] == {
        "correct": 173,
        "false_match": 0,
        "missed_match": 0,
        "ambiguous": 0,
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    ("association", "arrivals", "forks", "alive", "chain"),
    [
        ({}, 465, 356, 16, (18, 9)),
        ({"repeat_credit": True, "max_hypotheses": 24}, 457, 479, 24, (16, 7)),
        ({"reserve_lineages": 1}, 424, 655, 17, (11, 5)),
        ({"exclusion": True}, 442, 402, 16, (22, 12)),
        (
            {"repeat_credit": True, "repeat_odometry": True, "exclusion": True},
            448,
            377,
            16,
            (19, 10),
        ),
    ],
)
def test_an_identical_block_world_at_u_02_keeps_its_decisions(
    association, arrivals, forks, alive, chain
):
    """Where every crossing of a kind looks the same the multi-hypothesis association does
    the work (forks, commits, prunes), and a change meant to keep decisions can still move
    them (one did, unnoticed, two stops back). This world (60 GVG nodes, the hook's) is cheap
    enough to pin: the arrival and fork counts move with any decision. The defaults, and the
    repeat credit with 24 alive. The repeat rate's chain tests are made either way (they say
    how much the world repeats); only with ``repeat_credit`` do they score. With the reserve
    the separating moves drive against it, which changes the course (without them the
    defaults' 465 arrivals and chain tests). The exclusion, alone and with the copy model
    (``repeat_odometry``): each maps this world right on its own course."""
    config = SLAMConfig().with_overrides(association=association)
    r = run(
        WorldSpec(size_m=1500, nodes=60, seed=7, blocks="identical"),
        uncertainty=0.2,
        seed=7,
        config=config,
        out=None,
        progress=False,
    )
    s = r.summary
    assert s["success_rate"] == 1.0 and s["map_correct"] is True
    assert (s["gvg_nodes"], s["mapped_nodes"], s["arrivals"]) == (67, 67, arrivals)
    assert s["associations"]["correct"] == 108
    assert (s["hypotheses"]["forks"], s["hypotheses"]["max_alive"]) == (forks, alive)
    place = s["new_place_test"]
    assert (place["repeat_tests"], place["repeat_passes"]) == chain
    tests, passes = chain
    assert place["repeat_rate"] == pytest.approx(beta.ppf(0.1, passes, tests - passes + 1))


#: The shipped run's replay, ``(outcome, map_node)`` per arrival. Taken from the current code;
#: it equals the output of b815adf, the last commit before the SLAM became a package of parts
#: (replayed there and compared).
SMALL_RUN_DECISIONS = [
    ("new", 1), ("known", 0), ("new", 2), ("known", 0), ("new", 3), ("known", 0),
    ("known", 3), ("match", 2), ("known", 3), ("new", 4), ("known", 3), ("match", 1),
    ("known", 3), ("known", 4), ("new", 5), ("known", 4), ("new", 6), ("known", 4),
    ("new", 7), ("known", 4), ("known", 6), ("match", 5), ("known", 6), ("match", 7),
    ("known", 6), ("known", 5), ("match", 2), ("known", 5), ("known", 4), ("known", 7),
    ("match", 1), ("known", 7),
]  # fmt: skip


def test_the_shipped_replay_keeps_its_decisions(tmp_path):
    data = ROOT / "data"
    replay(
        data / "small_run" / "run.mcap",
        out=tmp_path,
        map_path=data / "small_world" / "map.yaml",
        progress=False,
    )
    with open(tmp_path / "associations.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["outcome"], int(r["map_node"])) for r in rows] == SMALL_RUN_DECISIONS


def test_when_scans_are_shown_unique_a_doubted_new_place_gives_way_to_the_match():
    """Move 0: "a new place" (N, doubted: a match's scan passed while the look-alike rate was
    in doubt) leads, the match M is 20 nats behind and pruned by the ratio. Move 1 shows scans
    unique: N's line is settled (the place was the mapped one), M is revived and replayed."""
    script = {
        ("root", 0): [("N", 0.0, "doubted"), ("M", -20.0)],
        ("N", 1): [("N1", 0.0)],
        ("M", 1): [("M1", -1.0)],
    }
    tracker = _story(script, 2, unique_from=1)
    assert [h.label for h in tracker.alive] == ["M1"]
    assert tracker.stats().revivals == 1 and not tracker._pool
    # Not yet shown unique: N1 leads, M waits in the pool.
    tracker = _story(script, 2)
    assert [h.label for h in tracker.alive] == ["N1"]
    assert [g.hypothesis.label for g in tracker._pool] == ["M"]


def test_when_scans_are_shown_unique_doubted_graves_leave_the_pool_and_live_ones_go():
    """The match M leads and the doubted new place N waits in the pool: the pool forgets N
    when scans are shown unique. A doubted live one (D) is dropped beside an undoubted one."""
    script = {
        ("root", 0): [("M", 0.0), ("N", -20.0, "doubted"), ("D", -1.0, "doubted")],
        ("M", 1): [("M1", 0.0)],
        ("D", 1): [("D1", 0.0)],
    }
    tracker = _story(script, 2, unique_from=1)
    assert [h.label for h in tracker.alive] == ["M1"]
    assert not tracker._pool and tracker.stats().pruned["scan"] == 1


def test_before_any_test_against_other_places_a_known_moves_scan_is_no_evidence():
    """With no test yet, f's upper bound is 1 (every place may pass): a known move's scan
    scores 0 whether it passes or fails (a failure's ratio log(gamma_s / (1 - f)) has no
    meaning there)."""
    from hsslam.associate import NodeSignature

    parts = Parts(SLAMConfig(multi_hypothesis=True))
    h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
    assert parts.association.new_place.look_alike_upper == 1.0
    arrival = obs(ANGLES_B, 0)
    other = Scan(np.full(16, 8.0), -math.pi, 2 * math.pi / 16, 10.0)
    unlike = NodeSignature(np.array(ANGLES_B), "meet", other)
    assert parts.association.known_scan(arrival, h.signatures[1], 0.0) == 0.0
    assert parts.association.known_scan(arrival, unlike, 0.0) == 0.0


def test_an_unmatched_arrival_is_recognized_by_a_mapped_node_of_its_kind_whose_scan_passes():
    """``Association.recognized``: MLDA matched nothing, yet the scan passes against a mapped
    node of the arrival's degree and type (one MLDA did not test). A scan unlike every mapped
    one, a degree no mapped node has, or an arrival MLDA did match are not recognitions."""
    from hsslam.associate import Decision
    from hsslam.associate.records import Hypothesis

    parts = Parts(SLAMConfig(multi_hypothesis=True))
    h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
    assoc = parts.association
    assert assoc.recognized(h, obs(ANGLES_B, 0), Decision("new", None))
    far = Scan(np.full(16, 9.0), -math.pi, 2 * math.pi / 16, 10.0)
    unlike = Observation(3, "meet", np.array(ANGLES_B), 0, far)
    assert not assoc.recognized(h, unlike, Decision("new", None))
    assert not assoc.recognized(h, obs(ANGLES_C, 0), Decision("new", None))
    match = Hypothesis(1, Alignment(0.0, (0, 1, 2), 0.0), 1.0, 0.6, 1.0, -5.0)
    assert not assoc.recognized(h, obs(ANGLES_B, 0), Decision("match", None, passing=(match,)))
