"""Tests of hsslam.robot.faults and the faulty simulator: each fault's rate is what was asked
(within its binomial or chi-square spread), the records say what the robot sensed and the
truth what happened, and the faults never touch the simulator's own random stream."""

from __future__ import annotations

import itertools
import math
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import chi2

from hsslam.errors import RobotError
from hsslam.gvg import extract_gvg
from hsslam.gvg.graph import GVG
from hsslam.robot import RobotParams, Simulator, wrap_angle
from hsslam.robot.faults import (
    FALSE_BRANCH_SEPARATION,
    PerceptionFaults,
    apply_clutter,
    check_probability,
    draw_degree_error,
    draw_spurious,
    draw_stop_offset,
    fault_seed,
)
from hsslam.robot.perceived import PerceivedWorld, split_polyline
from hsslam.world.analytic import plus_world
from hsslam.world.grid import OccupancyGrid
from hsslam.world.hse import hse

from .test_robot import plus_gvg


def within_binomial(hits: int, n: int, p: float, sigmas: float = 3.0) -> bool:
    """Whether ``hits`` of ``n`` Bernoulli(``p``) trials is within ``sigmas`` of the mean."""
    return abs(hits - n * p) <= sigmas * math.sqrt(n * p * (1 - p)) + 1e-9


@lru_cache(maxsize=1)
def small_hse() -> tuple[OccupancyGrid, GVG]:
    world = hse(size_m=1500, nodes=60, seed=1)
    return world, extract_gvg(world)


def drive(sim: Simulator, n: int, seed: int) -> list:
    choose = np.random.default_rng(seed)
    return [sim.traverse(int(choose.integers(sim.observe().degree))) for _ in range(n)]


def faulty(n: int, seed: int = 3, **rates: float) -> tuple[Simulator, list]:
    """``n`` random moves on the small HSE with these faults (a coarse scan: faster)."""
    world, gvg = small_hse()
    params = RobotParams(n_beams=24, faults=PerceptionFaults(**rates))
    sim = Simulator(world, gvg, params, seed=seed)
    return sim, drive(sim, n, seed)


# --- parameters ---------------------------------------------------------------------------------


def test_faults_are_off_by_default_and_round_trip():
    assert RobotParams().faults == PerceptionFaults() and not PerceptionFaults().any
    p = RobotParams(faults=PerceptionFaults(missed_nodes=0.05, stop_jitter=2.0))
    back = RobotParams.from_dict(p.to_dict())
    assert back == p and back.faults.any
    old = {k: v for k, v in p.to_dict().items() if k != "faults"}  # a log before faults
    assert RobotParams.from_dict(old).faults == PerceptionFaults()


@given(
    st.builds(
        PerceptionFaults,
        missed_nodes=st.floats(0, 1),
        spurious_nodes=st.floats(0, 1),
        degree_errors=st.floats(0, 1),
        stop_jitter=st.floats(0, 1e3),
        clutter=st.floats(0, 1),
    )
)
def test_any_faults_round_trip_through_the_header_dict(faults):
    assert PerceptionFaults.from_dict(faults.to_dict()) == faults
    assert RobotParams.from_dict(RobotParams(faults=faults).to_dict()).faults == faults


@given(st.floats(allow_nan=True, allow_infinity=True) | st.integers(-5, 5))
def test_a_probability_is_a_finite_number_in_0_1(value):
    ok = math.isfinite(value) and 0 <= value <= 1
    if ok:
        assert check_probability(value, "f") == float(value)
    else:
        with pytest.raises(RobotError, match=r"^f: .*must be a probability in \[0, 1\]$"):
            check_probability(value, "f")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"missed_nodes": 1.5}, "faults.missed_nodes"),
        ({"clutter": float("nan")}, "faults.clutter"),
        ({"degree_errors": -0.1}, "faults.degree_errors"),
        ({"spurious_nodes": True}, "faults.spurious_nodes"),
        ({"stop_jitter": -1.0}, "faults.stop_jitter"),
        ({"stop_jitter": float("inf")}, "faults.stop_jitter"),
    ],
)
def test_bad_fault_rates_name_their_field(kwargs, field):
    with pytest.raises(RobotError, match=field):
        PerceptionFaults(**kwargs)


def test_unknown_fault_field_is_refused():
    with pytest.raises(RobotError, match=r"unknown field 'faults\.blur'"):
        PerceptionFaults.from_dict({"blur": 0.1})


