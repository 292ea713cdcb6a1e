"""Sweep throughput: runs per minute serially (the baseline), with 2 local processes, and on a
Dask LocalCluster of 2 single-threaded workers, on the same small sweep; checks that the three
tables agree apart from their timing columns.

Run with ``python benchmarks/bench_sweep.py [--seeds N] [--size-m S --nodes N]``. The wall time
of each executor includes starting its workers (spawned processes import gtsam once each),
which is what a user waits for; on runs of a second or two that start-up is a visible share.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from hsslam.eval import SweepSpec, read_table, run_sweep
from hsslam.eval.sweep_table import comparable


def _time(label: str, spec: SweepSpec, root: Path, **kwargs) -> tuple[str, float, Path]:
    out = root / label.replace(" ", "_")
    began = time.perf_counter()
    run_sweep(spec, out, progress=False, **kwargs)
    return label, time.perf_counter() - began, out / "sweep.csv"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--size-m", type=float, default=700.0)
    parser.add_argument("--nodes", type=int, default=20)
    args = parser.parse_args()
    spec = SweepSpec(
        strategies=("rnna", "dfs"),
        uncertainties=(0.05, 0.2),
        seeds=args.seeds,
        size_m=args.size_m,
        nodes=args.nodes,
    )
    n = len(spec.runs())
    print(
        f"sweep: {n} runs (rnna, dfs x u 0.05, 0.2 x {args.seeds} seeds) on an HSE of "
        f"{args.size_m:g} m, {args.nodes} nodes; {os.cpu_count()} CPUs"
    )
    import distributed

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        results = [_time("serial", spec, root)]
        results.append(_time("2 processes", spec, root, executor="processes", workers=2))
        results.append(_time("dask LocalCluster 2", spec, root, executor="dask", workers=2))
        # A cluster already running: the workers' start-up is not in the time.
        with distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            results.append(
                _time("dask running cluster 2", spec, root, scheduler=cluster.scheduler_address)
            )
        base = results[0][1]
        print(f"{'executor':<24}{'wall s':>9}{'runs/min':>10}{'vs serial':>11}")
        for label, wall, _ in results:
            print(f"{label:<24}{wall:>9.1f}{60 * n / wall:>10.1f}{base / wall:>10.2f}x")
        tables = [comparable(read_table(path)) for *_, path in results]
        same = all(t == tables[0] for t in tables[1:])
        print(f"tables identical apart from timing columns: {same}")
        per_run = [r.wall_time_s for r in read_table(results[0][2])]
        print(f"serial per-run wall time: mean {sum(per_run) / n:.2f} s, max {max(per_run):.2f} s")


if __name__ == "__main__":
    main()
