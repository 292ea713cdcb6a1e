"""The perception faults the SLAM may be told: missed nodes (association.missed_nodes, on the
plus world) and clutter (association.scan_clutter)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsslam.config import SLAMConfig
from hsslam.pipeline import slam_for
from hsslam.robot import RobotParams, Simulator
from hsslam.robot.faults import PerceptionFaults
from hsslam.slam.records import traversal_length
from hsslam.slam.stepper import straightest_way, ways_through
from hsslam.world.analytic import plus_world

from .helpers import told_fault_run
from .test_robot import plus_gvg


@given(
    st.lists(st.floats(-3.14, 3.14), min_size=2, max_size=7, unique=True).map(sorted),
    st.data(),
)
def test_the_straightest_way_is_the_least_turn_from_the_arrival_heading(angles, data):
    angles = np.array(angles)
    entry = data.draw(st.integers(0, len(angles) - 1))
    way = straightest_way(angles, entry)
    assert way is not None and way != entry
    turn = np.abs((angles - angles[entry] - math.pi + math.pi) % (2 * math.pi) - math.pi)
    others = [k for k in range(len(angles)) if k != entry]
    assert turn[way] == pytest.approx(min(turn[k] for k in others), abs=1e-9)


def test_a_dead_end_has_no_way_on():
    assert straightest_way(np.array([0.3]), 0) is None


PARAMS = dict(angle_sigma=0.0, range_sigma=0.01, k_r=1e-4, k_l=1e-4)


def _sims(seed=0):
    """One simulator that never misses a node and one that misses every one, same world."""
    exact = RobotParams(**PARAMS)
    blind = RobotParams(**PARAMS, faults=PerceptionFaults(missed_nodes=1.0))
    return (
        lambda start: Simulator(plus_world(), plus_gvg(), exact, seed=seed, start_node=start),
        lambda start: Simulator(plus_world(), plus_gvg(), blind, seed=seed, start_node=start),
        exact,
    )


def _continue(sim, previous):
    """``sim`` standing where ``previous`` stopped, with its heading (the SLAM's visit)."""
    assert sim.node == previous.node
    sim._pose = previous.pose  # (a simulator starts with heading 0)
    return sim


def _slam(params, miss):
    config = SLAMConfig.from_dict({"association": {"missed_nodes": miss}})
    return slam_for(params, config, 0.2, seed=0)


def _drive(slam, sim, slot_towards):
    """Leave through the observation edge that points at world node ``slot_towards``."""
    gvg = sim.gvg
    here = sim.node
    target = np.array(gvg.node(slot_towards).xy) - np.array(gvg.node(here).xy)
    obs = sim.observe()
    heading = sim.pose[2]
    want = math.atan2(target[1], target[0]) - heading
    diffs = np.abs((np.asarray(obs.edge_angles) - want + math.pi) % (2 * math.pi) - math.pi)
    t = sim.traverse(int(np.argmin(diffs)))
    return t, slam.process(t)


@pytest.mark.parametrize("miss", [0.0, 0.05])
def test_driving_through_a_known_node_undetected_is_the_known_move_beyond(miss):
    exact, blind, params = _sims()
    sim = exact(1)  # the east end
    slam = _slam(params, miss)
    slam.start(sim.observe())
    _drive(slam, sim, 0)  # to the centre: a new node
    _drive(slam, sim, 3)  # to the west end: a new node
    east, centre, west = 0, 1, 2
    assert slam.current_node == west
    # Back east along the known edge, through the centre undetected: the robot stops at the
    # east end, a dead end where the map expects the centre (degree 4).
    sim2 = _continue(blind(3), sim)
    t = sim2.traverse(0)
    assert t.truth.passed == (0,) and t.truth.to_node == 1
    if miss == 0.0:
        with pytest.raises(Exception, match="degree"):
            slam.process(t)
        return
    arrival = slam.process(t)
    assert (arrival.outcome, arrival.map_node) == ("known", east)
    assert len(slam.hypotheses.alive) == 1
    assert slam.hypotheses.best.score == 0.0  # committed
    assert slam.belief.neighbour(west, 0) == (centre, slam.belief.neighbour(west, 0)[1])


def test_a_node_an_earlier_drive_missed_splits_the_edge_it_was_in():
    exact, blind, params = _sims()
    slam = _slam(params, 0.05)
    sim = blind(1)
    slam.start(sim.observe())
    t = sim.traverse(0)  # east end to west end through the centre, undetected: one edge
    assert t.truth.passed == (0,)
    slam.process(t)
    east, west = 0, 1
    assert slam.belief.neighbour(east, 0)[0] == west
    # Back along that edge, detecting the centre this time.
    sim2 = _continue(exact(3), sim)
    arrival = slam.process(sim2.traverse(0))
    assert arrival.outcome == "new"
    centre = arrival.map_node
    b = slam.belief
    assert b.neighbour(west, 0)[0] == centre
    # The centre's straightest way on from the west leads east; its other two are open.
    (on,) = [s for s in range(4) if b.neighbour(centre, s) and b.neighbour(centre, s)[0] == east]
    assert b.neighbour(east, 0) == (centre, on)
    assert sorted(b.unexplored_slots(centre)) == sorted(
        s for s in range(4) if s not in (on, b.neighbour(west, 0)[1])
    )
    # The split edge's lengths add up to the long one's (26 m).
    assert b.neighbour_link(west, 0).length + b.neighbour_link(east, 0).length == pytest.approx(
        26.0, rel=0.02
    )


class _Script:
    """A missed-node stream that misses the meet nodes reached while ``miss`` is true, one
    draw each: ``[True, False]`` drives through the first and stops at the second."""

    def __init__(self, miss: list[bool]) -> None:
        self.miss = list(miss)

    def random(self) -> float:
        return 0.0 if self.miss.pop(0) else 1.0


def test_an_exploring_drive_through_a_mapped_node_is_the_known_move_beyond_it():
    """The 2 x 2 lattice of ``two_piece_grid`` (sides 0 south, 1 west, 3 east, 7 north of
    centre 2). Mapped: 1, 2 (by 1's spoke), 7 (north of 2) and 3 (7's ring edge east). Then
    from 3 through its unexplored spoke the robot drives through the centre undetected and on
    west to 1, entering 1 by its spoke, which is explored: MLDA has no candidate (its
    candidates enter through unexplored slots), and the arrival, a new place next to the
    mapped 1, made a duplicate. With missed nodes told it is the known move 2 -> 1 after the
    new edge 3 -> 2 (``HypothesisStepper._passed_mapped``): 3's spoke is linked to the
    centre's east slot."""
    from hsslam.gvg import extract_gvg
    from hsslam.gvg.pieces import select_piece

    from .helpers import two_piece_grid

    grid = two_piece_grid()
    gvg = select_piece(grid, extract_gvg(grid, largest_only=False)).gvg
    params = RobotParams(**PARAMS, faults=PerceptionFaults(missed_nodes=0.5))
    sim = Simulator(grid, gvg, params, seed=0, start_node=1)
    sim.fault_streams._streams["missed_nodes"] = _Script([False, False, False, True, False])
    slam = _slam(params, 0.05)
    slam.start(sim.observe())
    for target in (2, 7, 3):
        _, arrival = _drive(slam, sim, target)
        assert arrival.outcome == "new"
    west, centre, north, east = 0, 1, 2, 3
    t, arrival = _drive(slam, sim, 2)
    assert t.truth.passed == (2,) and t.truth.to_node == 1
    assert (arrival.outcome, arrival.map_node) == ("known", west)
    b = slam.belief
    link = b.neighbour_link(east, t.slot)
    assert link is not None and link.node == centre
    # The centre's slot towards the east side, and the new leg's length: the drive's less
    # the known centre - west edge (20.0 and 19.5 m of GVG).
    assert b.neighbour(centre, link.slot) == (east, t.slot)
    spoke = next(s for s in range(4) if (b.neighbour(centre, s) or (None,))[0] == west)
    assert link.length == pytest.approx(
        traversal_length(t) - b.neighbour_link(centre, spoke).length, abs=1e-9
    )
    assert link.length == pytest.approx(20.0, rel=0.1)
    assert north not in (link.node, arrival.map_node)


def _drive_edge(slam, sim, target):
    """Leave along the GVG edge to world node ``target`` (its direction 5 m out: a ring edge
    leaves at right angles to the straight line to its far end)."""
    here = sim.node
    edge = next(e for e in sim.gvg.edges if {e.u, e.v} == {here, target})
    poly = edge.polyline if edge.u == here else edge.polyline[::-1]
    along = np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))
    point = poly[1 + int(np.searchsorted(along, 5.0))]
    d = point - np.array(sim.gvg.node(here).xy)
    want = math.atan2(d[1], d[0]) - sim.pose[2]
    angles = np.asarray(sim.observe().edge_angles)
    diffs = np.abs((angles - want + math.pi) % (2 * math.pi) - math.pi)
    t = sim.traverse(int(np.argmin(diffs)))
    return t, slam.process(t)