def test_fault_streams_are_apart_from_the_run_seed():
    """Each fault's stream is a child of the run seed with a key of its own: not the run's
    generator, not another fault's, and the same for an int seed and its SeedSequence."""
    first = np.random.default_rng(7).random(4)
    streams = {
        name: np.random.default_rng(fault_seed(7, name)).random(4)
        for name in ("missed_nodes", "spurious_nodes", "degree_errors", "stop_jitter", "clutter")
    }
    assert all(not np.array_equal(s, first) for s in streams.values())
    assert len({s.tobytes() for s in streams.values()}) == 5
    as_ss = np.random.default_rng(fault_seed(np.random.SeedSequence(7), "clutter")).random(4)
    assert np.array_equal(as_ss, streams["clutter"])


# --- each draw against its rate -----------------------------------------------------------------


def test_spurious_nodes_fall_on_p_of_the_edges_in_their_middle_half():
    lengths = np.random.default_rng(0).uniform(20, 200, 400)
    hits, n = 0, 0
    for seed in range(10):
        drawn = draw_spurious(lengths, 0.1, np.random.default_rng(seed))
        hits, n = hits + len(drawn), n + len(lengths)
        for index, s in drawn:
            assert 0.25 * lengths[index] <= s <= 0.75 * lengths[index]
    assert within_binomial(hits, n, 0.1), (hits, n)
    assert draw_spurious(lengths, 0.0, np.random.default_rng(0)) == []


def test_stop_offsets_have_the_stated_sigma_per_axis():
    sigma, n = 2.0, 4000
    rng = np.random.default_rng(1)
    offsets = np.array([draw_stop_offset(sigma, rng) for _ in range(n)])
    stat = float(np.sum(offsets**2) / sigma**2)  # chi-square with 2n degrees of freedom
    assert chi2.ppf(0.00135, 2 * n) < stat < chi2.ppf(0.99865, 2 * n), stat
    assert abs(offsets.mean()) < 3 * sigma / math.sqrt(2 * n)


def test_clutter_shortens_p_of_the_beams_and_only_shortens():
    rng = np.random.default_rng(2)
    ranges = np.where(np.arange(360) % 7 == 0, np.inf, np.linspace(1.0, 40.0, 360))
    hits = 0
    for _ in range(50):
        out, k = apply_clutter(ranges, 80.0, 0.1, rng)
        changed = out != ranges
        assert k == int(changed.sum())
        assert np.all(out[changed] < np.where(np.isfinite(ranges), ranges, 80.0)[changed])
        assert np.all(out[changed] >= 0.0)
        hits += k
    assert within_binomial(hits, 50 * 360, 0.1), hits


def test_degree_errors_come_at_rate_p_half_of_each_kind():
    angles = np.array([0.0, 2.0, -2.0])  # room for a false branch between every pair
    rng = np.random.default_rng(3)
    n, p = 6000, 0.3
    errors = [draw_degree_error(angles, 0, p, rng) for _ in range(n)]
    made = [e for e in errors if e.change != 0]
    assert within_binomial(len(made), n, p), len(made)
    false = [e for e in made if e.false_angle is not None]
    assert within_binomial(len(false), len(made), 0.5), len(false)
    for e in made:
        assert e.hidden != 0  # never the branch the robot came through
        if e.false_angle is not None:
            gap = np.abs(wrap_angle(angles - e.false_angle))
            assert gap.min() >= FALSE_BRANCH_SEPARATION - 1e-9


def test_a_crowded_node_hides_a_branch_and_a_lone_one_sees_a_false_one():
    crowded = np.linspace(-np.pi, np.pi, 12, endpoint=False)  # 30 degrees apart: no room
    rng = np.random.default_rng(4)
    for _ in range(50):
        e = draw_degree_error(crowded, 3, 1.0, rng)
        assert e.false_angle is None and e.hidden not in (None, 3)
        lone = draw_degree_error(np.array([1.0]), 0, 1.0, rng)
        assert lone.hidden is None and lone.false_angle is not None


# --- the simulator under each fault --------------------------------------------------------------


def test_missed_nodes_are_driven_through_at_rate_p():
    p = 0.3
    sim, trs = faulty(300, missed_nodes=p)
    gvg = sim.gvg
    passed = sum(len(t.truth.passed) for t in trs)
    stops = sum(gvg.node(t.truth.to_node).type.value == "meet" for t in trs)
    assert within_binomial(passed, passed + stops, p), (passed, stops)
    for t in trs:
        for node in t.truth.passed:
            assert gvg.node(node).type.value == "meet"
        # The SLAM sees where the robot stopped: that place's degree, one longer edge.
        node = gvg.node(t.truth.to_node)
        assert t.arrival.degree == node.degree
        np.testing.assert_allclose(t.truth.end_pose[:2], node.xy, atol=1e-6)


