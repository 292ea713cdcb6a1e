"""Tests of hsslam.backend.robust: robust loop closures on a small synthetic graph."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.backend.robust import (
    RobustKernel,
    RobustSettings,
    consistent_set,
    optimize_robust,
    switch_key,
    switchable_factor,
)
from hsslam.errors import BackendError

ODO_SIGMA = np.array([0.05, 0.05, 0.01])  # metres, metres, radians per 1 m step
CLOSURE_COV = np.diag([0.1**2, 0.1**2, 0.02**2])
SIDE = 10  # poses per side of the square loop (1 m apart)
LAP = 4 * SIDE  # 40 poses per lap
N_POSES = LAP + SIDE  # a lap and one more side: 50 poses


@dataclass
class Scene:
    trusted: gtsam.NonlinearFactorGraph
    initial: gtsam.Values
    truth: np.ndarray
    closures: list[gtsam.BetweenFactorPose2]
    n_true: int  # the first n_true closures are true


def _true_poses() -> list[gtsam.Pose2]:
    """A square loop of side SIDE m, driven counter-clockwise, then one more side."""
    poses = [gtsam.Pose2(0.0, 0.0, 0.0)]
    for k in range(1, N_POSES):
        turn = np.pi / 2 if k % SIDE == 0 else 0.0
        step = gtsam.Pose2(1.0, 0.0, 0.0) if k % SIDE else gtsam.Pose2(0.0, 0.0, turn)
        # A corner: turn on the spot then step (the pose at a corner faces the next side).
        if k % SIDE == 0:
            step = gtsam.Pose2(1.0, 0.0, turn)
        poses.append(poses[-1].compose(step))
    return poses


def _closure(i: int, j: int, z: gtsam.Pose2) -> gtsam.BetweenFactorPose2:
    return gtsam.BetweenFactorPose2(i, j, z, gtsam.noiseModel.Gaussian.Covariance(CLOSURE_COV))


def make_scene(seed: int, n_random: int = 8, consistent_false: int = 0) -> Scene:
    """The loop with seeded odometry noise; true closures between the second lap's poses and
    the first lap's; ``n_random`` false closures between random poses with random
    measurements; ``consistent_false`` mutually consistent false closures (a run of poses on
    the second lap taken for the same run on the opposite side of the square: identity
    measurements, as perceptual aliasing makes them)."""
    rng = np.random.default_rng(seed)
    truth = _true_poses()
    trusted = gtsam.NonlinearFactorGraph()
    trusted.add(gtsam.PriorFactorPose2(0, truth[0], gtsam.noiseModel.Diagonal.Sigmas([1e-3] * 3)))
    odo_noise = gtsam.noiseModel.Diagonal.Sigmas(ODO_SIGMA)
    initial = gtsam.Values()
    initial.insert(0, truth[0])
    est = truth[0]
    for k in range(1, N_POSES):
        z = truth[k - 1].between(truth[k]).retract(rng.normal(0.0, ODO_SIGMA))
        trusted.add(gtsam.BetweenFactorPose2(k - 1, k, z, odo_noise))
        est = est.compose(z)
        initial.insert(k, est)
    closures = []
    for i in range(LAP, N_POSES):
        z = (
            truth[i - LAP]
            .between(truth[i])
            .retract(rng.multivariate_normal(np.zeros(3), CLOSURE_COV))
        )
        closures.append(_closure(i - LAP, i, z))
    n_true = len(closures)
    for _ in range(n_random):
        i, j = sorted(rng.choice(N_POSES, size=2, replace=False))
        while j - i < 5:
            i, j = sorted(rng.choice(N_POSES, size=2, replace=False))
        z = gtsam.Pose2(*rng.uniform([-3.0, -3.0, -np.pi], [3.0, 3.0, np.pi]))
        closures.append(_closure(int(i), int(j), z))
    # Poses LAP + 5 ... on the second lap's first side, taken for poses 2 SIDE + 5 ... on the
    # opposite side (both on straight runs, so the runs look the same step by step).
    for n in range(consistent_false):
        closures.append(_closure(2 * SIDE + 4 + n, LAP + 4 + n, gtsam.Pose2(0.0, 0.0, 0.0)))
    xyz = np.array([[p.x(), p.y(), p.theta()] for p in truth])
    return Scene(trusted, initial, xyz, closures, n_true)


def ate(values: gtsam.Values, truth: np.ndarray) -> float:
    """RMSE (metres) of the positions (the prior fixes the gauge at the truth)."""
    est = np.array([[values.atPose2(k).x(), values.atPose2(k).y()] for k in range(len(truth))])
    return float(np.sqrt(np.mean(np.sum((est - truth[:, :2]) ** 2, axis=1))))


def least_squares(scene: Scene, closures: list[gtsam.BetweenFactorPose2]) -> gtsam.Values:
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(scene.trusted)
    for c in closures:
        graph.add(c)
    return gtsam.LevenbergMarquardtOptimizer(graph, scene.initial).optimize()


KERNELS = [k.value for k in RobustKernel]


def test_the_scene_is_a_meaningful_test():
    """Plain least squares: right with the true closures, wrong with the false ones too."""
    scene = make_scene(0, n_random=8, consistent_false=3)
    clean = ate(least_squares(scene, scene.closures[: scene.n_true]), scene.truth)
    dirty = ate(least_squares(scene, scene.closures), scene.truth)
    drift = ate(scene.initial, scene.truth)
    assert clean < 0.3
    assert dirty > 3.0
    assert drift > clean


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_kernel_keeps_the_true_closures_and_drops_random_false_ones(kernel, seed):
    scene = make_scene(seed, n_random=8)
    result = optimize_robust(scene.trusted, scene.initial, scene.closures, kernel)
    clean = ate(least_squares(scene, scene.closures[: scene.n_true]), scene.truth)
    assert result.kept[: scene.n_true] == (True,) * scene.n_true
    assert sum(result.kept[scene.n_true :]) == 0
    # Switchable constraints leave true closures at switch ~0.5-0.65 (their information
    # scaled by s^2): up to 18 % above the clean solution on these scenes.
    assert ate(result.values, scene.truth) <= 1.25 * clean
    assert len(result.weights) == len(scene.closures)
    assert all(0.0 <= w <= 1.0 for w in result.weights)


@pytest.mark.parametrize("kernel", KERNELS)
def test_each_kernel_drops_mutually_consistent_false_closures(kernel):
    """Three false closures that agree with each other (aliasing of one straight run for
    another) and eight random ones: the true ten outvote them."""
    scene = make_scene(3, n_random=8, consistent_false=3)
    result = optimize_robust(scene.trusted, scene.initial, scene.closures, kernel)
    clean = ate(least_squares(scene, scene.closures[: scene.n_true]), scene.truth)
    assert result.kept[: scene.n_true] == (True,) * scene.n_true
    assert sum(result.kept[scene.n_true :]) == 0
    # Switchable constraints leave true closures at switch ~0.5-0.65 (their information
    # scaled by s^2): up to 18 % above the clean solution on these scenes.
    assert ate(result.values, scene.truth) <= 1.25 * clean


def test_pcm_finds_the_consistent_false_group_consistent():
    """The aliased group on its own is pairwise consistent, so only its size loses it."""
    scene = make_scene(3, n_random=0, consistent_false=3)
    group = scene.closures[scene.n_true :]
    pairs_only = RobustSettings(pcm_odometry_check=False)
    assert consistent_set(scene.trusted, scene.initial, group, pairs_only) == [0, 1, 2]
    chosen = consistent_set(scene.trusted, scene.initial, scene.closures, pairs_only)
    assert chosen == list(range(scene.n_true))
    # Against the odometry alone each of them is 10 m off: none is in a set.
    assert consistent_set(scene.trusted, scene.initial, group) == []


def test_pcm_without_the_odometry_check_keeps_a_lone_false_closure():
    scene = make_scene(0, n_random=1)
    false = scene.closures[scene.n_true :]
    assert consistent_set(
        scene.trusted, scene.initial, false, RobustSettings(pcm_odometry_check=False)
    ) == [0]
    assert consistent_set(scene.trusted, scene.initial, false) == []


def test_pcm_pair_cache_gives_the_same_set_incrementally():
    scene = make_scene(3, n_random=8, consistent_false=3)
    cache: dict[tuple[int, int], bool] = {}
    for n in range(4, len(scene.closures) + 1, 4):
        consistent_set(scene.trusted, scene.initial, scene.closures[:n], pair_cache=cache)
    closures = scene.closures
    assert consistent_set(scene.trusted, scene.initial, closures, pair_cache=cache) == (
        consistent_set(scene.trusted, scene.initial, closures)
    )
    n = len(closures)
    assert len(cache) == n * (n - 1) // 2 + n


def test_dcs_at_the_literature_phi_drops_true_closures_from_an_odometry_start():
    """Why the default phi is 10, not Agarwal et al.'s 1: seed 0's true closures sit at
    chi2 ~ 40 at the odometry start and DCS(1) scales them away for good."""
    scene = make_scene(0, n_random=8)
    result = optimize_robust(
        scene.trusted, scene.initial, scene.closures, "dcs", RobustSettings(dcs_phi=1.0)
    )
    assert sum(result.kept) == 0


def test_no_closures_is_plain_odometry():
    scene = make_scene(0, n_random=0)
    for kernel in KERNELS:
        result = optimize_robust(scene.trusted, scene.initial, [], kernel)
        assert result.kept == ()
        assert ate(result.values, scene.truth) == pytest.approx(
            ate(scene.initial, scene.truth), abs=1e-6
        )


def test_bad_settings_raise_with_the_value():
    with pytest.raises(BackendError, match="p must be in"):
        RobustSettings(p=1.5)
    with pytest.raises(BackendError, match="positive"):
        RobustSettings(switch_sigma=0.0)
    with pytest.raises(ValueError):
        optimize_robust(gtsam.NonlinearFactorGraph(), gtsam.Values(), [], "cauchy")


def test_dcs_threshold_is_the_weight_at_the_chi_square_bound():
    scene = make_scene(1, n_random=8)
    result = optimize_robust(scene.trusted, scene.initial, scene.closures, "dcs")
    bound = RobustSettings().bound
    for keep, r in zip(result.kept, result.residual_chi2, strict=True):
        assert keep == (r <= bound)


# --- the switchable factor against the published formulation ------------------------------

poses = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3.0, 3.0)).map(
    lambda t: gtsam.Pose2(*t)
)


@settings(max_examples=30, deadline=None)
@given(xi=poses, xj=poses, z=poses, s=st.floats(-0.5, 1.5))
def test_switchable_error_is_the_switch_times_the_between_error(xi, xj, z, s):
    """Suenderhauf and Protzel's switched error: psi(s) * (h(x_i, x_j) - z), psi linear; its
    cost is psi^2 times the closure's, and the Jacobians match finite differences."""
    closure = _closure(0, 1, z)
    factor = switchable_factor(closure, switch_key(0))
    v = gtsam.Values()
    v.insert(0, xi)
    v.insert(1, xj)
    v.insert(switch_key(0), np.array([s]))
    assert factor.error(v) == pytest.approx(s * s * closure.error(v), rel=1e-9, abs=1e-12)
    a, _ = factor.linearize(v).jacobian()
    between, _ = closure.linearize(v).jacobian()
    whitened = closure.whitenedError(v)
    # The published Jacobians: s times the closure's, and the unswitched error for s.
    assert np.allclose(a[:, :6], s * between, atol=1e-9)
    assert np.allclose(a[:, 6], whitened, atol=1e-9)
    eps = 1e-6
    plus, minus = gtsam.Values(v), gtsam.Values(v)
    plus.update(switch_key(0), np.array([s + eps]))
    minus.update(switch_key(0), np.array([s - eps]))
    numeric = (factor.whitenedError(plus) - factor.whitenedError(minus)) / (2 * eps)
    assert np.allclose(a[:, 6], numeric, atol=1e-5)