def test_a_known_move_on_through_two_missed_nodes_is_the_move_beyond_both():
    """The 2 x 2 lattice: mapped 1 (west), 2 (centre), 3 (east), 7 (north) and the edges
    1-2, 2-3, 3-7 and 7-1. Then along the known spoke 1 -> 2 the robot drives through the
    centre and through the east side undetected (two misses in a row) and on along a ring
    edge: the drive is longer than 1-2 and than 1-2-3 by more than the length gate, so the
    reading goes on through both nodes (``_passed_on``) to where it stands, and is among the
    live hypotheses (on a world this small a duplicate of 1 made at the fourth arrival, while
    the look-alike rate was in doubt, explains the drive as a new edge and leads by 2.8
    nats: the reading pays ``log(missed_nodes)`` twice)."""
    from hsslam.gvg import extract_gvg
    from hsslam.gvg.pieces import select_piece

    from .helpers import two_piece_grid

    grid = two_piece_grid()
    gvg = select_piece(grid, extract_gvg(grid, largest_only=False)).gvg
    params = RobotParams(**PARAMS, faults=PerceptionFaults(missed_nodes=0.5))
    sim = Simulator(grid, gvg, params, seed=0, start_node=1)
    sim.fault_streams._streams["missed_nodes"] = _Script([False] * 4 + [True, True, False])
    slam = _slam(params, 0.05)
    slam.start(sim.observe())
    for target, outcome in ((2, "new"), (3, "new"), (7, "new"), (1, "match")):
        _, arrival = _drive_edge(slam, sim, target)
        assert arrival.outcome == outcome
    west, east, north = 0, 2, 3
    t, _ = _drive_edge(slam, sim, 2)
    assert t.truth.passed == (2, 3) and t.truth.to_node == 0  # the south side, not mapped
    readings = [
        h
        for h in slam.hypotheses.alive
        if h.arrivals[-2].outcome == "match"
        and h.arrivals[-2].map_node == west
        and h.arrivals[-1].outcome == "new"
        and h.belief.neighbour(h.arrivals[-1].map_node, t.arrival.arrival_index)[0] == east
    ]
    assert len(readings) == 1
    # The new edge hangs from the east side's unexplored ring slot (not the one to north).
    (h,) = readings
    hang = h.belief.neighbour(h.arrivals[-1].map_node, t.arrival.arrival_index)[1]
    assert h.belief.neighbour(east, hang)[0] != north