def test_a_missed_node_is_one_longer_edge_through_the_straightest_branch():
    """Plus world, every meet node missed: from the east end the robot drives straight
    through the centre to the west end (26 m) and the SLAM sees one edge."""
    params = RobotParams(angle_sigma=0.0, range_sigma=0.0, faults=PerceptionFaults(missed_nodes=1))
    sim = Simulator(plus_world(), plus_gvg(), params, seed=0, start_node=1)
    t = sim.traverse(0)
    assert (t.truth.from_node, t.truth.passed, t.truth.to_node) == (1, (0,), 3)
    assert t.length == pytest.approx(26.0, abs=1e-6)
    assert t.arrival.degree == 1 and t.arrival.node_type == "boundary"


def test_spurious_nodes_are_degree_2_places_on_their_edge_every_time():
    params = RobotParams(n_beams=24, faults=PerceptionFaults(spurious_nodes=1.0))
    sim = Simulator(plus_world(), plus_gvg(), params, seed=0)
    out = sim.traverse(3)  # up: stops at the spurious node of that arm
    ph = out.truth.phantom
    assert out.truth.to_node == ph.place < 0 and ph.kind == "pass"
    assert (out.arrival.degree, out.arrival.node_type) == (2, "meet")
    assert 0.25 * 13 <= np.hypot(*ph.xy) <= 0.75 * 13
    np.testing.assert_allclose(out.truth.end_pose[:2], ph.xy, atol=1e-9)
    on = sim.traverse(1 - out.arrival.arrival_index)  # on, away from the centre
    back = sim.traverse(on.arrival.arrival_index)  # and back: the same phantom again
    assert on.truth.to_node == 2 and back.truth.to_node == ph.place
    home = sim.traverse(back.arrival.arrival_index ^ 1)
    assert home.truth.to_node == 0 and home.truth.to_slot == 3


def test_degree_errors_at_rate_p_and_a_false_branch_driven_is_a_dead_end():
    p = 0.2
    sim, _ = faulty(0, degree_errors=p)
    choose = np.random.default_rng(3)
    trs = []
    for _ in range(300):
        t = sim.traverse(int(choose.integers(sim.observe().degree)))
        true_degree = len(sim.perceived.ways(t.truth.to_node))  # stubs driven so far included
        assert t.arrival.degree == true_degree + t.truth.degree_error
        trs.append(t)
    made = sum(t.truth.degree_error != 0 for t in trs)
    assert within_binomial(made, len(trs), p), made
    ends = [t for t in trs if t.truth.phantom is not None]
    assert ends, "no false branch was driven: the test says nothing"
    for t in ends:
        ph = t.truth.phantom
        assert ph.kind == "dead_end" and t.arrival.node_type == "boundary"
        junction = sim.perceived.xy(ph.anchor[0])
        assert np.hypot(*(np.asarray(ph.xy) - junction)) == pytest.approx(ph.offset)
        assert ph.offset == pytest.approx(0.5 * sim.perceived.clearance(ph.anchor[0]))


def test_stops_scatter_with_the_stated_sigma_and_the_scan_is_taken_there():
    sigma = 1.5
    sim, trs = faulty(300, stop_jitter=sigma)
    offsets = np.array([t.truth.stop_offset for t in trs])
    stat = float(np.sum(offsets**2) / sigma**2)
    assert chi2.ppf(0.00135, 2 * len(trs)) < stat < chi2.ppf(0.99865, 2 * len(trs)), stat
    for t in trs:
        place = sim.perceived.xy(t.truth.to_node)
        np.testing.assert_allclose(t.truth.end_pose[:2], place + offsets[t.step], atol=1e-9)
    for a, b in itertools.pairwise(trs):  # the next traversal starts where this one stopped
        np.testing.assert_array_equal(a.truth.end_pose, b.truth.start_pose)


def test_clutter_rate_in_a_run_and_the_other_draws_untouched():
    """Clutter draws from its own stream: encoders and edge angles are those of the same run
    without it, and only the beams it hit differ."""
    p = 0.1
    _, dirty = faulty(120, clutter=p)
    _, clean = faulty(120)
    hits = sum(t.truth.clutter_beams for t in dirty)
    assert within_binomial(hits, 120 * 24, p), hits
    for a, b in zip(dirty, clean, strict=True):
        assert a.encoders.tobytes() == b.encoders.tobytes()
        assert a.arrival.edge_angles.tobytes() == b.arrival.edge_angles.tobytes()
        differ = a.arrival.scan.ranges != b.arrival.scan.ranges
        assert int(differ.sum()) <= a.truth.clutter_beams
        assert np.all(a.arrival.scan.ranges[differ] < b.arrival.scan.ranges[differ])


