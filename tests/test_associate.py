"""Tests of hsslam.associate: MLDA's deterministic, odometry and scan layers, the covariance
conventions, the decision and the deferred-decision helper."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from hsslam.associate import (
    Alignment,
    AssociationError,
    Candidate,
    FunctionOdometryTest,
    GraphOdometryTest,
    NodeSignature,
    additive_to_local,
    angle_tolerance,
    compose_right,
    deterministic_alignments,
    heading_variance,
    local_to_additive,
    mlda,
    odometry_gate,
    relative_measurement,
    scan_test,
)
from hsslam.associate.records import wrap
from hsslam.associate.scan import _free_conflicts, clutter_outliers, scan_descriptor
from hsslam.backend import PoseGraph, PoseGraphConfig
from hsslam.robot.faults import apply_clutter
from hsslam.robot.records import Observation, Scan

SIGMA_ANGLE = 0.02
TOL = angle_tolerance(SIGMA_ANGLE)
#: The SLAM's thresholds (``AssociationConfig``): ``mlda`` has no defaults of its own.
GAMMA = {"gamma_o": 1e-6, "gamma_s": 1e-3}
HALF_PI = math.pi / 2

# ------------------------------------------------------------------------------ helpers

EMPTY_SCAN = Scan(np.full(8, np.inf), -math.pi, math.pi / 4, 30.0)
T_SLOTS = np.array([-math.pi, 0.0, HALF_PI])  # a T: left, right, up
PLUS_SLOTS = np.array([-math.pi, -HALF_PI, 0.0, HALF_PI])


def observe(
    slots: np.ndarray,
    heading: float,
    node_type: str = "meet",
    arrival_slot: int | None = None,
    noise: np.ndarray | None = None,
    scan: Scan = EMPTY_SCAN,
) -> tuple[Observation, np.ndarray]:
    """An observation of a node with ``slots`` (node frame) by a robot at ``heading`` (node
    frame); returns it and ``order`` (obs edge m is slot order[m])."""
    rel = np.asarray(wrap(np.asarray(slots) - heading + (0.0 if noise is None else noise)))
    order = np.argsort(rel, kind="stable")
    arrival = None if arrival_slot is None else int(np.flatnonzero(order == arrival_slot)[0])
    return Observation(len(slots), node_type, rel[order], arrival, scan), order


def signature(slots: np.ndarray, node_type: str = "meet", scan: Scan = EMPTY_SCAN):
    return NodeSignature(np.asarray(slots, dtype=float), node_type, scan)


def ang_diff(a: float, b: float) -> float:
    return abs(float(wrap(a - b)))


# ------------------------------------------------------------------------------ deterministic


def test_angle_tolerance_is_n_sigma_times_sqrt2_sigma():
    assert angle_tolerance(0.02) == pytest.approx(4.0 * math.sqrt(2) * 0.02, rel=1e-12)
    assert angle_tolerance(0.01, n_sigma=3.0) == pytest.approx(0.0424264, rel=1e-5)
    assert heading_variance(0.02, 4) == pytest.approx(2e-4, rel=1e-12)
    with pytest.raises(AssociationError, match="sigma_angle"):
        angle_tolerance(-1.0)


def test_t_plus_and_boundary_are_told_apart():
    obs_t, order = observe(T_SLOTS, heading=0.7, arrival_slot=1)
    got = deterministic_alignments(obs_t, signature(T_SLOTS), TOL)
    assert len(got) == 1
    assert got[0].slot_of == tuple(order)
    assert ang_diff(got[0].heading, 0.7) < 1e-12
    assert got[0].residual < 1e-12
    assert deterministic_alignments(obs_t, signature(PLUS_SLOTS), TOL) == []
    assert deterministic_alignments(obs_t, signature([0.3], "boundary"), TOL) == []
    obs_b, _ = observe(np.array([0.3]), heading=-2.0, node_type="boundary", arrival_slot=0)
    (b,) = deterministic_alignments(obs_b, signature([0.3], "boundary"), TOL)
    assert ang_diff(b.heading, -2.0) < 1e-12
    # Same degree, other type: a meet node of degree 1 does not exist, but the type decides.
    assert deterministic_alignments(obs_b, signature([0.3], "meet"), TOL) == []


def test_noise_within_and_beyond_tolerance():
    # A perturbation d of one of three angles leaves residuals (2d/3, -d/3, -d/3) after the
    # heading fit, so the alignment passes exactly while 2d/3 <= tol.
    for factor, passes in ((1.4, True), (1.6, False)):
        noise = np.array([0.0, factor * TOL, 0.0])
        obs, _ = observe(T_SLOTS, heading=0.2, noise=noise)
        got = deterministic_alignments(obs, signature(T_SLOTS), TOL)
        assert (len(got) == 1) is passes
        if passes:
            # (The circular mean differs from the arithmetic one at third order.)
            assert got[0].residual == pytest.approx(2 * factor * TOL / 3, rel=1e-3)
            assert ang_diff(got[0].heading, 0.2 - factor * TOL / 3) < 1e-4


def test_cyclic_shifts_of_an_asymmetric_node():
    slots = np.array([-2.5, -0.3, 1.2])
    for k, heading in enumerate(np.linspace(-3.1, 3.1, 13)):
        obs, order = observe(slots, heading, arrival_slot=k % 3)
        (got,) = deterministic_alignments(obs, signature(slots), TOL)
        assert got.slot_of == tuple(int(i) for i in order)
        assert got.entry_slot(obs.arrival_index) == k % 3
        assert ang_diff(got.heading, heading) < 1e-12


def test_symmetric_plus_gives_four_alignments_and_entry_slots_filter():
    obs, order = observe(PLUS_SLOTS, heading=0.4, arrival_slot=2)
    got = deterministic_alignments(obs, signature(PLUS_SLOTS), TOL)
    assert len(got) == 4
    headings = sorted(float(wrap(a.heading - 0.4)) for a in got)
    np.testing.assert_allclose(headings, [-math.pi, -HALF_PI, 0.0, HALF_PI], atol=1e-12)
    assert len({a.slot_of for a in got}) == 4
    # Only the alignment that enters through slot 2 (the true one) remains.
    (only,) = deterministic_alignments(obs, signature(PLUS_SLOTS), TOL, entry_slots=[2])
    assert only.slot_of == tuple(int(i) for i in order)
    assert ang_diff(only.heading, 0.4) < 1e-12
    assert deterministic_alignments(obs, signature(PLUS_SLOTS), TOL, entry_slots=[]) == []


@st.composite
def node_case(draw):
    deg = draw(st.integers(min_value=1, max_value=5))
    gaps = np.array(draw(st.lists(st.floats(0.4, 3.0), min_size=deg, max_size=deg)))
    gaps = gaps / gaps.sum() * 2 * math.pi  # every gap >= about 0.4 * 2 pi / 15 = 0.17 rad
    start = draw(st.floats(-math.pi, math.pi, exclude_max=True))
    slots = np.sort(np.asarray(wrap(start + np.cumsum(gaps) - gaps[0])))
    heading = draw(st.floats(-math.pi, math.pi, exclude_max=True))
    noise = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=deg, max_size=deg)))
    return slots, heading, noise * TOL / 2, draw(st.integers(0, deg - 1))


@settings(max_examples=300, deadline=None)
@given(node_case())
def test_true_alignment_always_passes_and_recovers_heading(case):
    slots, heading, noise, arrival = case
    obs, order = observe(slots, heading, arrival_slot=arrival, noise=noise)
    got = deterministic_alignments(obs, signature(slots), TOL, entry_slots=[arrival])
    truth = [a for a in got if a.slot_of == tuple(int(i) for i in order)]
    assert len(truth) == 1
    # |noise| <= tol/2 bounds the residuals by tol and the heading error by tol/2.
    assert truth[0].residual <= TOL + 1e-12
    assert ang_diff(truth[0].heading, heading) <= TOL / 2 + 1e-12


def test_gaussian_noise_on_both_sides_rarely_rejects_the_truth():
    rng = np.random.default_rng(5)
    misses = 0
    heading_err = []
    for _ in range(2000):
        true_slots = np.sort(wrap(rng.uniform(-math.pi, math.pi) + PLUS_SLOTS + 0.1))
        stored = np.sort(wrap(true_slots + rng.normal(0, SIGMA_ANGLE, 4)))
        h = rng.uniform(-math.pi, math.pi)
        obs, _ = observe(true_slots, h, noise=rng.normal(0, SIGMA_ANGLE, 4))
        got = deterministic_alignments(obs, signature(stored), TOL)
        truth = [a for a in got if ang_diff(a.heading, h) < 0.5]
        misses += len(truth) != 1
        heading_err += [float(wrap(a.heading - h)) for a in truth]
    assert misses == 0
    # The fitted heading's spread is sqrt(heading_variance) = sqrt(2 sigma^2 / 4).
    assert np.std(heading_err) == pytest.approx(
        math.sqrt(heading_variance(SIGMA_ANGLE, 4)), rel=0.1
    )


def test_bad_signature_angles_raise():
    with pytest.raises(AssociationError, match="slot_angles"):
        signature([0.5, 0.1])
    with pytest.raises(AssociationError, match="slot_angles"):
        signature([0.1, math.pi])
    obs, _ = observe(T_SLOTS, 0.0)
    with pytest.raises(AssociationError, match="arrival_index is None"):
        deterministic_alignments(obs, signature(T_SLOTS), TOL, entry_slots=[0])


# ------------------------------------------------------------------------------ covariance


def random_cov(rng: np.random.Generator, sxy: float, sth: float) -> np.ndarray:
    a = rng.normal(size=(3, 3)) * np.array([sxy, sxy, sth])[:, None]
    return a @ a.T + np.diag([sxy, sxy, sth]) ** 2


def sample_cov(xi: np.ndarray) -> np.ndarray:
    return np.cov(xi, rowvar=False)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def logmaps(z: gtsam.Pose2, samples: list[gtsam.Pose2]) -> np.ndarray:
    zi = z.inverse()
    return np.array([gtsam.Pose2.Logmap(zi.compose(s)) for s in samples])


N_MC = 40000


def test_additive_to_local_matches_monte_carlo():
    rng = np.random.default_rng(1)
    z = np.array([3.0, -2.0, 1.1])
    sigma = random_cov(rng, 0.03, 0.01)
    d = rng.multivariate_normal(np.zeros(3), sigma, N_MC)
    xi = logmaps(gtsam.Pose2(*z), [gtsam.Pose2(*(z + di)) for di in d])
    local = additive_to_local(sigma, z[2])
    assert rel_err(sample_cov(xi), local) < 0.03
    # The additive covariance itself is not the local one at this heading.
    assert rel_err(sigma, local) > 0.3
    np.testing.assert_allclose(local_to_additive(local, z[2]), sigma, atol=1e-15)


def test_compose_right_matches_monte_carlo():
    rng = np.random.default_rng(2)
    o = gtsam.Pose2(20.0, 5.0, 0.4)
    left, right = gtsam.Pose2(0.0, 0.0, 1.3), gtsam.Pose2(1.0, -2.0, -2.2)
    sigma = random_cov(rng, 0.05, 0.01)
    eta = rng.multivariate_normal(np.zeros(3), sigma, N_MC)
    z = left.compose(o).compose(right)
    samples = [left.compose(o.compose(gtsam.Pose2.Expmap(e))).compose(right) for e in eta]
    got = compose_right(sigma, right)
    assert rel_err(sample_cov(logmaps(z, samples)), got) < 0.03
    assert rel_err(sigma, got) > 0.3


def test_relative_measurement_matches_monte_carlo():
    rng = np.random.default_rng(3)
    odo = np.array([40.0, 12.0, 2.0])
    sigma = random_cov(rng, 0.2, 0.005)
    hd, ha, vd, va = 0.6, -2.4, 0.01**2, 0.015**2
    z, r = relative_measurement(odo, sigma, hd, ha, vd, va)
    expect = gtsam.Pose2(0, 0, hd).compose(gtsam.Pose2(*odo)).compose(gtsam.Pose2(0, 0, -ha))
    assert z.equals(expect, 1e-12)
    d = rng.multivariate_normal(np.zeros(3), sigma, N_MC)
    ed = rng.normal(0, math.sqrt(vd), N_MC)
    ea = rng.normal(0, math.sqrt(va), N_MC)
    samples = [
        gtsam.Pose2(0, 0, hd + e1)
        .compose(gtsam.Pose2(*(odo + di)))
        .compose(gtsam.Pose2(0, 0, -(ha + e2)))
        for di, e1, e2 in zip(d, ed, ea, strict=True)
    ]
    assert rel_err(sample_cov(logmaps(z, samples)), r) < 0.03


@settings(max_examples=50, deadline=None)
@given(st.floats(-10, 10), st.floats(0.01, 2.0), st.floats(-0.9, 0.9))
def test_additive_local_round_trip(theta, scale, rho):
    sigma = np.array([[1.0, rho, 0.1], [rho, 2.0, 0.0], [0.1, 0.0, 0.5]]) * scale
    back = local_to_additive(additive_to_local(sigma, theta), theta)
    np.testing.assert_allclose(back, sigma, atol=1e-12 * scale)
    # The rotation keeps the position block's trace and the heading variance.
    local = additive_to_local(sigma, theta)
    assert np.trace(local[:2, :2]) == pytest.approx(3.0 * scale, rel=1e-12)
    assert local[2, 2] == pytest.approx(0.5 * scale, rel=1e-12)


# ------------------------------------------------------------------------------ odometry test


def exact_graph() -> PoseGraph:
    """A 4-node loop with one closure; marginals exact (full relinearisation)."""
    g = PoseGraph(PoseGraphConfig(relinearize_threshold=0.0, relinearize_skip=1))
    g.add_first(0, (0.0, 0.0, 0.3), np.diag([1e-4, 1e-4, 1e-6]))
    cov = np.diag([0.05, 0.02, 0.001])
    g.add_node(1, 0, (10.0, 0.5, 1.5), cov)
    g.add_node(2, 1, (9.0, -0.3, 1.6), cov)
    g.add_node(3, 2, (10.5, 0.2, 1.5), cov)
    g.add_between(3, 0, (9.2, 0.4, 1.7), cov)
    g.update(3)
    return g


def test_odometry_test_matches_brute_force_sampling():
    g = exact_graph()
    i, j = 1, 3
    batch = gtsam.Marginals(g.factor_graph(), g.values())
    joint = batch.jointMarginalCovariance(gtsam.KeyVector([i, j]))
    jm = np.block([[joint.at(i, i), joint.at(i, j)], [joint.at(j, i), joint.at(j, j)]])
    np.testing.assert_allclose(g.joint_marginal(i, j), jm, rtol=1e-4, atol=1e-10)
    xi, xj = g.estimate(i), g.estimate(j)
    pred = xi.between(xj)
    z = pred.compose(gtsam.Pose2(0.6, -0.4, 0.03))
    r = np.diag([0.04, 0.03, 0.0004])
    gate = odometry_gate(g, i, j, z, r)
    d2 = gate.d2
    assert gate.p_value == pytest.approx(chi2.sf(d2, 3), rel=1e-12)
    # Brute force: sample the two poses from the joint marginal (body-frame perturbations)
    # and the measurement from R, and take the innovations' sample covariance.
    rng = np.random.default_rng(4)
    dx = rng.multivariate_normal(np.zeros(6), jm, N_MC)
    nu = rng.multivariate_normal(np.zeros(3), r, N_MC)
    e = np.array(
        [
            gtsam.Pose2.Logmap(
                z.compose(gtsam.Pose2.Expmap(n))
                .inverse()
                .compose(
                    xi.compose(gtsam.Pose2.Expmap(a[:3]))
                    .inverse()
                    .compose(xj.compose(gtsam.Pose2.Expmap(a[3:])))
                )
            )
            for a, n in zip(dx, nu, strict=True)
        ]
    )
    e0 = np.asarray(gtsam.Pose2.Logmap(z.between(pred)))
    d2_brute = float(e0 @ np.linalg.solve(np.cov(e, rowvar=False), e0))
    assert d2 == pytest.approx(d2_brute, rel=0.05)
    assert d2 > 3.0  # a real, non-trivial distance
    # Self-loop: the prediction is the identity, only R counts.
    d2_self = odometry_gate(g, 2, 2, gtsam.Pose2(0.2, 0.0, 0.0), r).d2
    assert d2_self == pytest.approx(0.2**2 / 0.04, rel=1e-6)


def simulate_loop(rng: np.random.Generator, sigma_add: np.ndarray, sigma_angle: float):
    """A robot drives a 4-node loop (nodes 0-1-2-3 around a 50 m square, random node frames)
    and arrives back at node 0; returns the graph of the first three traversals and the
    odometry test of the closure, as the pipeline would build them."""
    corners = np.array([[0, 0], [50, 0], [50, 50], [0, 50]], dtype=float)
    frames = [gtsam.Pose2(*c, rng.uniform(-math.pi, math.pi)) for c in corners]
    g = PoseGraph(PoseGraphConfig(relinearize_threshold=0.0, relinearize_skip=1))
    g.add_first(0, frames[0], np.diag([1e-8, 1e-8, 1e-10]))
    hvar = heading_variance(sigma_angle, 4)
    depart_heading = 0.0
    for k in range(4):
        a, b = frames[k], frames[(k + 1) % 4]
        arrive_heading = rng.uniform(-math.pi, math.pi)
        true_odo = gtsam.Pose2(0, 0, depart_heading).inverse().compose(a.between(b))
        true_odo = true_odo.compose(gtsam.Pose2(0, 0, arrive_heading))
        odo = np.array([true_odo.x(), true_odo.y(), true_odo.theta()])
        odo = odo + rng.multivariate_normal(np.zeros(3), sigma_add)
        # The headings the robot measures are noisy, as the alignment's fitted heading is.
        meas_depart = depart_heading + (rng.normal(0, math.sqrt(hvar)) if k else 0.0)
        meas_arrive = arrive_heading + rng.normal(0, math.sqrt(hvar))
        local = additive_to_local(sigma_add, odo[2])
        test = GraphOdometryTest(g, k, meas_depart, odo, local, hvar if k else 0.0, hvar)
        if k < 3:
            z, r = test.measurement(Alignment(meas_arrive, (0,), 0.0))
            g.add_node(k + 1, k, z, r)
        depart_heading = rng.uniform(-math.pi, math.pi)
    return test, Alignment(meas_arrive, (0,), 0.0)


def test_odometry_test_of_true_closures_is_chi_square_3():
    rng = np.random.default_rng(6)
    sigma_add = np.diag([0.3, 0.2, 0.01]) ** 2
    d2 = []
    for _ in range(300):
        test, alignment = simulate_loop(rng, sigma_add, SIGMA_ANGLE)
        d2.append(test(0, alignment)[0])
    d2 = np.array(d2)
    # chi-square(3): mean 3 (sd of a 300-mean: 0.14), 5 % above 7.81.
    assert abs(d2.mean() - 3.0) < 0.45
    assert 0.02 < np.mean(d2 > chi2.isf(0.05, 3)) < 0.09


# ------------------------------------------------------------------------------ scan test

MAX_RANGE = 30.0
N_BEAMS = 360


def free_fn(rects):
    """A world whose free space is a union of axis-aligned rectangles (x0, x1, y0, y1)."""

    def free(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros(x.shape, dtype=bool)
        for x0, x1, y0, y1 in rects:
            out |= (x > x0) & (x < x1) & (y > y0) & (y < y1)
        return out

    return free


BIG = 200.0
WORLDS = {
    # A T: a 4 m street along x and one going up.
    "T": free_fn([(-BIG, BIG, -2, 2), (-2, 2, -2, BIG)]),
    # The same T whose upper street is closed 12 m from the node.
    "T_closed": free_fn([(-BIG, BIG, -2, 2), (-2, 2, -2, 12)]),
    # A degree-3 node at the corner of a merged block: the street along x widens to a 7 m
    # wide lane below the node (one block face set back by 5 m).
    "T_merged": free_fn([(-BIG, BIG, -2, 2), (-2, 2, -2, BIG), (-BIG, BIG, -7, -2)]),
    "plus": free_fn([(-BIG, BIG, -2, 2), (-2, 2, -BIG, BIG)]),
}


def cast(world, pose: np.ndarray, rng: np.random.Generator, sigma_range: float) -> Scan:
    """Ray-march a 360-beam scan from ``pose`` (world frame), 1 cm steps, Gaussian noise."""
    inc = 2 * math.pi / N_BEAMS
    beams = -math.pi + inc * np.arange(N_BEAMS)
    t = np.arange(0.005, MAX_RANGE, 0.01)
    ang = pose[2] + beams[:, None]
    free = world(pose[0] + t * np.cos(ang), pose[1] + t * np.sin(ang))
    first = np.argmin(free, axis=1)
    ranges = np.where(free.all(axis=1), np.inf, t[first])
    ranges = np.where(np.isfinite(ranges), ranges + rng.normal(0, sigma_range, N_BEAMS), ranges)
    return Scan(ranges, -math.pi, inc, MAX_RANGE)


def arrival_scan(world, rng, offset=0.1, sigma_range=0.05):
    """A robot stops near the node (position error ``offset`` m, 1-sigma) at a random
    heading; returns its scan, the true heading and the aligned heading (noise 0.02 rad)."""
    heading = rng.uniform(-math.pi, math.pi)
    pose = np.array([*rng.normal(0, offset, 2), heading])
    est = heading + rng.normal(0, 0.02)
    return cast(world, pose, rng, sigma_range), est


def stored_scan(world, rng, sigma_range=0.05):
    return cast(world, np.zeros(3), rng, sigma_range)


def test_scan_same_place_with_noise_passes():
    rng = np.random.default_rng(7)
    p = []
    for name in ("T", "T_merged", "plus"):
        for _ in range(40):
            stored = stored_scan(WORLDS[name], rng)
            scan, est = arrival_scan(WORLDS[name], rng)
            p.append(scan_test(scan, est, stored, 0.05).p_value)
    p = np.array(p)
    assert np.mean(p > 0.05) > 0.9
    assert np.mean(p > 1e-3) > 0.97


def test_scan_same_place_is_robust_to_a_few_outliers():
    rng = np.random.default_rng(8)
    p = []
    for _ in range(40):
        stored = stored_scan(WORLDS["T"], rng)
        scan, est = arrival_scan(WORLDS["T"], rng)
        ranges = np.array(scan.ranges)
        hit = rng.choice(N_BEAMS, 12, replace=False)  # a passer-by: 12 short returns
        ranges[hit] = rng.uniform(0.5, 1.5, 12)
        scan = Scan(ranges, scan.angle_min, scan.angle_increment, scan.max_range)
        p.append(scan_test(scan, est, stored, 0.05).p_value)
    assert np.mean(np.array(p) > 0.05) > 0.9


def _cluttered(scan: Scan, share: float, rng) -> Scan:
    ranges, _ = apply_clutter(np.asarray(scan.ranges), scan.max_range, share, rng)
    return Scan(ranges, scan.angle_min, scan.angle_increment, scan.max_range)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 0.25), st.integers(0, 2**32 - 1))
def test_clutter_outliers_are_the_share_of_pairs_with_a_cluttered_beam(c, seed):
    # Each of two scans independently: a residual is clean when neither beam is cluttered.
    rng = np.random.default_rng(seed)
    n = 20_000
    spoilt = (rng.random(n) < c) | (rng.random(n) < c)
    p = clutter_outliers(c)
    assert abs(spoilt.mean() - p) < 5 * math.sqrt(max(p * (1 - p), 1e-12) / n) + 1e-12


def test_clutter_outliers_refuses_a_share_out_of_range():
    assert clutter_outliers(0.0) == 0.0
    for bad in (math.nan, -0.1, 1.0):
        with pytest.raises(AssociationError, match="clutter"):
            clutter_outliers(bad)
    with pytest.raises(AssociationError, match="outliers"):
        scan_test(*_t_pair(), 0.05, outliers=0.46)


def _t_pair():
    rng = np.random.default_rng(3)
    scan, est = arrival_scan(WORLDS["T"], rng)
    return scan, est, stored_scan(WORLDS["T"], rng)


def test_scans_with_ten_percent_clutter_pass_with_the_clutter_trim_and_others_still_fail():
    # Both scans lose 10 % of their beams to obstacles (the simulator's own clutter model).
    rng = np.random.default_rng(11)
    OUT = clutter_outliers(0.1)
    plain, trimmed, other = [], [], []
    for _ in range(30):
        stored = _cluttered(stored_scan(WORLDS["T"], rng), 0.1, rng)
        scan, est = arrival_scan(WORLDS["T"], rng)
        scan = _cluttered(scan, 0.1, rng)
        plain.append(scan_test(scan, est, stored, 0.05).p_value)
        trimmed.append(scan_test(scan, est, stored, 0.05, outliers=OUT).p_value)
        for name in ("plus", "T_merged", "T_closed"):
            wrong, est = arrival_scan(WORLDS[name], rng)
            wrong = _cluttered(wrong, 0.1, rng)
            other.append(scan_test(wrong, est, stored, 0.05, outliers=OUT).p_value)
    plain, trimmed = np.array(plain), np.array(trimmed)
    other = np.array(other).reshape(-1, 3)
    assert np.mean(plain > 1e-3) < 0.5  # the fault as the SLAM met it
    assert np.mean(trimmed > 1e-3) > 0.9
    # A missing or set-back arm is still another place; a street closed 12 m out (some 5 %
    # of the beams) is lost in the quarter of residuals left out: the price of the trim.
    assert np.all(other[:, :2] < 1e-3)
    assert np.mean(other[:, 2] > 1e-3) > 0.5


@pytest.mark.parametrize("other", ["T_closed", "T_merged", "plus"])
@pytest.mark.parametrize("stored_is_t", [True, False])
def test_scan_different_geometry_fails(other, stored_is_t):
    # Both ways round: the stored node may be the T or the other one (a wall where the stored
    # scan saw an open street, and an open street where it saw a wall).
    rng = np.random.default_rng(9)
    here, there = ("T", other) if stored_is_t else (other, "T")
    for _ in range(15):
        stored = stored_scan(WORLDS[here], rng)
        scan, est = arrival_scan(WORLDS[there], rng)
        got = scan_test(scan, est, stored, 0.05)
        assert got.p_value < 1e-6, (here, there, got)


def test_scan_wrong_heading_of_a_symmetric_node_fails_and_offset_is_recovered():
    rng = np.random.default_rng(10)
    stored = stored_scan(WORLDS["T"], rng)
    pose = np.array([0.15, -0.1, 0.8])
    scan = cast(WORLDS["T"], pose, rng, 0.05)
    good = scan_test(scan, 0.8 + 0.01, stored, 0.05)
    assert good.p_value > 0.01
    # The fitted offset is the true sensor offset (to a few cm) and the heading error.
    np.testing.assert_allclose(good.offset[:2], pose[:2], atol=0.04)
    assert good.offset[2] == pytest.approx(-0.01, abs=0.005)
    bad = scan_test(scan, 0.8 + HALF_PI, stored, 0.05)
    assert bad.p_value < 1e-9
    # Max-range beams on both sides are left out: down the three streets.
    assert good.beams < N_BEAMS


def test_a_stop_metres_off_the_meet_point_passes_with_the_stop_prior():
    """Two stops at one T 2.1 m apart (1.5 m on each axis; a robot that stops within 1.5 m
    per axis, 1 sigma): the fit finds the true offset either way, but with the default
    offset prior (a cell, 0.25 m) its prior term, 72, fails the same place at a few
    per cent; with the prior that ``association.stop_sigma`` = 1.5 m gives
    (``hypot(0.25, sqrt 2 * 1.5)``) it passes. (At a + crossing the two stops see the arms
    past different corners, so the scans differ by more than an offset: p ~ 1e-37 either
    way. The stop prior cannot help there.)"""
    from hsslam.associate.scan import SCAN_SIGMA_OFFSET

    rng = np.random.default_rng(11)
    stored = stored_scan(WORLDS["T"], rng)
    pose = np.array([1.5, -1.5, 0.3])
    scan = cast(WORLDS["T"], pose, rng, 0.05)
    tight = scan_test(scan, 0.3, stored, 0.05, sigma_offset=SCAN_SIGMA_OFFSET)
    wide = scan_test(scan, 0.3, stored, 0.05, sigma_offset=math.hypot(0.25, math.sqrt(2) * 1.5))
    assert tight.p_value < 0.05
    assert wide.p_value > 0.5
    np.testing.assert_allclose(wide.offset[:2], pose[:2], atol=0.05)


def test_stops_apart_at_a_plus_pass_when_what_one_stop_could_not_see_is_left_out():
    """The + crossing of the test above, two stops 2.1 m apart (1.5 m per axis): each sees
    down the arms past corners the other sees from the other side, so compared as if the
    sensors stood together (co-located beams for free space, every return against the
    stored surfaces) the same place fails. With ``visibility`` the returns behind the stored
    ones are left out (unless the arrival saw them through a stored surface) and free space
    is tested along each sensor's own rays: it passes at the true offset. Different geometry
    still fails (a T against the plus, its closed and its merged variant, both ways), with
    the stops apart or together."""
    wide = math.hypot(0.25, math.sqrt(2) * 1.5)
    rng = np.random.default_rng(12)
    # (At the second stop the co-located test passes too; the third is close to the node.)
    stops = (np.array([1.5, -1.5, 0.3]), np.array([-1.5, -1.5, 2.0]), np.array([0.5, 1.0, 1.0]))
    for k, pose in enumerate(stops):
        stored = stored_scan(WORLDS["plus"], rng)
        scan = cast(WORLDS["plus"], pose, rng, 0.05)
        together = scan_test(scan, pose[2], stored, 0.05, sigma_offset=wide)
        apart = scan_test(scan, pose[2], stored, 0.05, sigma_offset=wide, visibility=True)
        if k == 0:
            assert together.p_value < 1e-6
        assert apart.p_value > 0.5
        np.testing.assert_allclose(apart.offset[:2], pose[:2], atol=0.05)
    others = ("plus", "T_closed", "T_merged")
    for pose in (stops[0], np.array([0.05, -0.05, 1.0])):
        for here, there in [pair for o in others for pair in (("T", o), (o, "T"))]:
            stored = stored_scan(WORLDS[here], rng)
            scan = cast(WORLDS[there], pose, rng, 0.05)
            got = scan_test(scan, pose[2], stored, 0.05, sigma_offset=wide, visibility=True)
            assert got.p_value < 1e-9, (here, there, pose, got)


def test_stops_far_apart_are_fitted_again_from_around_the_meet_point():
    """Stops 6-8 m apart down the arms of a + crossing (2 m per axis stop precision): the fit
    from the meet point settles on the mirror image of the offset, across the crossing, and
    fails; started again around it (``APART_STARTS``) it finds the true offset and passes."""
    import hsslam.associate.scan as scan_module

    wide = math.hypot(0.25, math.sqrt(2) * 2.0)
    rng = np.random.default_rng(13)
    for pose in (
        np.array([0.5, -6.0, 0.3]),
        np.array([-7.0, 0.5, 1.0]),
        np.array([0.0, 8.0, -1.0]),
    ):
        stored = stored_scan(WORLDS["plus"], rng)
        scan = cast(WORLDS["plus"], pose, rng, 0.05)
        kw = {"sigma_offset": wide, "visibility": True}
        retried = scan_test(scan, pose[2], stored, 0.05, **kw)
        assert retried.p_value > 1e-3  # (passes at gamma_s; 8 m off, the prior costs 8 of it)
        np.testing.assert_allclose(retried.offset[:2], pose[:2], atol=0.05)
        saved = scan_module.APART_RETRY
        try:
            scan_module.APART_RETRY = 0.0  # (no second start)
            once = scan_test(scan, pose[2], stored, 0.05, **kw)
        finally:
            scan_module.APART_RETRY = saved
        assert once.p_value < 1e-9
        assert np.linalg.norm(np.asarray(once.offset[:2]) - pose[:2]) > 5.0


def _crossings_by_brute_force(scan, ranges, hit, a, b, sigma):
    """Every beam against every segment (the reference for ``_free_conflicts``)."""
    from hsslam.associate.scan import FREE_REACH, REACH_MARGIN

    m = ranges.size
    angles = scan.angle_min + scan.angle_increment * np.arange(m)
    free = np.where(hit, ranges, FREE_REACH * scan.max_range)
    t = np.full(m, np.inf)
    for i in range(m):
        u = np.array([math.cos(angles[i]), math.sin(angles[i])])
        for p, q in zip(a, b, strict=True):
            v = q - p
            den = u[0] * v[1] - u[1] * v[0]
            if abs(den) <= 1e-12:
                continue
            tt = (p[0] * v[1] - p[1] * v[0]) / den
            ss = (p[0] * u[1] - p[1] * u[0]) / den
            sine = max(abs(den) / max(math.hypot(*v), 1e-12), 0.1)
            margin = (REACH_MARGIN + 3 * sigma) / sine if hit[i] else 0.0
            if 0 <= ss <= 1 and 0 < tt < free[i] - margin:
                t[i] = min(t[i], tt)
    return t


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    segments=st.integers(1, 40),
    full=st.booleans(),
)
def test_free_space_crossings_match_every_beam_against_every_segment(seed, segments, full):
    """The beams a segment's angular span admits are the only ones that can cross it: the
    binned search finds every crossing that the brute-force double loop finds."""
    rng = np.random.default_rng(seed)
    m = 90
    inc = (2 * math.pi / m) if full else (math.pi / m)
    ranges = rng.uniform(0.5, 30.0, m)
    hit = rng.random(m) < 0.6
    ranges[~hit] = 30.0
    # A full turn, or half a turn starting anywhere (segments then wrap past its ends).
    start = -math.pi if full else rng.uniform(-math.pi, math.pi)
    scan = Scan(ranges=ranges, angle_min=start, angle_increment=inc, max_range=30.0)
    centre = rng.uniform(-20, 20, (segments, 2))
    half = rng.normal(0, 3.0, (segments, 2))
    a, b = centre - half, centre + half
    conflicts, through = _free_conflicts(scan, ranges, hit, (a, b), 0.05)
    t = _crossings_by_brute_force(scan, ranges, hit, a, b, 0.05)
    np.testing.assert_array_equal(through, np.isfinite(t))
    lo, hi = np.roll(t, 1), np.roll(t, -1)
    if not full:
        lo[0], hi[-1] = np.inf, np.inf
    solid = np.isfinite(lo) & np.isfinite(t) & np.isfinite(hi)
    free = np.where(hit, ranges, 0.8 * 30.0)
    np.testing.assert_allclose(conflicts, free[solid] - t[solid], rtol=1e-12)


# ------------------------------------------------------------------------------ mlda


def t_node(rng, heading):
    """A T node observed at ``heading`` arriving through slot 1, with a real scan."""
    scan = cast(WORLDS["T"], np.array([0.05, -0.05, heading]), rng, 0.05)
    obs, _ = observe(T_SLOTS, heading, arrival_slot=1, scan=scan)
    return obs


def fake_odometry(truth: dict[int, float]):
    """Odometry test that passes node n iff the alignment's heading is truth[n] (d2 from the
    heading error at 0.02 rad per sigma)."""

    def odo(node: int, alignment: Alignment) -> tuple[float, float]:
        if node not in truth:
            return 1e3, float(chi2.sf(1e3, 3))
        d2 = (ang_diff(alignment.heading, truth[node]) / 0.02) ** 2
        return d2, float(chi2.sf(d2, 3))

    return FunctionOdometryTest(odo)


def test_mlda_none_one_two_candidates():
    rng = np.random.default_rng(11)
    obs = t_node(rng, 0.5)
    sig_t = signature(T_SLOTS, scan=stored_scan(WORLDS["T"], rng))
    sig_plus = signature(PLUS_SLOTS, scan=stored_scan(WORLDS["plus"], rng))
    kw = {"angle_tol": TOL, "sigma_range": 0.05, **GAMMA}
    # No candidate: new.
    d = mlda(obs, [], fake_odometry({}), **kw)
    assert (d.kind, d.match, d.counts["candidates"]) == ("new", None, 0)
    # A plus (degree differs) and a far T: new, with the layer counts telling why.
    d = mlda(obs, [Candidate(3, sig_plus), Candidate(4, sig_t, (1,))], fake_odometry({}), **kw)
    assert d.kind == "new"
    assert d.counts == {
        "candidates": 2,
        "deterministic": 1,
        "odometry": 0,
        "scan": 0,
        "place": 0,
        "nodes": 0,
    }
    # One T at the right place: a match, heading recovered.
    d = mlda(obs, [Candidate(4, sig_t, (1,))], fake_odometry({4: 0.5}), **kw)
    assert d.kind == "match"
    node, alignment = d.match
    assert node == 4 and ang_diff(alignment.heading, 0.5) < TOL
    assert alignment.entry_slot(obs.arrival_index) == 1
    assert d.passing[0].p_odometry > 0.5 and d.passing[0].p_scan > 0.01
    # Two Ts both consistent: ambiguous, both reported, best (smallest d2) first.
    d = mlda(
        obs,
        [Candidate(4, sig_t, (1,)), Candidate(9, sig_t, (1,))],
        fake_odometry({4: 0.5 + 0.03, 9: 0.5}),
        **kw,
    )
    assert d.kind == "ambiguous" and d.match is None
    assert [h.node for h in d.passing] == [9, 4]
    assert d.counts == {
        "candidates": 2,
        "deterministic": 2,
        "odometry": 2,
        "scan": 2,
        "place": 2,
        "nodes": 2,
    }
    # The entry slot must be unexplored: with slot 1 explored, nothing is left.
    d = mlda(obs, [Candidate(4, sig_t, (0, 2))], fake_odometry({4: 0.5}), **kw)
    assert d.kind == "new" and d.counts["deterministic"] == 0


def test_mlda_scan_layer_rejects_other_geometry_and_odometry_picks_plus_heading():
    rng = np.random.default_rng(12)
    kw = {"angle_tol": TOL, "sigma_range": 0.05, **GAMMA}
    obs = t_node(rng, -1.0)
    sig_closed = signature(T_SLOTS, scan=stored_scan(WORLDS["T_closed"], rng))
    d = mlda(obs, [Candidate(5, sig_closed)], fake_odometry({5: -1.0}), **kw)
    assert d.kind == "new"
    assert d.counts == {
        "candidates": 1,
        "deterministic": 1,
        "odometry": 1,
        "scan": 0,
        "place": 0,
        "nodes": 0,
    }
    # Without the scan layer it would have been a (false) match.
    d = mlda(obs, [Candidate(5, sig_closed)], fake_odometry({5: -1.0}), use_scan=False, **kw)
    assert d.kind == "match"
    # A plus: four alignments pass the deterministic layer, the odometry keeps one.
    scan_plus = cast(WORLDS["plus"], np.array([0.0, 0.0, 2.0]), rng, 0.05)
    obs_plus, _ = observe(PLUS_SLOTS, 2.0, arrival_slot=3, scan=scan_plus)
    sig_plus = signature(PLUS_SLOTS, scan=stored_scan(WORLDS["plus"], rng))
    d = mlda(obs_plus, [Candidate(6, sig_plus)], fake_odometry({6: 2.0}), **kw)
    assert d.kind == "match" and d.counts["deterministic"] == 4 and d.counts["odometry"] == 1
    assert ang_diff(d.match[1].heading, 2.0) < TOL
    # With odometry too weak to tell the headings apart, the plus is ambiguous with itself.
    d = mlda(
        obs_plus, [Candidate(6, sig_plus)], FunctionOdometryTest(lambda n, a: (1.0, 0.8)), **kw
    )
    assert d.kind == "ambiguous" and d.counts["scan"] == 4 and d.counts["nodes"] == 1


def test_mlda_over_a_pose_graph():
    """End to end with the backend: two open T nodes 40 m apart, the robot arrives at one."""
    rng = np.random.default_rng(13)
    g = PoseGraph()
    g.add_first(0, (0.0, 0.0, 0.0), np.diag([1e-6, 1e-6, 1e-8]))
    cov = np.diag([0.5, 0.5, 0.01]) ** 2
    g.add_node(1, 0, (100.0, 0.0, 0.0), cov)  # candidate A
    g.add_node(2, 0, (100.0, 40.0, 0.0), cov)  # candidate B
    g.add_node(3, 0, (0.0, 100.0, 0.0), cov)  # departure node
    # The robot leaves node 3 with heading 0 and arrives at A with heading 0.5 in A's frame.
    true_rel = g.estimate(3).between(g.estimate(1)).compose(gtsam.Pose2(0, 0, 0.5))
    sigma = np.diag([1.0, 1.0, 0.02]) ** 2
    odo = np.array([true_rel.x(), true_rel.y(), true_rel.theta()]) + np.array([0.8, -0.5, 0.01])
    local = additive_to_local(sigma, odo[2])
    test = GraphOdometryTest(g, 3, 0.0, odo, local, 0.0, heading_variance(SIGMA_ANGLE, 3))
    sig_t = signature(T_SLOTS, scan=stored_scan(WORLDS["T"], rng))
    obs = t_node(rng, 0.5)
    d = mlda(
        obs,
        [Candidate(1, sig_t, (1,)), Candidate(2, sig_t, (1,))],
        test,
        angle_tol=TOL,
        sigma_range=0.05,
        **GAMMA,
    )
    assert d.kind == "match" and d.match[0] == 1
    assert d.counts["odometry"] == 1
    assert d.passing[0].d2 < chi2.isf(0.01, 3)


def test_mlda_rejects_bad_thresholds_and_duplicates():
    rng = np.random.default_rng(14)
    obs = t_node(rng, 0.0)
    sig = signature(T_SLOTS)
    with pytest.raises(AssociationError, match="gamma_o"):
        mlda(obs, [], fake_odometry({}), angle_tol=TOL, sigma_range=0.05, gamma_o=1.5, gamma_s=0.0)
    with pytest.raises(AssociationError, match="distinct"):
        mlda(
            obs,
            [Candidate(1, sig), Candidate(1, sig)],
            fake_odometry({}),
            angle_tol=TOL,
            sigma_range=0.05,
            **GAMMA,
        )


@given(
    e=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-1, 1)),
    sd=st.tuples(st.floats(0.1, 30), st.floats(0.1, 30), st.floats(0.01, 0.5)),
    rho=st.floats(-0.9, 0.9),
    dof=st.floats(2.5, 100.0),
)
def test_innovation_log_likelihood_is_scipys_student_t_and_gaussian(e, sd, rho, dof):
    """The Student-t score equals scipy's ``multivariate_t.logpdf`` (scale ``S``), and the
    infinite-dof case scipy's ``multivariate_normal.logpdf``, for any correlated ``S``."""
    from scipy.stats import multivariate_normal, multivariate_t

    from hsslam.associate.odometry import innovation_log_likelihood

    s = np.diag(sd)
    corr = np.array([[1.0, rho, 0.0], [rho, 1.0, 0.0], [0.0, 0.0, 1.0]])
    cov = s @ corr @ s
    e = np.array(e)
    d2 = float(e @ np.linalg.solve(cov, e))
    t = multivariate_t(np.zeros(3), cov, df=dof).logpdf(e)
    assert innovation_log_likelihood(d2, cov, dof) == pytest.approx(t, rel=1e-9, abs=1e-9)
    g = multivariate_normal(np.zeros(3), cov).logpdf(e)
    assert innovation_log_likelihood(d2, cov) == pytest.approx(g, rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(shift=st.integers(0, N_BEAMS - 1), seed=st.integers(0, 2**31 - 1))
def test_a_scan_descriptor_ignores_the_robots_heading_and_tells_places_apart(shift, seed):
    """Turning the robot by whole beams shifts the range profile cyclically: the descriptor
    is unchanged (to rounding). A T and a + crossing seen from the same spot differ by far
    more than sensor noise does (two noisy scans of one place)."""
    rng = np.random.default_rng(seed)
    scan = cast(WORLDS["T"], np.zeros(3), rng, 0.05)
    turned = Scan(np.roll(scan.ranges, shift), scan.angle_min, scan.angle_increment, MAX_RANGE)
    assert np.allclose(scan_descriptor(turned), scan_descriptor(scan), rtol=0, atol=1e-9)
    again = scan_descriptor(cast(WORLDS["T"], np.zeros(3), rng, 0.05))
    other = scan_descriptor(cast(WORLDS["plus"], np.zeros(3), rng, 0.05))
    noise = np.linalg.norm(again - scan_descriptor(scan))
    assert np.linalg.norm(other - scan_descriptor(scan)) > 10 * noise
    half = Scan(scan.ranges[: N_BEAMS // 2], scan.angle_min, scan.angle_increment, MAX_RANGE)
    assert scan_descriptor(half) is None
