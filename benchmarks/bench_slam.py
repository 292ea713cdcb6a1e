"""Benchmark of the HS-SLAM pipeline: wall time and per-arrival step time against world size,
side by side with the naive variant.

Workload: the generated hyper-symmetric world at 240 (the paper's default, 3.7 km), 1,000 and
4,000 GVG nodes, the edge scaled as ``3700 * sqrt(N / 240)`` metres so that the block pitch
stays about 260 m; odometry uncertainty u = 0.2, seed 0, RNNA. Two variants of the SLAM run on
the same world and the same simulated robot:

* ``hsslam``: the default ``SLAMConfig()``: MLDA over the open nodes only, iSAM2 updates after
  a closure;
* ``naive``: ``SLAMConfig(candidates="all", batch_backend=True)``: every mapped node is a
  candidate and a closure is followed by batch Levenberg-Marquardt over the whole graph.

For each run the script prints the mapping wall time (the SLAM and the simulator, world
building excluded, reported separately), the CPU time of the process over the same span (the
more stable figure when other jobs share the machine), the per-arrival step time of
``HSSLAM.process`` (median, p95, max), and the outcome (success rate, map_correct). The naive
variant stops after ``--budget`` seconds of mapping (default 300 s); a run stopped that way is
labelled ``budget`` with the number of arrivals it got through, and its step times are those
measured so far (the early steps, on a small map: an underestimate of the full run's).

The default variant is also stopped, after ``--fast-budget`` seconds (default 3600 s), and
labelled the same way. Measured on the 2-core machine: the 240-node runs take 21 s (default)
and 31 s of CPU before the naive one's 300 s budget (machine loaded by a sweep); at 1,000 nodes
the default variant maps the world in 130 s of CPU (4741 arrivals, map correct), the naive one
gets through 3552 arrivals in its 300 s; at 4,000 nodes (world built in 14 s) the default
variant got through 6387 arrivals, all associations right, in a 600 s budget. So the whole
script runs for an hour or more; ``--nodes 240`` gives the default world only,
``--fast-budget`` and ``--budget`` cap each run.

Fork cost. After the default variant's run at 240 nodes the script also times forking the
best map hypothesis (:meth:`MapHypothesis.fork`: iSAM2's copy constructor, no re-elimination)
and its pose graph alone (:meth:`PoseGraph.fork`), side by side with two naive deep copies of
the pose graph: re-adding every factor record into a fresh ``PoseGraph`` (one iSAM2 update
each, as the SLAM built it) and a g2o round trip (write, then ``PoseGraph.from_g2o``, one batch
update). ``--fork-only`` runs that default world and this comparison alone (about 30 s).

Multi-hypothesis cost. ``--hypotheses`` maps the 240-node world twice with varied blocks and
twice with identical ones (``WorldSpec(blocks="identical")``, where every crossing of a kind
looks the same and the SLAM keeps several map hypotheses): with the default multi-hypothesis
association and with the single rule (``association.multi_hypothesis = false``, the baseline),
and prints the CPU ratio and each run's outcome (seeds ``--seeds``, default 0 1 2).
``--blocks identical`` runs the size sweep on identical blocks.

Run: ``python benchmarks/bench_slam.py [--nodes 240 1000 4000] [--budget 300]
[--fast-budget 3600] [--no-naive] [--fork-only] [--hypotheses [--seeds 0 1 2]]
[--blocks identical]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np

from hsslam.backend import PoseGraph
from hsslam.backend.records import FactorKind
from hsslam.config import SLAMConfig
from hsslam.eval.metrics import evaluate_run
from hsslam.pipeline import WorldSpec, build_world, slam_for
from hsslam.robot import RobotParams, Simulator
from hsslam.slam import HSSLAM, SLAMError

UNCERTAINTY = 0.2
SEED = 0
DEFAULT_NODES = (240, 1000, 4000)
#: Edge of the 240-node default world (metres); larger worlds keep its block pitch.
BASE_SIZE_M = 3700.0
BASE_NODES = 240


@dataclass(frozen=True)
class Figures:
    """One run's measurements."""

    variant: str
    nodes: int
    gvg_nodes: int
    status: str
    arrivals: int
    wall_s: float
    cpu_s: float
    step_ms: np.ndarray
    success_rate: float
    map_correct: bool | None


def size_for(nodes: int) -> float:
    """World edge (metres) with the default world's block pitch (about 260 m)."""
    return BASE_SIZE_M * math.sqrt(nodes / BASE_NODES)


