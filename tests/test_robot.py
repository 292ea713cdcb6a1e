"""Tests of hsslam.robot: parameters and the u preset, covariance, sensor, simulator."""

from __future__ import annotations

import json
import math
from functools import lru_cache

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.errors import RobotError
from hsslam.gvg.graph import GVG
from hsslam.robot import (
    RobotParams,
    Simulator,
    SystematicError,
    cast_rays,
    integrate,
    mahalanobis2,
    pose_error,
    propagate,
    relative_pose,
    second_order_terms,
    wheels_along_polyline,
    wrap_angle,
)
from hsslam.world.analytic import plus_world, room_world
from hsslam.world.grid import OccupancyGrid

# --- helpers -----------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def default_hse() -> tuple[OccupancyGrid, GVG]:
    from hsslam.gvg import extract_gvg
    from hsslam.world.hse import hse

    world = hse()
    return world, extract_gvg(world)


def plus_gvg(arm: float = 15.0) -> GVG:
    """The known GVG of ``plus_world()``: a degree-4 meet node at the origin, four ends."""
    g = nx.MultiGraph()
    g.add_node(0, xy=(0.0, 0.0), type="meet", clearance=2.0)
    for i, (x, y) in enumerate([(arm - 2, 0), (0, arm - 2), (-(arm - 2), 0), (0, -(arm - 2))]):
        g.add_node(i + 1, xy=(float(x), float(y)), type="boundary", clearance=2.0)
        t = np.linspace(0, 1, 14)[:, None]
        poly = t * np.array([[x, y]], dtype=float)
        g.add_edge(0, i + 1, polyline=poly, clearance=np.full(len(poly), 2.0), start=0)
    return GVG(g)


def vector_ends(m_r: np.ndarray, m_l: np.ndarray, wheelbase: float) -> np.ndarray:
    """End poses ``(runs, 3)`` of midpoint integration of ``(runs, N)`` increments."""
    ds = 0.5 * (m_r + m_l)
    dth = (m_r - m_l) / wheelbase
    theta = np.cumsum(dth, axis=1)
    mid = theta - 0.5 * dth
    return np.stack([(ds * np.cos(mid)).sum(1), (ds * np.sin(mid)).sum(1), theta[:, -1]], axis=1)


# --- parameters ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"wheelbase": -0.5}, "wheelbase"),
        ({"wheelbase": float("nan")}, "wheelbase"),
        ({"k_r": float("nan")}, "k_r"),
        ({"k_l": -1e-5}, "k_l"),
        ({"step": 0.0}, "step"),
        ({"max_range": float("inf")}, "max_range"),
        ({"n_beams": 0}, "n_beams"),
        ({"range_sigma": -0.1}, "range_sigma"),
    ],
)
def test_bad_params_raise_robot_error_naming_field(kwargs: dict, field: str) -> None:
    with pytest.raises(RobotError, match=f"'{field}'") as info:
        RobotParams(**kwargs)
    assert str(next(iter(kwargs.values()))) in str(info.value)


def test_bad_uncertainty_and_systematic() -> None:
    with pytest.raises(RobotError, match=r"'u' must not be negative, got -0\.1"):
        RobotParams.from_uncertainty(-0.1, 240.0)
    with pytest.raises(RobotError, match="'u' must be a finite number, got nan"):
        RobotParams.from_uncertainty(float("nan"), 240.0)
    with pytest.raises(RobotError, match="'E_d' must be positive, got nan"):
        RobotParams.from_uncertainty(0.2, 240.0, systematic=(float("nan"), 1.0))
    with pytest.raises(RobotError, match="'gvg'"):
        RobotParams.from_uncertainty(0.2, "not a gvg")


@settings(max_examples=40, deadline=None)
@given(
    b=st.floats(0.1, 2.0),
    k=st.floats(0.0, 1e-3),
    e_d=st.floats(0.9, 1.1),
    e_b=st.floats(0.9, 1.1),
    beams=st.integers(1, 720),
)
def test_params_json_round_trip(b: float, k: float, e_d: float, e_b: float, beams: int) -> None:
    p = RobotParams(
        wheelbase=b, k_r=k, k_l=k / 2, systematic=SystematicError(e_d, e_b), n_beams=beams
    )
    back = RobotParams.from_dict(json.loads(json.dumps(p.to_dict())))
    assert back == p


