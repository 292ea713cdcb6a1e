"""Benchmark of hsslam.backend.PoseGraph: iSAM2 against batch re-optimisation.

Workload: a seeded random walk on a grid world (1 m cells, Manhattan headings); every step
creates a new pose node, and on arrival in a cell visited before a loop closure to one of
the earlier poses there is added with probability ``CLOSURE_PROB``. For each graph size the
script times, side by side in the same run:

* iSAM2 (``PoseGraph.add_node`` / ``add_between``), per step, default settings;
* the naive baseline: batch Levenberg-Marquardt over all factors after each closure
  (subsampled to at most ``MAX_BATCH_RUNS`` evenly spaced closures, see the output);
* joint-marginal queries of (current node, random earlier node), the data-association
  pattern: ``PoseGraph.joint_marginal`` (iSAM2 Bayes tree) against building
  ``gtsam.Marginals`` per query (capped at ``MAX_MARGINALS_RUNS`` queries);
* the joint marginals of ``N_PAIRS`` pairs at once (the exclusion's coincidence terms):
  ``PoseGraph.pair_marginals`` (one query) against ``joint_marginal`` per pair.

Then a check on a public graph shipped with the gtsam wheel (W10000, Olson's 10000-pose
Manhattan-world graph in TORO format): converted to g2o, loaded with
``PoseGraph.from_g2o`` and solved with ``PoseGraph.optimize``, against gtsam's own LM.

Run: ``python benchmarks/bench_backend.py`` (about 2-4 minutes on a 2-core machine).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import gtsam
import numpy as np

from hsslam.backend import PoseGraph

SEED = 20240601
SIZES = (100, 1000, 10000)
CLOSURE_PROB = 0.2
MIN_LOOP = 10  # no closure to one of the last MIN_LOOP poses: that is odometry, not a loop
MAX_BATCH_RUNS = 25
N_QUERIES = 200
MAX_MARGINALS_RUNS = 10
N_PAIRS = 16  # close pairs charged per exclusion update, about (the 60-node world: 16)
N_PAIR_ROUNDS = 30
ODO_COV = np.diag([0.01**2, 0.01**2, np.deg2rad(0.5) ** 2])
PRIOR_COV = np.eye(3) * 1e-6

_HEADINGS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])


def _walk(n: int, rng: np.random.Generator) -> tuple[gtsam.Pose2, list]:
    """Start pose and steps ('node'|'closure', i, j, measured delta) of a grid random walk."""
    side = max(6, int(np.sqrt(n) / 1.5))
    cell = np.array([side // 2, side // 2])
    heading = 0
    truth = [gtsam.Pose2(float(cell[0]), float(cell[1]), 0.0)]
    visits: dict[tuple[int, int], list[int]] = {tuple(cell): [0]}
    steps = []

    def measure(a: gtsam.Pose2, b: gtsam.Pose2) -> gtsam.Pose2:
        noise = rng.multivariate_normal(np.zeros(3), ODO_COV)
        return a.between(b).compose(gtsam.Pose2.Expmap(noise))

    for k in range(1, n):
        for _ in range(8):  # turn at random, and away from the walls
            turn = rng.choice([0, 0, 0, 1, -1])
            cand = (heading + turn) % 4
            if np.all((cell + _HEADINGS[cand] >= 0) & (cell + _HEADINGS[cand] < side)):
                heading = cand
                break
        else:
            heading = (heading + 2) % 4
        cell = cell + _HEADINGS[heading]
        truth.append(gtsam.Pose2(float(cell[0]), float(cell[1]), heading * np.pi / 2))
        steps.append(("node", k - 1, k, measure(truth[k - 1], truth[k])))
        earlier = [p for p in visits.get(tuple(cell), []) if p < k - MIN_LOOP]
        if earlier and rng.random() < CLOSURE_PROB:
            j = int(rng.choice(earlier))
            steps.append(("closure", k, j, measure(truth[k], truth[j])))
        visits.setdefault(tuple(cell), []).append(k)
    return truth[0], steps


def _stats(samples_s: list[float]) -> str:
    if not samples_s:
        return f"{'-':>9} {'-':>9} {'-':>9}"
    ms = np.asarray(samples_s) * 1e3
    return f"{np.median(ms):9.3f} {np.percentile(ms, 95):9.3f} {ms.max():9.3f}"


def _run_isam2(start: gtsam.Pose2, steps) -> tuple[PoseGraph, list[float], list[float], float]:
    g = PoseGraph()
    g.add_first(0, start, PRIOR_COV)
    node_t, closure_t = [], []
    start = time.perf_counter()
    for kind, i, j, z in steps:
        t0 = time.perf_counter()
        if kind == "node":
            g.add_node(j, i, z, ODO_COV)
            node_t.append(time.perf_counter() - t0)
        else:
            g.add_between(i, j, z, ODO_COV)
            closure_t.append(time.perf_counter() - t0)
    return g, node_t, closure_t, time.perf_counter() - start


def _run_batch(prior: gtsam.Pose2, steps) -> tuple[list[float], int, int, float]:
    """Naive baseline: accumulate factors, batch LM after (a sample of) the closures."""
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    graph.add(gtsam.PriorFactorPose2(0, prior, gtsam.noiseModel.Gaussian.Covariance(PRIOR_COV)))
    values.insert(0, prior)
    noise = gtsam.noiseModel.Gaussian.Covariance(ODO_COV)
    n_closures = sum(1 for s in steps if s[0] == "closure")
    timed = set(np.linspace(0, n_closures - 1, min(n_closures, MAX_BATCH_RUNS)).astype(int))
    times = []
    closure_no = 0
    for kind, i, j, z in steps:
        graph.add(gtsam.BetweenFactorPose2(i, j, z, noise))
        if kind == "node":
            values.insert(j, values.atPose2(i).compose(z))
            continue
        if closure_no in timed:
            t0 = time.perf_counter()
            values = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
            times.append(time.perf_counter() - t0)
        closure_no += 1
    return times, len(timed), n_closures, graph.error(values)


def _queries(g: PoseGraph, rng: np.random.Generator) -> tuple[list[float], list[float], float]:
    last = g.nodes()[-1]
    others = rng.integers(0, last, size=N_QUERIES)
    isam_t, batch_t = [], []
    worst = 0.0
    graph, values = g.factor_graph(), g.values()
    for q, other in enumerate(others):
        t0 = time.perf_counter()
        joint = g.joint_marginal(last, int(other))
        isam_t.append(time.perf_counter() - t0)
        if q < MAX_MARGINALS_RUNS:
            t0 = time.perf_counter()
            ref = gtsam.Marginals(graph, values).jointMarginalCovariance([last, int(other)])
            batch_t.append(time.perf_counter() - t0)
            full = np.block(
                [
                    [ref.at(last, last), ref.at(last, int(other))],
                    [ref.at(int(other), last), ref.at(int(other), int(other))],
                ]
            )
            worst = max(worst, float(np.max(np.abs(joint - full)) / np.max(np.abs(full))))
    return isam_t, batch_t, worst


def _pair_queries(g: PoseGraph, rng: np.random.Generator) -> tuple[list[float], list[float], float]:
    """The exclusion's pattern (``novelty.coincidence_terms``): the joint marginals of
    ``N_PAIRS`` pairs of nodes at once, ``joint_marginal`` per pair against one
    ``pair_marginals`` query; fresh pairs each round (the pair cache never hits)."""
    last = g.nodes()[-1]
    per_pair, batched = [], []
    worst = 0.0
    for _ in range(N_PAIR_ROUNDS):
        ids = rng.choice(last + 1, size=2 * N_PAIRS, replace=False)
        pairs = [(int(a), int(b)) for a, b in zip(ids[::2], ids[1::2], strict=True)]
        t0 = time.perf_counter()
        one = {p: g.joint_marginal(*p) for p in pairs}
        per_pair.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        many = g.pair_marginals(pairs)
        batched.append(time.perf_counter() - t0)
        for p in pairs:
            worst = max(worst, float(np.max(np.abs(many[p] - one[p])) / np.max(np.abs(one[p]))))
    return per_pair, batched, worst


def _bench_sizes() -> None:
    print(f"grid random walk, seed {SEED}, closure probability {CLOSURE_PROB}")
    print("times in ms: median / p95 / max\n")
    header = f"{'nodes':>6} {'closures':>8} {'what':<44} {'median':>9} {'p95':>9} {'max':>9}"
    print(header)
    print("-" * len(header))
    for n in SIZES:
        rng = np.random.default_rng([SEED, n])
        start, steps = _walk(n, rng)
        n_closures = sum(1 for s in steps if s[0] == "closure")
        g, node_t, closure_t, total = _run_isam2(start, steps)
        batch_t, n_timed, _, batch_err = _run_batch(start, steps)
        isam_q, batch_q, worst = _queries(g, rng)
        pair_q, many_q, pair_worst = _pair_queries(g, rng)
        rows = [
            ("iSAM2 add_node (new pose + odometry)", node_t),
            ("iSAM2 add_between (loop closure)", closure_t),
            (f"batch LM after a closure ({n_timed} of {n_closures} timed)", batch_t),
            (f"joint_marginal iSAM2 ({N_QUERIES} queries)", isam_q),
            (f"gtsam.Marginals per query ({len(batch_q)} queries)", batch_q),
            (f"{N_PAIRS} pairs: joint_marginal each", pair_q),
            (f"{N_PAIRS} pairs: one pair_marginals query", many_q),
        ]
        for what, samples in rows:
            print(f"{n:>6} {n_closures:>8} {what:<44} {_stats(samples)}")
        est_batch = float(np.median(batch_t)) * n_closures if batch_t else 0.0
        print(
            f"{'':>6} {'':>8} totals: iSAM2 whole run {total:.2f} s; batch after every closure "
            f"est. {est_batch:.2f} s (median x closures)"
        )
        print(
            f"{'':>6} {'':>8} final error iSAM2 {g.error():.4g}, batch {batch_err:.4g}; "
            f"joint marginal max rel. diff vs Marginals {worst:.2e}; pair_marginals vs "
            f"joint_marginal {pair_worst:.2e}"
        )
    print(
        "\nnote: iSAM2 runs with its default lazy relinearisation (threshold 0.1, skip 10), so its"
        "\nerror is slightly above batch LM's and its marginals, taken at its linearisation point,"
        "\ndiffer from gtsam.Marginals at the estimate by a few percent; with threshold 0 and skip 1"
        "\nthey agree to 1e-6 (tests/test_backend.py)."
    )
    print()


def _bench_public_graph() -> None:
    try:
        path = gtsam.findExampleDataFile("w10000.graph")
    except (FileNotFoundError, RuntimeError):
        print("public graph W10000 not shipped with this gtsam: skipped")
        return
    graph, initial = gtsam.load2D(path)  # TORO-format EDGE2 lines; readG2o rejects them
    prior = gtsam.PriorFactorPose2(
        0, initial.atPose2(0), gtsam.noiseModel.Gaussian.Covariance(PRIOR_COV)
    )
    with tempfile.TemporaryDirectory() as tmp:
        g2o_path = Path(tmp) / "w10000.g2o"
        gtsam.writeG2o(graph, initial, str(g2o_path))
        t0 = time.perf_counter()
        pg = PoseGraph.from_g2o(g2o_path, prior_cov=PRIOR_COV)
        t_load = time.perf_counter() - t0
    full = gtsam.NonlinearFactorGraph(graph)
    full.add(prior)
    t0 = time.perf_counter()
    ref = gtsam.LevenbergMarquardtOptimizer(full, initial, gtsam.LevenbergMarquardtParams())
    ref_values = ref.optimize()
    t_ref = time.perf_counter() - t0
    start = pg.values()
    t0 = time.perf_counter()
    same_start = gtsam.LevenbergMarquardtOptimizer(full, start, gtsam.LevenbergMarquardtParams())
    same_values = same_start.optimize()
    t_same = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = pg.optimize()
    t_opt = time.perf_counter() - t0
    print(f"public graph W10000 ({initial.size()} poses, {graph.size()} factors + gauge prior)")
    print(f"  PoseGraph.from_g2o (parse + one iSAM2 update): {t_load:.2f} s")
    print(
        f"  gtsam LM from the file's poses:           error {full.error(ref_values):.6f}  {t_ref:.2f} s"
    )
    print(
        f"  gtsam LM from PoseGraph's imported estimate: error {full.error(same_values):.6f}  {t_same:.2f} s"
    )
    print(
        f"  PoseGraph.optimize():                     error {result.final_error:.6f}  {t_opt:.2f} s "
        f"({result.iterations} iterations, includes iSAM2 rebuild); error after rebuild "
        f"{pg.error():.6f}"
    )


def main() -> None:
    t0 = time.perf_counter()
    _bench_sizes()
    _bench_public_graph()
    print(f"\nbenchmark wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