def drive(
    grid, gvg, config: SLAMConfig, variant: str, nodes: int, budget_s: float, seed: int = SEED
) -> tuple[Figures, HSSLAM]:
    """Map the world live, as :func:`hsslam.pipeline.run` does without outputs, stopping after
    ``budget_s`` seconds of wall time; the figures and the SLAM as it ended."""
    params = RobotParams.from_uncertainty(UNCERTAINTY, gvg)
    sim = Simulator(grid, gvg, params, seed=seed)
    slam = slam_for(params, config, grid.resolution)
    limit = config.limits.traversals_per_edge * len(gvg.edges)
    start_node = sim.node
    truths: list[int] = []
    status = "complete"
    wall0, cpu0 = time.perf_counter(), time.process_time()
    slam.start(sim.observe())
    while True:
        move = slam.next_move()
        if move is None:
            break
        if len(truths) >= limit:
            status = "step_limit"
            break
        if time.perf_counter() - wall0 > budget_s:
            status = "budget"
            break
        t = sim.traverse(move)
        truths.append(t.truth.to_node)
        try:
            slam.process(t)
        except SLAMError:
            status = "diverged"
            break
        if len(slam.belief) > config.limits.map_growth * len(gvg):
            status = "diverged"  # as the pipeline stops a map grown past the world
            break
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    done = len(slam.arrivals)
    metrics = evaluate_run(
        slam.arrivals,
        truths[:done],
        start_node,
        slam.map_edges(),
        slam.belief.n_open() == 0,
        slam.estimates(),
        gvg,
    )
    figures = Figures(
        variant,
        nodes,
        len(gvg),
        status,
        done,
        wall,
        cpu,
        np.array(slam.step_times_s) * 1000.0,
        metrics.success_rate,
        metrics.map_correct if status == "complete" else None,
    )
    return figures, slam


def rebuild(graph: PoseGraph) -> PoseGraph:
    """The naive deep copy: every factor record re-added, in order, into a fresh graph (a
    between factor that reaches a new node from an existing one adds that node)."""
    out = PoseGraph(graph.config)
    for r in graph.factors():
        if r.kind is FactorKind.PRIOR:
            out.add_first(r.i, r.measurement, r.covariance)
        elif r.i in out and r.j in out:
            out.add_between(r.i, r.j, r.measurement, r.covariance)
        elif r.i in out:
            out.add_node(r.j, r.i, r.measurement, r.covariance)
        else:  # reached from j: the inverse pose, its covariance carried by the adjoint
            z = gtsam.Pose2(*r.measurement)
            ad = np.asarray(z.AdjointMap())
            out.add_node(r.i, r.j, z.inverse(), ad @ r.covariance @ ad.T)
    return out


def g2o_round_trip(graph: PoseGraph, folder: Path) -> PoseGraph:
    """The naive deep copy through a file: write g2o, read it back (one batch update)."""
    path = folder / "graph.g2o"
    graph.write_g2o(path)
    return PoseGraph.from_g2o(path, config=graph.config)


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls (milliseconds)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def fork_costs(slam: HSSLAM) -> None:
    """Print the fork cost of the best hypothesis side by side with naive deep copies."""
    h = slam.best
    g = h.graph
    copy = rebuild(g)
    # The rebuild must be a copy of the graph: every factor and every pose.
    assert copy.num_factors == g.num_factors and copy.num_nodes == g.num_nodes
    with tempfile.TemporaryDirectory() as tmp:
        rows = [
            ("MapHypothesis.fork()", median_ms(h.fork, 20), 20),
            ("PoseGraph.fork()", median_ms(g.fork, 20), 20),
            ("re-add every factor", median_ms(lambda: rebuild(g), 3), 3),
            ("g2o round trip", median_ms(lambda: g2o_round_trip(g, Path(tmp)), 5), 5),
        ]
    print(
        f"fork cost of the best hypothesis: {g.num_nodes} poses, {g.num_factors} factors, "
        f"{len(h.belief)} map nodes (median wall time)"
    )
    base = rows[0][1]
    for name, ms, n in rows:
        print(f"  {name:<22} {ms:>9.3f} ms  x{ms / base:>7.1f}  (median of {n})")


def row(f: Figures) -> str:
    s = f.step_ms
    med, p95, top = (
        (float(np.median(s)), float(np.percentile(s, 95)), float(s.max())) if s.size else (0,) * 3
    )
    mc = "-" if f.map_correct is None else str(f.map_correct)
    return (
        f"{f.nodes:>6} {f.gvg_nodes:>5} {f.variant:<7} {f.status:<10} {f.arrivals:>6} "
        f"{f.wall_s:>9.1f} {f.cpu_s:>9.1f} {med:>8.2f} {p95:>8.2f} {top:>9.1f} "
        f"{f.success_rate:>8.3f} {mc:>6}"
    )


HEADER = (
    f"{'N':>6} {'gvg':>5} {'variant':<7} {'status':<10} {'arriv':>6} {'wall_s':>9} "
    f"{'cpu_s':>9} {'med_ms':>8} {'p95_ms':>8} {'max_ms':>9} {'success':>8} {'map_ok':>6}"
)