def test_from_dict_rejects_unknown_field() -> None:
    with pytest.raises(RobotError, match="unknown field 'wheel_base'"):
        RobotParams.from_dict({"wheel_base": 0.5})


def test_u_preset_on_a_straight_line_matches_closed_form() -> None:
    # First order only, the closed form sigma^2 = k s / 2 + 2 k s^3 / (3 b^2) holds for the
    # straight line up to the discretisation (1 m steps on 240 m).
    p = RobotParams.from_uncertainty(0.2, 240.0, second_order=False)
    s, b = 240.0, p.wheelbase
    closed = (0.2 * s) ** 2 / (s / 2 + 2 * s**3 / (3 * b**2))
    assert p.k_r == p.k_l
    assert p.k_r == pytest.approx(closed, rel=1e-3)
    assert RobotParams.from_uncertainty(0.0, 240.0).k_r == 0.0


# --- kinematics geometry (hypothesis) --------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    points=st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500)), min_size=2, max_size=12),
    heading=st.floats(-math.pi, math.pi),
    step=st.floats(0.3, 5.0),
    b=st.floats(0.2, 1.5),
)
def test_driving_a_polyline_lands_on_its_end(points, heading, step, b) -> None:
    poly = np.array(points)
    ds_r, ds_l, poses = wheels_along_polyline(poly, b, heading, step)
    end = integrate(ds_r, ds_l, b, (poly[0, 0], poly[0, 1], heading))[-1]
    assert np.hypot(*(end[:2] - poly[-1])) < 1e-7 * (1 + np.abs(poly).max())
    np.testing.assert_allclose(poses[-1], end, atol=1e-9)


# --- covariance: Monte Carlo ---------------------------------------------------------------

RUNS = 2000


def s_curve() -> np.ndarray:
    t = np.linspace(0, 1, 121)[:, None]
    return np.hstack([150 * t, 30 * np.sin(2 * np.pi * t)])


def monte_carlo(systematic: tuple[float, float], seed: int):
    """Vectorised MC of one curved traversal (~170 m S-curve, u = 0.05): the end poses of all
    runs, the truth, and the predicted (first-order) covariance and means."""
    p = RobotParams.from_uncertainty(0.05, 150.0, systematic=systematic)
    sys_err = p.systematic
    ds_r, ds_l, poses = wheels_along_polyline(s_curve(), p.wheelbase * sys_err.E_b, 0.3, p.step)
    truth = relative_pose(poses[0], poses[-1])
    m_r, m_l = sys_err.actual_to_encoder(ds_r, ds_l)
    noise = np.random.default_rng(seed).standard_normal((2, RUNS, len(m_r)))
    runs_r = m_r + noise[0] * np.sqrt(p.k_r * np.abs(m_r))
    runs_l = m_l + noise[1] * np.sqrt(p.k_l * np.abs(m_l))
    ends = vector_ends(runs_r, runs_l, p.wheelbase)
    predicted, cov = propagate(m_r, m_l, p.wheelbase, p.k_r, p.k_l)
    bias2, _ = second_order_terms(m_r, m_l, p.wheelbase, p.k_r, p.k_l)
    return ends, truth, predicted, cov, np.r_[bias2, 0.0]


def test_monte_carlo_covariance_matches_propagation() -> None:
    ends, _, predicted, cov, _ = monte_carlo((1.0, 1.0), seed=7)
    err = pose_error(ends, predicted)
    sample = np.cov(err.T)
    ratio = np.diag(sample) / np.diag(cov)
    assert np.all(np.abs(ratio - 1) < 0.10), ratio
    corr_s = sample / np.sqrt(np.outer(np.diag(sample), np.diag(sample)))
    corr_p = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    iu = np.triu_indices(3, 1)
    assert np.all(np.sign(corr_s[iu]) == np.sign(corr_p[iu]))
    assert np.all(np.abs(corr_p[iu]) > 0.3)  # the signs are meaningful, not noise
    np.testing.assert_allclose(corr_s[iu], corr_p[iu], atol=0.05)