def test_the_stated_clutter_reaches_every_scan_test_the_slam_makes():
    from hsslam.associate.scan import clutter_outliers

    params = RobotParams(**PARAMS)
    for c in (0.0, 0.1, 0.25):
        config = SLAMConfig.from_dict({"association": {"scan_clutter": c}})
        slam = slam_for(params, config, 0.2, seed=0)
        assert slam.hypotheses.stepper.association.scan_outliers == clutter_outliers(c)
    with pytest.raises(Exception, match="scan_clutter"):
        SLAMConfig.from_dict({"association": {"scan_clutter": 0.3}})


def test_an_edge_hung_from_a_slot_does_not_end_in_that_slot():
    """The "passed" interpretation of a missed node hangs the arrival's edge from the passed
    node's way on; MLDA's candidates leave out only the departure's own slot, so a match
    entering the hang's node through the hang's slot can come up (the combined faults at
    u = 0.2, sweep seed index 3: ``belief: cannot link slot 2 of node 142 to itself``). It is
    no interpretation: the new place and the other match are kept."""
    from hsslam.associate import Alignment, Decision
    from hsslam.slam.association import Interpretation
    from hsslam.slam.stepper import _Move
    from tests.test_slam_parts import ANGLES_B, ODO_COV, Parts, obs, traversal

    parts = Parts(SLAMConfig(multi_hypothesis=True))
    h = parts.hypothesis([(10.0, 0.0), (0.0, 10.0)])
    hang = (1, 1)  # node 1's slot 1, unexplored
    same_slot = Interpretation(1, Alignment(0.0, (1, 2, 0), 0.0), -1.0)  # enters node 1 by 1
    other = Interpretation(1, Alignment(0.0, (2, 0, 1), 0.0), -2.0)  # node 1 by its slot 2
    new = Interpretation(None, None, -3.0)
    parts.association.decide = lambda *a, **k: Decision("match", None)
    parts.association.interpretations = lambda *a, **k: ([same_slot, other, new], -3.0)
    t = traversal(0, 0, obs(ANGLES_B, 0))
    m = _Move(t, h.visit, 0, np.array([10.0, 0.0, 0.0]), ODO_COV)  # (at node 1)
    kids = parts.stepper._explore_from(h, m, hang, 10.0)
    assert sorted((k.arrivals[-1].outcome, k.arrivals[-1].map_node) for k in kids) == [
        ("match", 1),
        ("new", 3),
    ]


