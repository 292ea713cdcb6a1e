"""Benchmark the robot simulator on the default HSE: traversals per second with and without
scans, side by side with a naive baseline (per-step Python covariance recursion and per-beam
Python ray marching) on a sample of the same traversals; then the run-log rates.

Run: ``python benchmarks/bench_sim.py [--traversals 1000] [--baseline 20]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from hsslam.gvg import extract_gvg
from hsslam.robot import RobotParams, Simulator, Traversal
from hsslam.world.grid import OccupancyGrid
from hsslam.world.hse import hse


def drive(sim: Simulator, n: int, seed: int) -> tuple[list[Traversal], float]:
    """``n`` traversals with uniformly random slot choices; returns them and the seconds."""
    choose = np.random.default_rng(seed)
    start = time.perf_counter()
    out = [sim.traverse(int(choose.integers(sim.observe().degree))) for _ in range(n)]
    return out, time.perf_counter() - start


# --- the naive baseline ------------------------------------------------------------------------


def naive_covariance(m_r: np.ndarray, m_l: np.ndarray, b: float, k: float) -> np.ndarray:
    """The textbook per-step recursion S' = Fp S Fp^T + Fu Q Fu^T in a Python loop."""
    x = y = th = 0.0
    cov = np.zeros((3, 3))
    for dr, dl in zip(m_r.tolist(), m_l.tolist(), strict=True):
        ds, dth = 0.5 * (dr + dl), (dr - dl) / b
        a = th + 0.5 * dth
        c, s = math.cos(a), math.sin(a)
        fp = np.array([[1, 0, -ds * s], [0, 1, ds * c], [0, 0, 1]])
        h = ds / (2 * b)
        fu = np.array(
            [
                [0.5 * c - h * s, 0.5 * c + h * s],
                [0.5 * s + h * c, 0.5 * s - h * c],
                [1 / b, -1 / b],
            ]
        )
        q = np.diag([k * abs(dr), k * abs(dl)])
        cov = fp @ cov @ fp.T + fu @ q @ fu.T
        x, y, th = x + ds * c, y + ds * s, th + dth
    return cov


def naive_scan(grid: OccupancyGrid, pose: np.ndarray, n_beams: int, max_range: float) -> list:
    """Per-beam Python ray marching in half-cell steps."""
    step = 0.5 * grid.resolution
    ranges = []
    for i in range(n_beams):
        a = pose[2] - math.pi + 2 * math.pi * i / n_beams
        c, s = math.cos(a), math.sin(a)
        r = math.inf
        t = 0.0
        while t <= max_range:
            if not grid.is_free(np.array([pose[0] + t * c, pose[1] + t * s])):
                r = t
                break
            t += step
        ranges.append(r)
    return ranges


def time_baseline(grid: OccupancyGrid, params: RobotParams, sample: list[Traversal]) -> float:
    """Seconds per traversal of the naive covariance and scan on ``sample``."""
    start = time.perf_counter()
    for tr in sample:
        naive_covariance(tr.encoders[:, 0], tr.encoders[:, 1], params.wheelbase, params.k_r)
        naive_scan(grid, tr.truth.end_pose, params.n_beams, params.max_range)
    return (time.perf_counter() - start) / len(sample)


# --- run-log rates (owned by the logs engineer) ------------------------------------------------


def bench_log_rates(params: RobotParams, traversals: list[Traversal]) -> None:
    """PLACE FOR THE LOG RATES: write and read ``traversals`` through ``hsslam.logs`` and
    print records/s and MB/s. Left to the owner of ``hsslam/logs/`` (issue 3, item 6)."""
    try:
        import hsslam.logs  # noqa: F401  (lazy: the logs package is written separately)
    except ImportError:
        print("log rates: hsslam.logs not available")
        return
    print("log rates: not measured here yet (bench_log_rates is for the logs engineer)")


# --- main --------------------------------------------------------------------------------------


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--traversals", type=int, default=1000)
    parser.add_argument("--baseline", type=int, default=20, help="traversals for the baseline")
    parser.add_argument("--u", type=float, default=0.2)
    args = parser.parse_args()

    t0 = time.perf_counter()
    world = hse()
    gvg = extract_gvg(world)
    print(
        f"default HSE: {world.shape[1]} x {world.shape[0]} cells at {world.resolution} m, "
        f"GVG {len(gvg)} nodes, {len(gvg.edges)} edges, median edge "
        f"{gvg.median_edge_length():.1f} m ({time.perf_counter() - t0:.2f} s)"
    )
    params = RobotParams.from_uncertainty(args.u, gvg, systematic=(1.02, 1.05))
    no_scan = RobotParams.from_dict({**params.to_dict(), "n_beams": 1})
    print(
        f"robot: wheelbase {params.wheelbase} m, step {params.step} m, k = {params.k_r:.3e} m "
        f"(u = {args.u}), {params.n_beams} beams to {params.max_range} m"
    )

    trs, secs = drive(Simulator(world, gvg, params, seed=0), args.traversals, seed=1)
    _, secs_ns = drive(Simulator(world, gvg, no_scan, seed=0), args.traversals, seed=1)
    steps = np.mean([len(t.encoders) for t in trs])
    sample = trs[: args.baseline]
    naive = time_baseline(world, params, sample)
    print(f"mean steps per traversal: {steps:.0f}")
    print(f"{'':34s}{'traversals/s':>14s}{'ms/traversal':>14s}")
    print(
        f"{'simulator, 360-beam scans':34s}{args.traversals / secs:14.0f}{1e3 * secs / args.traversals:14.3f}"
    )
    print(
        f"{'simulator, 1-beam scans':34s}{args.traversals / secs_ns:14.0f}{1e3 * secs_ns / args.traversals:14.3f}"
    )
    print(f"{'naive loops (cov + scan only)':34s}{1 / naive:14.1f}{1e3 * naive:14.3f}")
    print(f"speed-up over the naive baseline: {naive / (secs / args.traversals):.0f}x")
    bench_log_rates(params, trs)


if __name__ == "__main__":
    main()