def hypothesis_costs(seeds: list[int], budget_s: float) -> None:
    """CPU of multi-hypothesis association against the single rule, varied and identical
    blocks, 240 nodes, u = 0.2."""
    single = SLAMConfig.model_validate({"association": {"multi_hypothesis": False}})
    print(f"u = {UNCERTAINTY}, RNNA, 240-node world; multi-hypothesis against the single rule")
    print(f"{'blocks':<10} {'seed':>4} " + HEADER + f" {'alive':>5}")
    for blocks in ("varied", "identical"):
        ratios = []
        for seed in seeds:
            grid, gvg = build_world(WorldSpec(seed=seed, blocks=blocks))
            cpu = {}
            for name, config in (("multi", SLAMConfig()), ("single", single)):
                f, slam = drive(grid, gvg, config, name, BASE_NODES, budget_s, seed)
                cpu[name] = f.cpu_s
                alive = slam.hypotheses.stats().max_alive
                print(f"{blocks:<10} {seed:>4} " + row(f) + f" {alive:>5}", flush=True)
            ratios.append(cpu["multi"] / cpu["single"])
        print(f"  {blocks}: CPU multi / single " + ", ".join(f"x{r:.2f}" for r in ratios))


def summarise(results: list[Figures], variants: list[str], sizes: list[int]) -> None:
    """The table of every run, step-time growth with the world size, naive against hsslam."""
    print()
    print(HEADER)
    for f in results:
        print(row(f))
    print()
    print("growth of the median and p95 step time from the smallest world (same variant):")
    for name in variants:
        mine = [f for f in results if f.variant == name and f.step_ms.size]
        if len(mine) < 2:
            continue
        base = mine[0]
        for f in mine[1:]:
            ratio_med = float(np.median(f.step_ms) / np.median(base.step_ms))
            ratio_p95 = float(np.percentile(f.step_ms, 95) / np.percentile(base.step_ms, 95))
            note = "" if f.status == "complete" else f" ({f.status}: first {f.arrivals} only)"
            print(
                f"  {name:<7} N {base.nodes} -> {f.nodes}: median x{ratio_med:.2f}, "
                f"p95 x{ratio_p95:.2f}{note}"
            )
    print()
    print("naive / hsslam at the same N (naive runs cut by the budget compare their steps so")
    print("far with the full hsslam run):")
    for n in sizes:
        pair = {f.variant: f for f in results if f.nodes == n}
        if "naive" in pair and "hsslam" in pair and pair["naive"].step_ms.size:
            a, b = pair["hsslam"], pair["naive"]
            per_arrival = (b.wall_s / max(b.arrivals, 1)) / (a.wall_s / max(a.arrivals, 1))
            print(
                f"  N {n}: median step x{np.median(b.step_ms) / np.median(a.step_ms):.1f}, "
                f"p95 x{np.percentile(b.step_ms, 95) / np.percentile(a.step_ms, 95):.1f}, "
                f"wall per arrival x{per_arrival:.1f} [{b.status}]"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nodes", type=int, nargs="+", default=list(DEFAULT_NODES))
    parser.add_argument(
        "--budget", type=float, default=300.0, help="naive variant's mapping budget (s)"
    )
    parser.add_argument(
        "--fast-budget", type=float, default=3600.0, help="default variant's budget (s)"
    )
    parser.add_argument("--no-naive", action="store_true", help="skip the naive variant")
    parser.add_argument(
        "--hypotheses",
        action="store_true",
        help="only the multi-hypothesis cost (varied and identical blocks)",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--blocks", choices=("varied", "identical"), default="varied")
    parser.add_argument(
        "--fork-only",
        action="store_true",
        help="only the 240-node default run and its fork cost",
    )
    args = parser.parse_args()
    if args.hypotheses:
        hypothesis_costs(args.seeds, args.fast_budget)
        return
    if args.fork_only:
        grid, gvg = build_world(WorldSpec(size_m=size_for(BASE_NODES), nodes=BASE_NODES, seed=SEED))
        f, slam = drive(grid, gvg, SLAMConfig(), "hsslam", BASE_NODES, args.fast_budget)
        print(HEADER)
        print(row(f))
        fork_costs(slam)
        return
    variants = [("hsslam", SLAMConfig(), args.fast_budget)]
    if not args.no_naive:
        variants.append(("naive", SLAMConfig(candidates="all", batch_backend=True), args.budget))
    results: list[Figures] = []
    print(
        f"u = {UNCERTAINTY}, seed {SEED}, RNNA, {args.blocks} blocks; "
        "world edge 3700 * sqrt(N / 240) m"
    )
    for n in args.nodes:
        size = size_for(n)
        b0 = time.perf_counter()
        grid, gvg = build_world(WorldSpec(size_m=size, nodes=n, seed=SEED, blocks=args.blocks))
        print(
            f"N = {n}: {size:.0f} m world, {len(gvg)} GVG nodes, {len(gvg.edges)} edges, "
            f"built in {time.perf_counter() - b0:.1f} s",
            flush=True,
        )
        for name, config, budget in variants:
            f, slam = drive(grid, gvg, config, name, n, budget)
            results.append(f)
            print("  " + row(f), flush=True)
            if name == "hsslam" and n == BASE_NODES:
                fork_costs(slam)
    summarise(results, [name for name, _, _ in variants], args.nodes)


if __name__ == "__main__":
    main()