@given(
    st.lists(st.floats(-3.14, 3.14), min_size=2, max_size=6, unique=True).map(sorted),
    st.data(),
    st.floats(0.0, 0.3),
)
def test_the_ways_through_a_node_are_the_straightest_either_way_within_the_tolerance(
    angles, data, tol
):
    angles = np.array(angles)
    way = data.draw(st.integers(0, len(angles) - 1))
    ways = ways_through(angles, way, tol)
    assert ways[0] == straightest_way(angles, way) and way not in ways
    assert len(set(ways)) == len(ways)

    def turn(a, b):
        return abs((angles[b] - angles[a] - math.pi + math.pi) % (2 * math.pi) - math.pi)

    for s in range(len(angles)):
        if s == way:
            continue
        on = turn(way, s) <= min(turn(way, r) for r in range(len(angles)) if r != way) + tol
        back = turn(s, way) <= min(turn(s, r) for r in range(len(angles)) if r != s) + tol
        assert (s in ways) == (on or back)


def test_a_t_entered_from_its_stem_goes_on_into_either_arm():
    """A T's stem has two arms equally straight: which one an undetected drive took is
    not known to the map (its angles are noisy), so both are ways through."""
    tee = np.array([-math.pi, -math.pi / 2, 0.0])  # arms at -pi and 0, the stem at -pi/2
    assert sorted(ways_through(tee, 1, 0.0)) == [0, 2]  # an exact tie
    bent = np.array([-math.pi + 0.03, -math.pi / 2, 0.0])  # the map's noisy angles
    assert ways_through(bent, 1, 0.0) == [2] and sorted(ways_through(bent, 1, 0.05)) == [0, 2]
    # Along the bar: straight on, and back from the stem (which may have turned either way).
    assert ways_through(tee, 0, 0.05) == [2, 1]
    assert ways_through(np.array([0.3]), 0) == []


