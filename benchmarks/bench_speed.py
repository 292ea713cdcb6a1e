"""Speed of the default run, baseline against HEAD side by side, and HEAD's growth with size.

The baseline is a commit of this repository (``--baseline``, default ``b815adf``, the commit
issue 12 measured from) unpacked into a temporary directory (``git archive``) and run from
there with this interpreter and its packages (the working directory is first on the path of
``python -m``, so the unpacked package is the one imported), or the source directory of
another checkout (``--baseline-src``). HEAD is the installed ``hsslam``, run from a neutral
directory. Both run the same command, ``hsslam run --uncertainty U --seed S`` on the varied-block world (the
baseline's only world; HEAD is told ``--blocks varied``, since its default is the identical
world), each in a process of its own; the figures are

- wall: the process's wall time, start-up and outputs included (what a user waits for);
- CPU: user + system time of the process (``resource.getrusage(RUSAGE_CHILDREN)``);
- step median and p95: ``summary.json``'s per-arrival SLAM step times;
- same decisions: whether ``associations.csv`` is identical (every run's ``map_node`` and
  outcome; a documented modelling change moves it).

Then HEAD's wall time on generated worlds of growing size (``--growth 1000:7600,2000:10750``,
``nodes:size_m``; the issue's 4k and 10k are ``4000:15200,10000:24000``, minutes to hours),
with the exponent of a least-squares fit of log wall on log nodes.

Run with ``python benchmarks/bench_speed.py [--seeds 0 1 2] [--baseline b815adf |
--baseline-src DIR] [--growth 1000:7600,...] [--uncertainty 0.2] [--blocks identical]``
(``--blocks identical``: the side-by-side runs on the identical-block world, HEAD's default,
against a baseline that has it, e.g. ``--baseline 342fa0c``; ``--growth ""`` skips the
growth).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Timing:
    """One run's figures."""

    label: str
    seed: int
    wall_s: float
    cpu_s: float
    step_median_ms: float
    step_p95_ms: float
    arrivals: int
    success_rate: float
    associations: str  # the associations.csv text


def unpack_baseline(commit: str, into: Path) -> Path:
    """``commit`` of this repository unpacked under ``into``; the directory to run it from."""
    src = into / "src"
    src.mkdir(parents=True)
    archive = into / "src.tar"
    with archive.open("wb") as f:
        subprocess.run(["git", "-C", str(ROOT), "archive", commit], stdout=f, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(src, filter="data")
    return src


def timed_run(label: str, cwd: Path, args: list[str], out: Path, seed: int) -> Timing:
    """``python -m hsslam.cli run ARGS --out OUT`` in a process of its own, from ``cwd`` (the
    baseline's source, or a neutral directory for the installed HEAD)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    began = time.perf_counter()
    cmd = [sys.executable, "-m", "hsslam.cli", "run", *args, "--out", str(out), "--no-progress"]
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - began
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise SystemExit(f"bench_speed: {label} seed {seed} failed: {tail[0]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = json.loads((out / "summary.json").read_text())
    steps = summary.get("step_time_ms", {})
    return Timing(
        label,
        seed,
        wall,
        cpu,
        float(steps.get("median", math.nan)),
        float(steps.get("p95", math.nan)),
        int(summary["arrivals"]),
        float(summary["success_rate"]),
        (out / "associations.csv").read_text(),
    )


def growth_exponent(points: list[tuple[int, float]]) -> float:
    """The slope of log wall against log nodes (least squares); NaN with fewer than two."""
    if len(points) < 2:
        return math.nan
    nodes, walls = np.log(np.array(points, dtype=float)).T
    return float(np.polyfit(nodes, walls, 1)[0])


def parse_growth(text: str) -> list[tuple[int, float]]:
    out = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        nodes, _, size = item.partition(":")
        try:
            out.append((int(nodes), float(size)))
        except ValueError:
            raise SystemExit(f"bench_speed: --growth: {item!r} is not NODES:SIZE_M") from None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--uncertainty", type=float, default=0.2)
    parser.add_argument("--baseline", default="b815adf", help="a commit of this repository")
    parser.add_argument("--baseline-src", type=Path, help="the baseline's source directory")
    parser.add_argument("--growth", default="1000:7600,2000:10750", help="NODES:SIZE_M,...")
    parser.add_argument(
        "--blocks",
        choices=("varied", "identical"),
        default="varied",
        help="the world of the side-by-side runs (identical needs a baseline that has it)",
    )
    args = parser.parse_args()
    u = ["--uncertainty", repr(args.uncertainty)]
    print(
        f"default run, {args.blocks} blocks, u = {args.uncertainty:g}, seeds {args.seeds}; "
        f"{os.cpu_count()} CPUs"
    )
    blocks = ["--blocks", args.blocks]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        base_src = args.baseline_src
        if base_src is None:
            base_src = unpack_baseline(args.baseline, root / "baseline")
        # b815adf has one world, the varied one, and no --blocks; later versions have both
        # (and the identical one as their default): they are told which.
        has_blocks = "--blocks" in (base_src / "hsslam" / "cli.py").read_text()
        if not has_blocks and args.blocks != "varied":
            raise SystemExit(
                "bench_speed: the baseline has no --blocks (its world is the varied one)"
            )
        base_blocks = blocks if has_blocks else []
        neutral = root / "head"
        neutral.mkdir()
        rows: list[tuple[Timing, Timing]] = []
        for seed in args.seeds:
            s = ["--seed", str(seed)]
            b = timed_run("baseline", base_src, [*u, *s, *base_blocks], root / f"b{seed}", seed)
            h = timed_run("HEAD", neutral, [*u, *s, *blocks], root / f"h{seed}", seed)
            rows.append((b, h))
        print(
            f"\n{'seed':>4} | {'':8} | {'wall s':>7} | {'CPU s':>7} | {'step med ms':>11} | "
            f"{'step p95 ms':>11} | {'arrivals':>8} | {'right':>6} | same decisions"
        )
        for b, h in rows:
            same = "yes" if b.associations == h.associations else "no"
            for t in (b, h):
                print(
                    f"{t.seed:>4} | {t.label:8} | {t.wall_s:7.2f} | {t.cpu_s:7.2f} | "
                    f"{t.step_median_ms:11.2f} | {t.step_p95_ms:11.2f} | {t.arrivals:>8} | "
                    f"{t.success_rate:6.1%} | {same if t is h else ''}"
                )
        for what in ("wall_s", "cpu_s", "step_p95_ms"):
            ratio = statistics.median(getattr(b, what) / getattr(h, what) for b, h in rows)
            print(f"baseline / HEAD, median over seeds, {what}: {ratio:.2f}x")
        points = []
        for nodes, size in parse_growth(args.growth):
            t = timed_run(
                "HEAD",
                neutral,
                [
                    *u,
                    "--seed",
                    "0",
                    "--blocks",
                    "varied",
                    "--nodes",
                    str(nodes),
                    "--size-m",
                    repr(size),
                ],
                root / f"g{nodes}",
                0,
            )
            points.append((nodes, t.wall_s))
            print(
                f"HEAD growth: {nodes} nodes, {size:g} m: wall {t.wall_s:.1f} s, CPU "
                f"{t.cpu_s:.1f} s, {t.arrivals} arrivals, {t.success_rate:.1%} right, step "
                f"p95 {t.step_p95_ms:.1f} ms",
                flush=True,
            )
        if len(points) >= 2:
            print(f"growth exponent (log wall on log nodes): {growth_exponent(points):.2f}")


if __name__ == "__main__":
    main()