def test_monte_carlo_mean_error_about_zero_without_systematic() -> None:
    ends, truth, _, cov, bias2 = monte_carlo((1.0, 1.0), seed=8)
    err = pose_error(ends, truth)
    sigma = np.sqrt(np.diag(cov))
    # About zero against the spread; what is left is the second-order shortening E[Q].
    assert np.all(np.abs(err.mean(0)) < 0.2 * sigma), err.mean(0) / sigma
    se = err.std(0) / np.sqrt(RUNS)
    assert np.all(np.abs(err.mean(0) - bias2) < 4 * se), (err.mean(0) - bias2) / se


def test_monte_carlo_mean_matches_systematic_bias() -> None:
    ends, truth, predicted, _, bias2 = monte_carlo((1.02, 1.05), seed=9)
    # predicted = integrate(actual_to_encoder(true wheels)) with the nominal wheelbase
    expected = pose_error(predicted, truth) + bias2
    assert np.hypot(*expected[:2]) > 50.0  # the systematic error is big here: a real test
    err = pose_error(ends, truth)
    se = err.std(0) / np.sqrt(RUNS)
    assert np.all(np.abs(pose_error(err.mean(0), expected)) < 4 * se)


def test_first_order_alone_is_inconsistent_on_long_edges_second_order_fixes_it() -> None:
    # Why the record's covariance carries the second-order term: a 240 m straight edge at
    # u = 0.2 has an along-track first-order sigma of 9 cm against metres of shortening.
    p = RobotParams.from_uncertainty(0.2, 240.0)
    ds_r, ds_l, _ = wheels_along_polyline(np.array([[0.0, 0], [240, 0]]), p.wheelbase, 0.0, 1.0)
    noise = np.random.default_rng(3).standard_normal((2, 400, len(ds_r)))
    runs_r = ds_r + noise[0] * np.sqrt(p.k_r * ds_r)
    runs_l = ds_l + noise[1] * np.sqrt(p.k_l * ds_l)
    from hsslam.robot import odometry_covariance

    first, second = [], []
    for r, l_ in zip(runs_r, runs_l, strict=True):
        pose, c1 = odometry_covariance(r, l_, p.wheelbase, p.k_r, p.k_l, False)
        _, c2 = odometry_covariance(r, l_, p.wheelbase, p.k_r, p.k_l, True)
        e = pose_error(pose, np.array([240.0, 0, 0]))
        first.append(mahalanobis2(e, c1))
        second.append(mahalanobis2(e, c2))
    assert np.mean(first) > 20
    assert abs(np.mean(second) - 3) < 0.45


# --- sensor -------------------------------------------------------------------------------------


def rectangle_distance(x, y, angles, half_l, half_w):
    """Analytic distance from (x, y) inside |X| < half_l, |Y| < half_w to its boundary."""
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (half_l - x) / c, np.where(c < 0, (-half_l - x) / c, np.inf))
        ty = np.where(s > 0, (half_w - y) / s, np.where(s < 0, (-half_w - y) / s, np.inf))
    return np.minimum(tx, ty)


def assert_within_one_cell(ranges, x, y, angles, half_l, half_w, res) -> None:
    """Each beam's end lies within one cell of the analytic wall: its range is between the
    ranges to the room shrunk and grown by one cell (a range error alone is not bounded at
    grazing incidence)."""
    inner = rectangle_distance(x, y, angles, half_l - res, half_w - res)
    outer = rectangle_distance(x, y, angles, half_l + res, half_w + res)
    assert np.all(ranges >= inner - 1e-9) and np.all(ranges <= outer + 1e-9)