def test_faulty_runs_are_seeded_bit_for_bit():
    rates = dict(
        missed_nodes=0.1, spurious_nodes=0.1, degree_errors=0.1, stop_jitter=1.0, clutter=0.1
    )
    _, a = faulty(60, seed=5, **rates)
    _, b = faulty(60, seed=5, **rates)
    _, c = faulty(60, seed=6, **rates)
    for ta, tb in zip(a, b, strict=True):
        assert ta.encoders.tobytes() == tb.encoders.tobytes()
        assert ta.arrival.scan.ranges.tobytes() == tb.arrival.scan.ranges.tobytes()
        assert ta.truth.to_node == tb.truth.to_node and ta.truth.passed == tb.truth.passed
    assert any(
        ta.encoders.shape != tc.encoders.shape or not np.array_equal(ta.encoders, tc.encoders)
        for ta, tc in zip(a, c, strict=True)
    )


def test_without_phantoms_the_perceived_world_is_the_gvg():
    gvg = plus_gvg()
    world = PerceivedWorld(gvg)
    for node in gvg.node_ids:
        for slot, way in zip(gvg.node(node).slots, world.ways(node), strict=True):
            polyline, arrival = gvg.follow(node, slot.index)
            assert np.array_equal(way.polyline, polyline) and way.angle == slot.angle
            assert (way.to_place, way.to_way) == (arrival.node, arrival.index)


@given(st.floats(0.0, 1.0))
def test_a_split_polyline_keeps_its_length_and_points(fraction):
    poly = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0], [0.0, 4.0]])
    head, tail = split_polyline(poly, 10.0 * fraction)
    length = lambda p: float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())  # noqa: E731
    assert length(head) == pytest.approx(10.0 * fraction, abs=1e-9)
    assert length(head) + length(tail) == pytest.approx(10.0, abs=1e-9)
    np.testing.assert_array_equal(head[-1], tail[0])


# --- runs and logs -----------------------------------------------------------------------------


def test_a_faulty_runs_log_replays_as_the_same_run(tmp_path):
    """The log's header holds the faults (robot.faults) and its records what the robot
    sensed, so the replay makes the same decisions and the same accounts of the faults."""
    from hsslam.logs import read_run_log
    from hsslam.pipeline import WorldSpec, replay, run
    from tests.helpers import ROOT

    faults = PerceptionFaults(spurious_nodes=0.2, stop_jitter=0.5, clutter=0.05)
    world = WorldSpec(map=ROOT / "data" / "small_world" / "map.yaml")
    live = run(
        world, uncertainty=0.05, seed=3, out=tmp_path / "live", progress=False, faults=faults
    )
    header = read_run_log(tmp_path / "live" / "run.mcap").header
    assert RobotParams.from_dict(header.robot).faults == faults
    again = replay(tmp_path / "live" / "run.mcap", out=tmp_path / "again", progress=False)
    assert [(a.outcome, a.map_node) for a in again.slam_report.arrivals] == [
        (a.outcome, a.map_node) for a in live.slam_report.arrivals
    ]
    for key in ("perception_faults", "associations", "map_correct", "node_ate_m"):
        assert again.summary[key] == live.summary[key], key
    drawn = live.summary["perception_faults"]["drawn"]
    assert drawn["spurious_nodes"] >= 1 and drawn["cluttered_beams"] > 0
    assert drawn["stop_offset_rms_m"] > 0


def test_a_wrong_association_at_a_phantom_is_drawn_to_the_phantoms_place():
    """map.png marks a wrong association with a dashed line to its true place; where that
    place is a phantom (a spurious node), the line ends at the phantom's position."""
    import matplotlib

    matplotlib.use("Agg")
    from types import SimpleNamespace

    import matplotlib.pyplot as plt

    from hsslam.eval.metrics import RunMetrics
    from hsslam.plot.run import _draw_wrong_associations
    from hsslam.records import Arrival
    from hsslam.robot.records import Phantom

    gvg = SimpleNamespace(graph={0: None})
    phantom = Phantom(-1, "pass", (30.0, 40.0), (0, 1, 0), 5.0)
    slam = SimpleNamespace(arrivals=[Arrival(0, True, "match", 7)])
    metrics = RunMetrics(None, 0.0, False, 0.0, [-1], ["false_match"])
    fig, ax = plt.subplots()
    _draw_wrong_associations(ax, {7: np.array([1.0, 2.0, 0.0])}, slam, metrics, gvg, {-1: phantom})
    (lines,) = ax.collections
    np.testing.assert_allclose(lines.get_segments()[0], [[1.0, 2.0], [30.0, 40.0]])
    # Without the phantoms the place is unknown: nothing is drawn, nothing raises.
    fig2, ax2 = plt.subplots()
    _draw_wrong_associations(ax2, {7: np.array([1.0, 2.0, 0.0])}, slam, metrics, gvg, {})
    assert not ax2.collections
    plt.close(fig)
    plt.close(fig2)
