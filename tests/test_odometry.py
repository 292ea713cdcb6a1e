"""The SLAM's odometry model: covariance in SE(2) exponential coordinates."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.odometry import OdometryModel, lie_covariance
from hsslam.robot.kinematics import (
    NO_ERROR,
    SystematicError,
    encoder_readings,
    integrate,
    wheels_along_polyline,
)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 30))
def test_lie_covariance_equals_numerical_jacobian(seed, n):
    rng = np.random.default_rng(seed)
    b = 0.5
    r = rng.uniform(0.1, 1.5, n)
    left = r + rng.normal(0.0, 0.1, n)
    k_r, k_l = 1e-3, 2e-3
    end = gtsam.Pose2(*integrate(r, left, b)[-1])
    eps = 1e-6
    rows = []
    for k in range(n):
        for wheel in (r, left):
            saved = wheel[k]
            wheel[k] = saved + eps
            ahead = gtsam.Pose2(*integrate(r, left, b)[-1])
            wheel[k] = saved - eps
            behind = gtsam.Pose2(*integrate(r, left, b)[-1])
            wheel[k] = saved
            forward = np.asarray(gtsam.Pose2.Logmap(end.between(ahead)))
            backward = np.asarray(gtsam.Pose2.Logmap(end.between(behind)))
            rows.append((forward - backward) / (2 * eps))
    jac = np.array(rows)
    q = np.ravel(np.stack([k_r * np.abs(r), k_l * np.abs(left)], axis=1))
    expected = (jac.T * q) @ jac
    pose, cov = lie_covariance(r, left, b, k_r, k_l)
    assert np.allclose(cov, expected, rtol=1e-5, atol=1e-7 * np.abs(expected).max())
    assert np.allclose(pose[:2], [end.x(), end.y()])


def test_monte_carlo_of_a_long_edge_at_ten_percent():
    """At u = 0.1 over a 240 m curved edge the exponential-coordinate covariance matches the
    Monte Carlo scatter of Logmap(odometry^-1 truth) within 10 % per standard deviation."""
    t = np.linspace(0.0, 1.0, 60)
    poly = np.stack([240.0 * t, 20.0 * np.sin(3.0 * t)], axis=1)
    b, s, u = 0.5, 240.0, 0.1
    k = (u * s) ** 2 / (s / 2 + 2 * s**3 / (3 * b * b))
    r, left, _ = wheels_along_polyline(poly, b, 0.0, 1.0)
    truth = gtsam.Pose2(*integrate(r, left, b)[-1])
    _, cov = lie_covariance(r, left, b, k, k)
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(2000):
        m_r, m_l = encoder_readings(r, left, NO_ERROR, k, k, rng)
        z = gtsam.Pose2(*integrate(m_r, m_l, b)[-1])
        errs.append(np.asarray(gtsam.Pose2.Logmap(z.between(truth))))
    sample = np.cov(np.array(errs).T)
    assert np.allclose(np.sqrt(np.diag(sample)), np.sqrt(np.diag(cov)), rtol=0.1)
    # Correlations keep their signs.
    assert np.all(np.sign(sample[np.triu_indices(3, 1)]) == np.sign(cov[np.triu_indices(3, 1)]))


def test_model_applies_calibration_and_floor():
    enc = np.array([[1.0, 1.0]] * 10)
    plain = OdometryModel(wheelbase=0.5)
    pose, cov = plain.relative_pose(enc)
    assert pose == pytest.approx([10.0, 0.0, 0.0])
    assert np.allclose(np.diag(cov), [1e-6, 1e-6, 1e-10])
    # E_d > 1 means the right wheel is larger: equal encoder counts turn the robot left.
    cal = plain.with_calibration(SystematicError(1.02, 1.05), k_r=1e-4, k_l=1e-4)
    pose2, cov2 = cal.relative_pose(enc)
    c_r, c_l = SystematicError(1.02, 1.05).wheel_factors()
    assert pose2[2] == pytest.approx(10.0 * (c_r - c_l) / (0.5 * 1.05))
    assert cov2[2, 2] > cov[2, 2] and cal.k_r == 1e-4


@pytest.mark.slow
def test_model_is_consistent_on_simulated_traversals_at_twenty_percent():
    """The factor covariance the SLAM uses, against the simulator's ground truth, in gtsam's
    tangent space: mean squared Mahalanobis distance near 3 (chi-square, 3 dof)."""
    from hsslam.gvg import extract_gvg
    from hsslam.robot import RobotParams, Simulator
    from hsslam.world import hse

    grid = hse(size_m=1200.0, nodes=40, seed=1)
    gvg = extract_gvg(grid)
    params = RobotParams.from_uncertainty(0.2, gvg)
    model = OdometryModel(params.wheelbase, k_r=params.k_r, k_l=params.k_l, floor=params.cov_floor)
    sim = Simulator(grid, gvg, params, seed=5)
    rng = np.random.default_rng(5)
    d2 = []
    for _ in range(300):
        t = sim.traverse(int(rng.integers(sim.observe().degree)))
        pose, cov = model.relative_pose(t.encoders)
        assert np.allclose(pose, t.odometry)
        e = np.asarray(gtsam.Pose2.Logmap(gtsam.Pose2(*pose).between(gtsam.Pose2(*t.truth.delta))))
        d2.append(e @ np.linalg.solve(cov, e))
    d2 = np.array(d2)
    assert 2.0 < d2.mean() < 4.0
    assert np.mean(d2 > 16.27) < 0.03  # the 99.9 % bound of chi-square(3)


@settings(max_examples=40, deadline=None)
@given(
    sigma=st.floats(0.01, 5.0),
    turn=st.floats(-0.02, 0.02),
    steps=st.integers(5, 200),
)
def test_the_stop_error_adds_two_stops_of_isotropic_position_variance(sigma, turn, steps):
    """``stop_sigma``: the relative pose of two meet points is the odometry between two
    stops plus ``2 sigma^2`` on each position axis and nothing on the heading, whatever
    the path (isotropic, so the same in the local frame)."""
    enc = np.column_stack([np.full(steps, 0.1 + turn), np.full(steps, 0.1 - turn)])
    plain = OdometryModel(0.5, k_r=1e-3, k_l=1e-3)
    stops = OdometryModel(0.5, k_r=1e-3, k_l=1e-3, stop_sigma=sigma)
    (p0, c0), (p1, c1) = plain.relative_pose(enc), stops.relative_pose(enc)
    np.testing.assert_array_equal(p0, p1)
    np.testing.assert_allclose(c1 - c0, np.diag([2 * sigma**2, 2 * sigma**2, 0.0]), atol=1e-12)
    # Kept through a re-calibration.
    assert stops.with_calibration(stops.systematic).stop_sigma == sigma