def test_scan_in_room_equals_analytic_ranges() -> None:
    world = room_world(8.0, 12.0, 0.1)
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    for x, y in [(0.0, 0.0), (3.3, -2.1), (-5.5, 3.7)]:
        ranges = cast_rays(world, np.array([x, y]), angles, 50.0)
        assert_within_one_cell(ranges, x, y, angles, 6.0, 4.0, world.resolution)
        # away from grazing incidence the range itself is within a cell
        exact = rectangle_distance(x, y, angles, 6.0, 4.0)
        assert np.median(np.abs(ranges - exact)) < world.resolution


@settings(max_examples=40, deadline=None)
@given(
    half_l=st.floats(2.0, 20.0),
    aspect=st.floats(0.2, 0.95),
    fx=st.floats(-0.95, 0.95),
    fy=st.floats(-0.95, 0.95),
    res=st.sampled_from([0.05, 0.1, 0.25]),
)
def test_ray_cast_random_room_within_one_cell(half_l, aspect, fx, fy, res) -> None:
    half_w = half_l * aspect
    world = room_world(2 * half_w, 2 * half_l, res)
    # free cells are those whose centre is inside: the wall lies within half a cell of it
    x, y = fx * (half_l - res), fy * (half_w - res)
    angles = np.random.default_rng(0).uniform(-np.pi, np.pi, 64)
    ranges = cast_rays(world, np.array([x, y]), angles, 100.0)
    assert_within_one_cell(ranges, x, y, angles, half_l, half_w, res)


def test_scan_in_plus_world_and_max_range() -> None:
    world = plus_world(4.0, 30.0, 0.1)
    ranges = cast_rays(world, np.zeros(2), np.array([0.0, np.pi / 2, np.pi, -np.pi / 2]), 50.0)
    np.testing.assert_allclose(ranges, 15.0, atol=0.1)
    diag = cast_rays(world, np.zeros(2), np.array([np.pi / 4]), 50.0)
    assert diag[0] == pytest.approx(2 * np.sqrt(2), abs=0.15)  # the corner of the junction
    short = cast_rays(world, np.zeros(2), np.array([0.0, np.pi / 4]), 5.0)
    assert np.isinf(short[0]) and short[1] == pytest.approx(2 * np.sqrt(2), abs=0.15)
    assert np.all(cast_rays(world, np.array([10.0, 10.0]), np.zeros(3), 5.0) == 0.0)


# --- simulator -------------------------------------------------------------------------------


def test_simulator_on_plus_world_without_error_is_exact() -> None:
    world = plus_world()
    sim = Simulator(world, plus_gvg(), RobotParams(angle_sigma=0.0, range_sigma=0.0), seed=1)
    obs = sim.observe()
    assert (obs.degree, obs.node_type, obs.arrival_index) == (4, "meet", None)
    np.testing.assert_allclose(obs.edge_angles, [-np.pi, -np.pi / 2, 0, np.pi / 2], atol=1e-9)
    tr = sim.traverse(3)  # the edge at +pi/2: up to (0, 13)
    assert tr.truth.to_node == 2 and tr.truth.from_node == 0
    np.testing.assert_allclose(tr.truth.end_pose, [0, 13, np.pi / 2], atol=1e-9)
    np.testing.assert_allclose(tr.odometry, tr.truth.delta, atol=1e-9)
    np.testing.assert_allclose(tr.truth.delta, [13 * 0, 13, np.pi / 2], atol=1e-9)
    assert tr.length == pytest.approx(13.0, abs=1e-9)  # turns in place add no distance
    arr = tr.arrival
    assert (arr.degree, arr.node_type, arr.arrival_index) == (1, "boundary", 0)
    assert arr.edge_angles[0] == pytest.approx(-np.pi)  # the way back is behind the robot
    assert np.min(arr.scan.ranges) == pytest.approx(2.0, abs=0.1)  # corridor walls 2 m away
    assert np.all(np.linalg.eigvalsh(tr.covariance) > 0)  # the floor keeps it invertible


def test_unknown_slot_raises() -> None:
    sim = Simulator(plus_world(), plus_gvg(), RobotParams(), seed=0)
    for bad in (4, -1, 1.5, True):
        with pytest.raises(RobotError, match="'slot'"):
            sim.traverse(bad)
    with pytest.raises(RobotError, match="'start_node' 99"):
        Simulator(plus_world(), plus_gvg(), RobotParams(), start_node=99)


