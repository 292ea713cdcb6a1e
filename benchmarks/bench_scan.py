"""Benchmark: the scan test with its heading start against the plain Gauss-Newton fit from the
told heading (the method before it: ``scan_test(..., heading_search=False)``).

Run from the project root::

    python benchmarks/bench_scan.py [--stops 80] [--errors 13] [--seed 0] [--stop-jitter 0]

For each world it ray-casts pairs of scans at the same stop (1 degree beams, 5 cm range noise),
the second facing along another street or aisle than the first, and tests the second against
the first at headings that err by up to 2 sigma_heading (0.05 rad), as an arrival's heading
from its edge angles does. It prints, per world and method, the tests whose p is below the
test's threshold ``gamma_s`` (1e-3: a true revisit rejected) or below 0.05, the smallest p, and
the time per test (median of all tests). The third method is the test as a known move's check
asks it (``accept=0.5``: stop at the first round that passes clearly; only whether p <=
``gamma_s`` is used), whose rejections must equal HEAD's. Worlds: warehouse032 (``../shared/maps``; skipped
with a note where absent), the identical-block and varied-block worlds of ``hse``.

With ``--stop-jitter SIGMA`` (metres per axis) each scan is taken off the meet point, as the
robot's ``--stop-jitter`` fault stops, every method is told the stop precision (the offset
prior of ``association.stop_sigma``), a fourth method is the test for stops apart
(``visibility=True``, which the SLAM uses when ``stop_sigma`` is above 0), and for each method
a second line counts its passes of two *different* crossings of one degree (``--stops``
pairs, the best of the four quarter-turn headings): false passes.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np

from hsslam.associate.scan import SCAN_SIGMA_OFFSET, scan_test
from hsslam.config import SLAMConfig
from hsslam.gvg import extract_gvg
from hsslam.robot.sensor import RayCaster, take_scan
from hsslam.world import OccupancyGrid, load_map
from hsslam.world.hse import hse

MAPS = Path(__file__).resolve().parents[1] / ".." / "shared" / "maps"
SIGMA_HEADING = 0.05
GAMMA_S = 1e-3


def _stops(grid: OccupancyGrid, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    gvg = extract_gvg(grid)
    nodes = [gvg.node(i) for i in gvg.node_ids if gvg.node(i).degree >= 3]
    pick = rng.choice(len(nodes), size=min(count, len(nodes)), replace=False)
    return [nodes[int(k)] for k in pick]


def run_world(name: str, grid: OccupancyGrid, args: argparse.Namespace) -> None:
    rng = np.random.default_rng(args.seed)
    caster = RayCaster(grid)
    # The SLAM's range sigma: the sensor's and the map's cells (``hsslam.pipeline``).
    sigma = math.hypot(0.05, SLAMConfig().association.scan_cells * grid.resolution)
    jitter = args.stop_jitter
    offset = math.hypot(SCAN_SIGMA_OFFSET, math.sqrt(2.0) * jitter)
    errors = np.linspace(-2.0 * SIGMA_HEADING, 2.0 * SIGMA_HEADING, args.errors)
    methods = {
        "from the told heading": {"heading_search": False},
        "heading start (HEAD)": {},
        "HEAD, accept at 0.5": {"accept": 0.5},
    }
    if jitter > 0.0:
        methods["stops apart (visibility)"] = {"visibility": True}
    results: dict[str, tuple[list[float], list[float]]] = {m: ([], []) for m in methods}

    def stop(node, heading: float) -> np.ndarray:
        # (No draw without jitter: the pairs are then those of the plain benchmark.)
        shift = rng.normal(0.0, jitter, 2) if jitter > 0.0 else np.zeros(2)
        return np.array([*(np.asarray(node.xy) + shift), heading])

    nodes = _stops(grid, args.stops, rng)
    for node in nodes:
        # Face along two of the node's edges, as a robot that arrived by them does.
        angles = [s.angle for s in node.slots]
        a, b = rng.choice(len(angles), size=2, replace=False)
        theta_s, theta_a = angles[int(a)] + math.pi, angles[int(b)] + math.pi
        stored = take_scan(caster, stop(node, theta_s), 360, 80.0, 0.05, rng)
        arrival = take_scan(caster, stop(node, theta_a), 360, 80.0, 0.05, rng)
        for e in errors:
            for label, kwargs in methods.items():
                t0 = time.perf_counter()
                p = scan_test(
                    arrival,
                    theta_a - theta_s + e,
                    stored,
                    sigma,
                    sigma_offset=offset,
                    sigma_heading=SIGMA_HEADING,
                    **kwargs,
                ).p_value
                results[label][0].append(p)
                results[label][1].append(time.perf_counter() - t0)
    for label in methods:
        p = np.array(results[label][0])
        ms = 1e3 * statistics.median(results[label][1])
        print(
            f"{name:<18} {label:<26} {p.size:>6} {np.count_nonzero(p < GAMMA_S):>10} "
            f"{np.count_nonzero(p < 0.05):>8} {p.min():>10.2e} {ms:>8.2f}"
        )
    if jitter > 0.0:
        _false_passes(name, caster, nodes, methods, sigma, offset, stop, rng)


def _false_passes(name, caster, nodes, methods, sigma, offset, stop, rng) -> None:
    """Passes of two different crossings of one degree (see the module docstring)."""
    passes = dict.fromkeys(methods, 0)
    pairs = 0
    for _ in range(len(nodes)):
        i, j = rng.choice(len(nodes), size=2, replace=False)
        here, there = nodes[int(i)], nodes[int(j)]
        if len(here.slots) != len(there.slots):
            continue
        pairs += 1
        theta_s = here.slots[0].angle + math.pi
        theta_a = there.slots[int(rng.integers(len(there.slots)))].angle + math.pi
        stored = take_scan(caster, stop(here, theta_s), 360, 80.0, 0.05, rng)
        arrival = take_scan(caster, stop(there, theta_a), 360, 80.0, 0.05, rng)
        for label, kwargs in methods.items():
            kw = {k: v for k, v in kwargs.items() if k != "accept"}
            p = max(
                scan_test(
                    arrival,
                    theta_a - theta_s + k * math.pi / 2,
                    stored,
                    sigma,
                    sigma_offset=offset,
                    sigma_heading=SIGMA_HEADING,
                    **kw,
                ).p_value
                for k in range(4)
            )
            passes[label] += int(p > GAMMA_S)
    for label in methods:
        print(f"{name:<18} {label:<26} false passes: {passes[label]} of {pairs} other crossings")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stops", type=int, default=80, help="stops per world")
    parser.add_argument("--errors", type=int, default=13, help="heading errors per stop")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--stop-jitter", type=float, default=0.0, help="stop offset sigma per axis (m)"
    )
    args = parser.parse_args()
    print(
        f"{'world':<18} {'method':<26} {'tests':>6} {'p < 1e-3':>10} {'p < 0.05':>8} "
        f"{'min p':>10} {'ms/test':>8}"
    )
    warehouse = MAPS / "warehouse032" / "map.yaml"
    if warehouse.is_file():
        run_world("warehouse032", load_map(warehouse), args)
    else:
        print(f"warehouse032: skipped, {warehouse} is absent")
    run_world("identical blocks", hse(seed=0, blocks="identical"), args)
    run_world("varied blocks", hse(seed=0), args)


if __name__ == "__main__":
    main()
