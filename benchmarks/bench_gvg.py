"""Benchmark: ``extract_gvg`` against the plain route a user would otherwise take.

The plain route: scikit-image ``skeletonize`` of the free space, the skeleton as a networkx
pixel graph (8-neighbours), junction pixels (>= 3 skeleton neighbours) grouped into nodes whose
degree is the number of branches leaving the group, end pixels as degree-1 nodes; no pruning.

Run from the project root::

    python benchmarks/bench_gvg.py [--repeat 3]

It prints, for the default hyper-symmetric world (``hse()``, 3.7 km, 240 requested nodes,
2 m cells) and for the real maps warehouse032, tb3_world and depot (from ``../shared/maps``),
and a rough-walled corridor, the wall time of each
route (median of ``--repeat`` runs) and the node counts by degree each gives.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import networkx as nx
import numpy as np
from skimage.morphology import skeletonize

from hsslam.gvg import extract_gvg
from hsslam.world import OccupancyGrid, load_map
from hsslam.world.hse import hse

MAPS = Path(__file__).resolve().parents[1] / ".." / "shared" / "maps"


def naive_skeleton_graph(grid: OccupancyGrid) -> dict[int, int]:
    """Node counts by degree of the unpruned skeleton pixel graph."""
    free = np.pad(grid.free, 1)
    skel = skeletonize(free)
    g = nx.Graph()
    rows, cols = np.nonzero(skel)
    pixels = set(zip(rows.tolist(), cols.tolist(), strict=True))
    g.add_nodes_from(pixels)
    for r, c in pixels:
        for dr, dc in ((0, 1), (1, -1), (1, 0), (1, 1)):
            if (r + dr, c + dc) in pixels:
                g.add_edge((r, c), (r + dr, c + dc))
    junction = [p for p in g if g.degree(p) >= 3]
    counts: Counter[int] = Counter(1 for p in g if g.degree(p) == 1)
    for group in nx.connected_components(g.subgraph(junction)):
        branches = {q for p in group for q in g[p] if q not in group}
        counts[len(branches)] += 1
    return dict(sorted(counts.items()))


def rough_corridor(seed: int = 0) -> OccupancyGrid:
    """A 6 m corridor, 38 m long at 0.1 m, with a 0.3-1.5 m deep dent in each wall every 2 m:
    its GVG is one edge; every dent grows a spur of the plain skeleton."""
    rng = np.random.default_rng(seed)
    free = np.zeros((120, 400), dtype=bool)
    free[30:90, 10:390] = True
    for c0 in range(60, 340, 20):
        for bottom in (True, False):
            depth, width = int(rng.integers(3, 16)), int(rng.integers(4, 12))
            c = c0 + int(rng.integers(0, 8))
            rows = slice(30 - depth, 30) if bottom else slice(90, 90 + depth)
            free[rows, c : c + width] = True
    return OccupancyGrid.from_free_mask(free, 0.1)


def timed(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    t_world, grid_hse = timed(hse, args.repeat)
    worlds: list[tuple[str, OccupancyGrid, float | None]] = [("hse() default", grid_hse, t_world)]
    worlds.append(("rough corridor", rough_corridor(), None))
    # warehouse032 as asked; tb3_world and depot are rough real scans, where the plain
    # skeleton's spurs show.
    for name, rel in (
        ("warehouse032", "warehouse032/map.yaml"),
        ("tb3_world", "tb3_world/map.yaml"),
        ("depot", "depot/depot.yaml"),
    ):
        if (MAPS / rel).is_file():
            worlds.append((name, load_map(MAPS / rel), None))
        else:
            print(f"{name} not found at {MAPS / rel}; skipped")

    print(f"{'world':<15} {'cells':>11} {'route':<22} {'time s':>8}  counts by degree")
    for name, grid, t_gen in worlds:
        cells = f"{grid.shape[0]}x{grid.shape[1]}"
        t_ours, gvg = timed(lambda grid=grid: extract_gvg(grid), args.repeat)
        t_naive, naive = timed(lambda grid=grid: naive_skeleton_graph(grid), args.repeat)
        if t_gen is not None:
            print(f"{name:<15} {cells:>11} {'world generation':<22} {t_gen:8.3f}")
        print(f"{name:<15} {cells:>11} {'extract_gvg':<22} {t_ours:8.3f}  {gvg.degree_counts()}")
        print(f"{name:<15} {cells:>11} {'skeletonize+networkx':<22} {t_naive:8.3f}  {naive}")
        if t_gen is not None:
            print(f"{name:<15} {cells:>11} {'world + extract_gvg':<22} {t_gen + t_ours:8.3f}")


if __name__ == "__main__":
    main()