def drive(sim: Simulator, n: int, seed: int) -> list:
    choose = np.random.default_rng(seed)
    return [sim.traverse(int(choose.integers(sim.observe().degree))) for _ in range(n)]


def test_same_seed_same_run_bit_for_bit() -> None:
    world, gvg = default_hse()
    params = RobotParams.from_uncertainty(0.2, gvg, systematic=(1.02, 1.05))
    a = drive(Simulator(world, gvg, params, seed=5), 20, seed=1)
    b = drive(Simulator(world, gvg, params, seed=5), 20, seed=1)
    c = drive(Simulator(world, gvg, params, seed=6), 20, seed=1)
    for ta, tb in zip(a, b, strict=True):
        assert ta.odometry.tobytes() == tb.odometry.tobytes()
        assert ta.encoders.tobytes() == tb.encoders.tobytes()
        assert ta.covariance.tobytes() == tb.covariance.tobytes()
        assert ta.arrival.scan.ranges.tobytes() == tb.arrival.scan.ranges.tobytes()
        assert ta.arrival.edge_angles.tobytes() == tb.arrival.edge_angles.tobytes()
    assert a[0].truth.to_node == c[0].truth.to_node  # same path, other noise
    assert not np.array_equal(a[0].encoders, c[0].encoders)


def test_arrival_observation_matches_truth_on_hse() -> None:
    world, gvg = default_hse()
    params = RobotParams.from_uncertainty(0.2, gvg)
    sim = Simulator(world, gvg, params, seed=2)
    for tr in drive(sim, 60, seed=3):
        node = gvg.node(tr.truth.to_node)
        arr = tr.arrival
        assert arr.degree == node.degree and arr.node_type == node.type.value
        np.testing.assert_allclose(tr.truth.end_pose[:2], node.xy, atol=1e-6)
        true_rel = wrap_angle(node.edge_angles - tr.truth.end_pose[2])
        diff = np.abs(wrap_angle(np.asarray(arr.edge_angles)[:, None] - true_rel[None, :]))
        assert np.max(diff.min(axis=1)) < 5 * params.angle_sigma
        assert np.all(np.diff(arr.edge_angles) >= 0)
        # the arrival edge points back, near pi, and indexes the true arrival slot
        back = node.slots[tr.truth.to_slot].angle - tr.truth.end_pose[2]
        assert abs(wrap_angle(arr.edge_angles[arr.arrival_index] - back)) < 5 * params.angle_sigma
        assert arr.scan.ranges.shape == (params.n_beams,)
        assert np.all(arr.scan.ranges[np.isfinite(arr.scan.ranges)] >= 0)


@pytest.mark.slow
def test_consistency_over_default_hse_at_u_02() -> None:
    world, gvg = default_hse()
    params = RobotParams.from_uncertainty(0.2, gvg)
    trs = drive(Simulator(world, gvg, params, seed=11), 1000, seed=12)
    err = np.array([pose_error(t.odometry, t.truth.delta) for t in trs])
    cov = np.array([t.covariance for t in trs])
    d2 = mahalanobis2(err, cov)
    assert len(d2) >= 300
    assert abs(d2.mean() - 3.0) < 0.15 * 3.0, d2.mean()
    lengths = np.array(
        [gvg.edge(gvg.slot(t.truth.from_node, t.truth.from_slot).edge).length for t in trs]
    )
    median = gvg.median_edge_length()
    near = np.abs(lengths - median) <= 0.05 * median
    assert near.sum() >= 300
    empirical = np.sqrt(np.mean((err[near, 0] ** 2 + err[near, 1] ** 2) / lengths[near] ** 2))
    predicted = np.mean(np.sqrt(cov[near, 0, 0] + cov[near, 1, 1]) / lengths[near])
    assert abs(empirical / 0.2 - 1) < 0.10, empirical
    assert abs(predicted / 0.2 - 1) < 0.10, predicted
