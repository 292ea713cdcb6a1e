"""Benchmark of hsslam.backend.robust: the four kernels side by side on synthetic loops.

Workload: a robot drives a square loop of ``SIDE`` m (1 m steps) ``LAPS`` times, with seeded
odometry noise; every pose of a later lap has a true closure to the same place on the first
lap. False closures are added in three kinds:

* random: between random pose pairs, random measurements (the outliers of Suenderhauf and
  Protzel's and Agarwal et al.'s experiments);
* aliased: runs of ``RUN`` consecutive poses taken for the same run on the opposite side of
  the square (identity measurements, mutually consistent: what a world of identical blocks
  makes);
* both.

For each scene the script prints, per kernel and against two baselines (plain least squares
with every closure; the oracle, least squares with the true closures only): true closures
kept, false closures kept, ATE (metres, positions; the prior fixes the gauge at the truth)
and CPU (process time, ms). Seeds from one ``numpy.random.SeedSequence``.

Run: ``python benchmarks/bench_robust.py`` (about a minute on a 2-core machine).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np

from hsslam.backend.robust import RobustKernel, optimize_robust

ROOT_SEED = 20261219
SIDE = 10
LAPS = 3
RUN = 4
SEEDS = 5
ODO_SIGMA = np.array([0.05, 0.05, 0.01])
CLOSURE_COV = np.diag([0.1**2, 0.1**2, 0.02**2])
SCENES = (
    ("10 % random", 0.1, 0),
    ("50 % random", 0.5, 0),
    ("100 % random", 1.0, 0),
    ("2 aliased runs", 0.0, 2),
    ("50 % random + 3 aliased runs", 0.5, 3),
)


@dataclass
class Scene:
    trusted: gtsam.NonlinearFactorGraph
    initial: gtsam.Values
    truth: np.ndarray
    closures: list[gtsam.BetweenFactorPose2]
    n_true: int


def _poses(n: int) -> list[gtsam.Pose2]:
    poses = [gtsam.Pose2()]
    for k in range(1, n):
        turn = np.pi / 2 if k % SIDE == 0 else 0.0
        poses.append(poses[-1].compose(gtsam.Pose2(1.0, 0.0, turn)))
    return poses


def _closure(i: int, j: int, z: gtsam.Pose2) -> gtsam.BetweenFactorPose2:
    return gtsam.BetweenFactorPose2(i, j, z, gtsam.noiseModel.Gaussian.Covariance(CLOSURE_COV))


def make_scene(rng: np.random.Generator, random_rate: float, aliased_runs: int) -> Scene:
    """The loop, its true closures, ``random_rate`` x as many random false closures and
    ``aliased_runs`` runs of ``RUN`` mutually consistent false closures."""
    lap = 4 * SIDE
    n = LAPS * lap
    truth = _poses(n)
    trusted = gtsam.NonlinearFactorGraph()
    trusted.add(gtsam.PriorFactorPose2(0, truth[0], gtsam.noiseModel.Diagonal.Sigmas([1e-3] * 3)))
    odo = gtsam.noiseModel.Diagonal.Sigmas(ODO_SIGMA)
    initial = gtsam.Values()
    initial.insert(0, truth[0])
    est = truth[0]
    for k in range(1, n):
        z = truth[k - 1].between(truth[k]).retract(rng.normal(0.0, ODO_SIGMA))
        trusted.add(gtsam.BetweenFactorPose2(k - 1, k, z, odo))
        est = est.compose(z)
        initial.insert(k, est)
    closures = []
    for j in range(lap, n):
        i = j % lap
        noise = rng.multivariate_normal(np.zeros(3), CLOSURE_COV)
        closures.append(_closure(i, j, truth[i].between(truth[j]).retract(noise)))
    n_true = len(closures)
    for _ in range(round(random_rate * n_true)):
        i, j = sorted(int(v) for v in rng.choice(n, size=2, replace=False))
        z = gtsam.Pose2(*rng.uniform([-3.0, -3.0, -np.pi], [3.0, 3.0, np.pi]))
        closures.append(_closure(i, j, z))
    for r in range(aliased_runs):
        # A later lap's run taken for the opposite side's run on the first lap.
        j0 = lap * (1 + r % (LAPS - 1)) + 1 + (r * 3) % (SIDE - RUN)
        i0 = (j0 % lap + 2 * SIDE) % lap
        for m in range(RUN):
            closures.append(_closure(i0 + m, j0 + m, gtsam.Pose2()))
    xyt = np.array([[p.x(), p.y(), p.theta()] for p in truth])
    return Scene(trusted, initial, xyt, closures, n_true)


def ate(values: gtsam.Values, truth: np.ndarray) -> float:
    est = np.array([[values.atPose2(k).x(), values.atPose2(k).y()] for k in range(len(truth))])
    return float(np.sqrt(np.mean(np.sum((est - truth[:, :2]) ** 2, axis=1))))


def least_squares(scene: Scene, closures) -> gtsam.Values:
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(scene.trusted)
    for c in closures:
        graph.add(c)
    return gtsam.LevenbergMarquardtOptimizer(graph, scene.initial).optimize()


def _row(name: str, rows: list[tuple[int, int, int, int, float, float]]) -> str:
    tk = sum(r[0] for r in rows)
    tn = sum(r[1] for r in rows)
    fk = sum(r[2] for r in rows)
    fn = sum(r[3] for r in rows)
    ates = [r[4] for r in rows]
    cpu = [r[5] for r in rows]
    return (
        f"  {name:<22}{tk:>5}/{tn:<5}{fk:>5}/{fn:<5}"
        f"{np.median(ates):>9.3f}{np.max(ates):>9.3f}{np.median(cpu):>10.1f}"
    )


def main() -> None:
    seeds = np.random.SeedSequence(ROOT_SEED).spawn(len(SCENES) * SEEDS)
    print(
        f"square loop of {SIDE} m, {LAPS} laps ({LAPS * 4 * SIDE} poses), {SEEDS} seeds a "
        f"scene; closure sigma 0.1 m / 0.02 rad, odometry 0.05 m / 0.01 rad a step"
    )
    print("totals over the seeds; ATE median and max (m); CPU median (ms)\n")
    header = (
        f"  {'method':<22}{'true kept':>11}{'false kept':>11}{'ATE med':>9}{'max':>9}{'CPU ms':>10}"
    )
    for s, (title, rate, runs) in enumerate(SCENES):
        scenes = [
            make_scene(np.random.default_rng(seeds[s * SEEDS + i]), rate, runs)
            for i in range(SEEDS)
        ]
        print(
            f"{title}: {len(scenes[0].closures) - scenes[0].n_true} false of "
            f"{len(scenes[0].closures)} closures"
        )
        print(header)
        for name in ("least squares", "oracle"):
            rows = []
            for sc in scenes:
                began = time.process_time()
                chosen = sc.closures if name == "least squares" else sc.closures[: sc.n_true]
                v = least_squares(sc, chosen)
                cpu = 1e3 * (time.process_time() - began)
                n_false = len(sc.closures) - sc.n_true
                f_kept = n_false if name == "least squares" else 0
                rows.append((sc.n_true, sc.n_true, f_kept, n_false, ate(v, sc.truth), cpu))
            print(_row(name, rows))
        for kernel in RobustKernel:
            rows = []
            for sc in scenes:
                began = time.process_time()
                r = optimize_robust(sc.trusted, sc.initial, sc.closures, kernel)
                cpu = 1e3 * (time.process_time() - began)
                rows.append(
                    (
                        sum(r.kept[: sc.n_true]),
                        sc.n_true,
                        sum(r.kept[sc.n_true :]),
                        len(sc.closures) - sc.n_true,
                        ate(r.values, sc.truth),
                        cpu,
                    )
                )
            print(_row(kernel.value, rows))
        print()


if __name__ == "__main__":
    main()