@settings(max_examples=20, deadline=None)
@given(offset=st.floats(0.0, 2.0), sigma=st.sampled_from([0.5, 1.0, 2.0]))
def test_the_optimal_switch_is_the_closed_form(offset, sigma):
    """With both poses fixed, minimising s^2 chi2 + (1 - s)^2 / Xi gives
    s = 1 / (1 + Xi chi2) (the identity behind DCS, Agarwal et al. 2013)."""
    trusted = gtsam.NonlinearFactorGraph()
    tight = gtsam.noiseModel.Diagonal.Sigmas([1e-6] * 3)
    trusted.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), tight))
    trusted.add(gtsam.PriorFactorPose2(1, gtsam.Pose2(1.0, 0.0, 0.0), tight))
    initial = gtsam.Values()
    initial.insert(0, gtsam.Pose2())
    initial.insert(1, gtsam.Pose2(1.0, 0.0, 0.0))
    closure = _closure(0, 1, gtsam.Pose2(1.0 + offset, 0.0, 0.0))
    chi2 = 2.0 * closure.error(initial)
    result = optimize_robust(
        trusted, initial, [closure], "switchable", RobustSettings(switch_sigma=sigma)
    )
    assert result.weights[0] == pytest.approx(1.0 / (1.0 + sigma**2 * chi2), abs=1e-4)
    assert result.kept[0] == (chi2 <= RobustSettings().bound)