@pytest.mark.slow
def test_a_node_missed_on_an_edges_first_drive_and_reached_from_its_side_splits_the_edge():
    """Varied 60-node world, u = 0.2, 5 % of the meet nodes driven through undetected,
    told: the run that made a duplicate of every node behind such an edge (diverged at the
    map-growth limit, its first wrong association the 23rd) maps right once an arrival
    through an explored slot may be the far end of the long edge, and once both arms of a
    junction entered near a stem count as ways through."""
    s = told_fault_run({"missed_nodes": 0.05}, seed=1, missed_nodes=0.05)
    assert s["perception_faults"]["drawn"]["meet_nodes_passed"] >= 5
    assert s["map_correct"] is True and s["success_rate"] == 1.0
    assert (s["gvg_nodes"], s["mapped_nodes"]) == (67, 67)


def _length_parts(drive_m: float):
    """Node 0 with a 10 m edge (slot 0) to node 1 east, missed nodes told, an odometry model
    with k = 1e-4 m; a drive of ``drive_m`` along that edge."""
    from hsslam.odometry import OdometryModel
    from hsslam.robot.records import Traversal
    from hsslam.slam.stepper import _Move
    from tests.test_slam_parts import ANGLES_B, ODO_COV, Parts, obs

    parts = Parts(SLAMConfig.from_dict({"association": {"missed_nodes": 0.05}}))
    parts.stepper.odometry = OdometryModel(wheelbase=0.5, k_r=1e-4, k_l=1e-4)
    h = parts.hypothesis([(10.0, 0.0)])
    half = drive_m / 2.0
    enc = np.array([[half, half], [half, half]])
    t = Traversal(0, 0, np.zeros(3), np.eye(3), enc, drive_m, obs(ANGLES_B, 0), None)
    return parts.stepper, h, _Move(t, h.visit, 0, np.array([drive_m, 0.0, 0.0]), ODO_COV)


@pytest.mark.parametrize("drive_m", [10.0, 10.1, 20.0, 5.0])
def test_a_drives_length_against_its_known_edges_says_whether_a_node_was_missed(drive_m):
    """The path length is measured to centimetres where the pose is known to metres: a drive
    as long as its known edge (within the gate) is neither a drive on through the node nor a
    stop at a node inside the edge; only a longer one may be the first, a shorter one the
    second."""
    stepper, h, m = _length_parts(drive_m)
    sd = math.sqrt(2e-4 / 4.0 * (drive_m + 10.0) + 2 * 1e-3**2)
    z = stepper._length_z(h, m)
    assert z == pytest.approx((drive_m - 10.0) / sd, rel=1e-9)
    gate = stepper._length_gate
    assert gate == pytest.approx(math.sqrt(23.928), rel=1e-3)  # chi2.isf(1e-6, 1)
    assert (stepper._passed_through(h, m, 1, 0) == []) == (z < gate)
    inside = stepper._found_inside(h, m, 1, 0)
    assert (inside == []) == (z > -gate)


@pytest.mark.parametrize(("drive_m", "kept"), [(10.0, True), (10.1, True), (20.0, False)])
def test_a_known_move_whose_drive_is_off_its_edges_length_is_not_that_edge(drive_m, kept):
    """A drive twice as long as its known edge is a drive through a missed node (or
    several), never the plain known move, even where the pose gate would pass it: only the
    readings remain, and without one the arrival contradicts the hypothesis."""
    stepper, h, m = _length_parts(drive_m)
    alignment = stepper.frontend.known_alignment(m.t.arrival, h.signatures[1], 0)
    assert alignment is not None
    readings, plain = stepper._weigh_known(h, m, 1, 0, alignment, False, True)
    assert plain is kept
    if not kept and not readings:
        assert stepper.pruned["topology"] == 1
        assert "along known edge 0-1" in stepper.last_contradiction
