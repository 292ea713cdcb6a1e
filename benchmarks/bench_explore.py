"""Exploration strategies under perfect data association (the oracle), side by side.

Prints, per world and strategy: the most open nodes at any time (the paper's Fig. 11), the
travel length (the paper: RNNA 19 km against DFS 11 km) and the number of moves; each world
twice, with the exact GVG lengths and with ``--noise`` (default 2 %) relative odometric
noise on the belief's edge lengths, where exact ties never occur (the paper's literal rule,
``rnna_paper``, against the tolerant default ``rnna``); then how the wall time grows with the
world (street lattices of 240, 1,000 and 4,000 nodes). ``--plot FILE`` draws open nodes
against mapped nodes.

    python benchmarks/bench_explore.py --seeds 0,1,2 [--noise 0.02] [--plot fig11.png]

Measured (default world seeds 0, 1, 2; max open / travel km): rnna_paper 42/263.4,
43/260.4, 31/261.2 exact and 53/262.1, 50/264.3, 56/259.5 at 2 %; rnna 27/256.9, 21/261.5,
21/258.0 either way; rnna_compact 27/256.9, 26/261.7, 21/261.1 exact; dfs 39/178.1,
31/190.5, 35/190.9. The 15 x 16 lattice: rnna 16/284.0 either way, rnna_paper 16 exact and
60 at 2 %.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hsslam.explore import explore_oracle
from hsslam.explore.synthetic import lattice_gvg

STRATEGIES = ("rnna_paper", "rnna", "rnna_compact", "dfs", "dfs_nearest")


def _worlds(seeds: list[int], noise: float) -> dict[str, tuple[object, float]]:
    """Name -> (GVG, relative length noise of the belief)."""
    from hsslam.gvg import extract_gvg  # the extractor is heavy; only for the HSE rows
    from hsslam.world.hse import hse

    gvgs = {"lattice 15x16": lattice_gvg(15, 16)}
    for seed in seeds:
        gvgs[f"hse seed {seed}"] = extract_gvg(hse(seed=seed))
    worlds: dict[str, tuple[object, float]] = {}
    for name, gvg in gvgs.items():
        worlds[name] = (gvg, 0.0)
        if noise > 0:
            worlds[f"{name} {100 * noise:g}%"] = (gvg, noise)
    return worlds


def _table(worlds: dict[str, tuple[object, float]]) -> dict[str, dict[str, object]]:
    print(
        f"{'world':16s} {'nodes':>5s} {'edge km':>8s}  "
        + "  ".join(f"{s:>20s}" for s in STRATEGIES)
    )
    print(
        f"{'':16s} {'':5s} {'':8s}  "
        + "  ".join(f"{'open     km  moves':>20s}" for _ in STRATEGIES)
    )
    results: dict[str, dict[str, object]] = {}
    for name, (gvg, noise) in worlds.items():
        row = {s: explore_oracle(gvg, s, length_noise=noise, seed=0) for s in STRATEGIES}
        results[name] = row
        km = sum(e.length for e in gvg.edges) / 1000
        cells = "  ".join(
            f"{r.max_open:>6d} {r.travel_km:6.1f} {len(r.traversals):6d}{'' if r.map_equal else '!'}"
            for r in row.values()
        )
        print(f"{name:16s} {len(gvg):5d} {km:8.1f}  {cells}")
    return results


def _summary(results: dict[str, dict[str, object]]) -> None:
    for noisy in (False, True):
        hse = [
            row
            for name, row in results.items()
            if name.startswith("hse") and name.endswith("%") == noisy
        ]
        if hse:
            print(f"\nHSE seeds{' with length noise' if noisy else ''}, mean (min-max):")
            _summary_lines(hse)


def _summary_lines(hse: list[dict[str, object]]) -> None:
    for s in STRATEGIES:
        opens = np.array([row[s].max_open for row in hse])
        kms = np.array([row[s].travel_km for row in hse])
        print(
            f"  {s:13s} max open {opens.mean():5.1f} ({opens.min()}-{opens.max()})   "
            f"travel {kms.mean():6.1f} km ({kms.min():.1f}-{kms.max():.1f})"
        )


def _scaling() -> None:
    print("\noracle wall time (s) on street lattices")
    print(f"{'nodes':>6s}  " + "  ".join(f"{s:>13s}" for s in STRATEGIES))
    for rows, cols in ((15, 16), (31, 32), (63, 64)):
        gvg = lattice_gvg(rows, cols)
        times = []
        for s in STRATEGIES:
            t0 = time.perf_counter()
            r = explore_oracle(gvg, s)
            times.append(time.perf_counter() - t0)
            assert r.map_equal
        print(f"{len(gvg):6d}  " + "  ".join(f"{t:13.3f}" for t in times))


def _plot(results: dict[str, dict[str, object]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = min(4, len(results))
    nrow = -(-len(results) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 3.2 * nrow), squeeze=False)
    for ax in axes.flat[len(results) :]:
        ax.set_visible(False)
    for ax, (name, row) in zip(axes.flat, results.items(), strict=False):
        for s, r in row.items():
            ax.plot(np.arange(2, len(r.open_after_new) + 2), r.open_after_new, label=s, lw=1)
        ax.set_title(name)
        ax.set_xlabel("mapped nodes")
    for ax in axes[:, 0]:
        ax.set_ylabel("open nodes")
    axes[0][0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"\nwrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2", help="HSE world seeds, comma separated")
    parser.add_argument(
        "--noise", type=float, default=0.02, help="relative edge-length noise (0: none)"
    )
    parser.add_argument("--plot", default=None, help="write open vs mapped nodes to this PNG")
    parser.add_argument("--no-scaling", action="store_true", help="skip the lattice scaling")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    results = _table(_worlds(seeds, args.noise))
    _summary(results)
    if not args.no_scaling:
        _scaling()
    if args.plot:
        _plot(results, args.plot)


if __name__ == "__main__":
    main()
