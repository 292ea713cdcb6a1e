"""Run-log write and read rates: flush-per-record (the default) against batched chunks.

Usage: ``python benchmarks/bench_logs.py [--traversals 200] [--steps 400] [--beams 360]``

Side by side, on the same synthetic traversals (400-step (N, 2) float64 encoders and a
360-beam scan by default; truth carries the same-size true wheel distances):

- ``none/record``  unchunked, every record flushed to the OS (the default: crash-safe);
- ``zstd/record``, ``lz4/record``  one compressed chunk per record (crash-safe, smaller);
- ``none/batch``, ``zstd/batch``, ``lz4/batch``  1 MiB chunks flushed at close (the
  baseline: a crash loses the unfinished chunk);
- ``none/fsync``  flush and fsync per record (survives power loss too).

Reading is :func:`hsslam.logs.read_run_log` (full decode to records, with every check); the
JSON encode cost alone is printed as a reference. If ``node`` and ``@mcap/core`` are available
(``MCAP_JS_DIR`` pointing at a directory with ``node_modules/@mcap/core``), each log is also
read by the TypeScript MCAP library that Foxglove uses (``mcap_js_check.mjs``); compressed
logs are only opened there (no decompressor is installed).

``log_rates(traversals, start, header)`` and ``format_rates`` are what ``bench_sim.py``
calls with real traversals (``from bench_logs import log_rates, format_rates``: the script's
directory is on ``sys.path`` when it runs).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hsslam.logs import (
    RunLogWriter,
    read_run_log,
    topics,
)
from hsslam.robot.records import Observation, Scan, Traversal, TraversalTruth

MODES: dict[str, dict[str, Any]] = {
    "none/record": {"compression": "none"},
    "zstd/record": {"compression": "zstd"},
    "lz4/record": {"compression": "lz4"},
    "none/batch": {"compression": "none", "durable": False},
    "zstd/batch": {"compression": "zstd", "durable": False},
    "lz4/batch": {"compression": "lz4", "durable": False},
    "none/fsync": {"compression": "none", "fsync": True},
}
HEADER = {"world": {"kind": "hse", "size_m": 3700.0, "nodes": 240, "seed": 0}, "robot": {}}


def synthetic_traversals(n: int, steps: int, beams: int, seed: int = 0) -> list[Traversal]:
    """Traversals shaped like the simulator's: smooth encoder increments with noise (metres),
    a scan with some no-return (inf) beams."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        ranges = rng.uniform(0.5, 30.0, beams)
        ranges[rng.random(beams) < 0.1] = np.inf
        wheels = 0.05 + rng.normal(0.0, 1e-3, size=(steps, 2))
        arrival = Observation(
            degree=3,
            node_type="meet",
            edge_angles=np.sort(rng.uniform(-np.pi, np.pi, 3)),
            arrival_index=1,
            scan=Scan(ranges, -np.pi, 2 * np.pi / beams, 30.0),
        )
        out.append(
            Traversal(
                step=k,
                slot=int(rng.integers(0, 3)),
                odometry=rng.normal(size=3),
                covariance=np.diag(rng.uniform(0.01, 1.0, 3)),
                encoders=wheels * (1 + rng.normal(0, 1e-3, size=(steps, 2))),
                length=float(wheels.mean() * steps),
                arrival=arrival,
                truth=TraversalTruth(
                    k,
                    k + 1,
                    0,
                    1,
                    rng.normal(size=3),
                    rng.normal(size=3),
                    rng.normal(size=3),
                    wheels,
                ),
            )
        )
    return out


def _write(
    path: Path, header: dict[str, Any], start: Observation, travs: list[Traversal], **kw: Any
) -> float:
    t0 = time.perf_counter()
    with RunLogWriter(path, header, **kw) as log:
        log.write_start(start)
        for t in travs:
            log.write_traversal(t)
    return time.perf_counter() - t0


def _encode(travs: list[Traversal]) -> float:
    t0 = time.perf_counter()
    for t in travs:
        topics.encode_traversal(t)
        topics.encode_truth(t.step, t.truth)
    return time.perf_counter() - t0


def _read(path: Path) -> float:
    t0 = time.perf_counter()
    got = read_run_log(path)
    elapsed = time.perf_counter() - t0
    assert not got.truncated
    return elapsed


def log_rates(
    traversals: list[Traversal],
    start: Observation | None = None,
    header: dict[str, Any] | None = None,
    modes: dict[str, dict[str, Any]] | None = None,
    repeats: int = 3,
) -> dict[str, dict[str, float]]:
    """Write and read ``traversals`` in each mode; best of ``repeats``. ``header`` is the
    run header dict (``world``, ``robot``, ``seed``), a synthetic one by default.

    Returns
    -------
    dict
        mode -> ``{"write_records_s", "write_mb_s", "read_records_s", "read_mb_s",
        "bytes_per_traversal", "file_mb"}`` (MB = 1e6 bytes of log file; a record is one
        traversal with its truth). Plus ``"encode_only"`` -> JSON encoding rate.
    """
    modes = MODES if modes is None else modes
    start = traversals[0].arrival if start is None else start
    header = HEADER if header is None else header
    n = len(traversals)
    out: dict[str, dict[str, float]] = {}
    out["encode_only"] = {"write_records_s": n / min(_encode(traversals) for _ in range(repeats))}
    with tempfile.TemporaryDirectory() as tmp:
        for mode, kw in modes.items():
            path = Path(tmp) / f"{mode.replace('/', '_')}.mcap"
            write = min(_write(path, header, start, traversals, **kw) for _ in range(repeats))
            read = min(_read(path) for _ in range(repeats))
            size = path.stat().st_size
            out[mode] = {
                "write_records_s": n / write,
                "write_mb_s": size / 1e6 / write,
                "read_records_s": n / read,
                "read_mb_s": size / 1e6 / read,
                "bytes_per_traversal": size / n,
                "file_mb": size / 1e6,
            }
            js = _js_check(path, kw.get("compression", "none"), n)
            if js is not None:
                out[mode]["mcap_js_ok"] = float(js)
    return out


def _js_check(path: Path, compression: str, n: int) -> bool | None:
    """Read the log with @mcap/core when available (``None`` if not)."""
    js_dir = os.environ.get("MCAP_JS_DIR")
    node = shutil.which("node")
    if not js_dir or node is None or compression != "none":
        return None
    script = Path(__file__).with_name("mcap_js_check.mjs")
    res = subprocess.run(
        [node, str(script), str(path)],
        capture_output=True,
        text=True,
        env={**os.environ, "MCAP_JS_DIR": js_dir},
        check=False,
    )
    if res.returncode != 0:
        print(f"  @mcap/core failed on {path.name}: {res.stderr.strip()[-300:]}")
        return False
    info = json.loads(res.stdout)
    return bool(
        info["done"]
        and info["counts"].get("/hsslam/traversal") == n
        and info["statistics_messages"] == 2 + 2 * n
    )


def format_rates(rates: dict[str, dict[str, float]]) -> str:
    """The :func:`log_rates` figures as a table (for this script and ``bench_sim.py``)."""
    rates = dict(rates)
    enc = rates.pop("encode_only")["write_records_s"]
    lines = [
        f"JSON encoding alone: {enc:.0f} traversals/s",
        f"{'mode':12s} {'write rec/s':>11s} {'write MB/s':>10s} {'read rec/s':>10s} "
        f"{'read MB/s':>9s} {'kB/trav':>8s} {'file MB':>8s} {'@mcap/core':>10s}",
    ]
    for mode, r in rates.items():
        js = {None: "-", 1.0: "ok", 0.0: "FAILED"}[r.get("mcap_js_ok")]
        lines.append(
            f"{mode:12s} {r['write_records_s']:11.0f} {r['write_mb_s']:10.1f} "
            f"{r['read_records_s']:10.0f} {r['read_mb_s']:9.1f} "
            f"{r['bytes_per_traversal'] / 1e3:8.1f} {r['file_mb']:8.2f} {js:>10s}"
        )
    if "none/batch" in rates and "none/record" in rates:
        base = rates["none/batch"]["write_records_s"]
        per = rates["none/record"]["write_records_s"]
        lines.append(
            f"flush per record: {1e6 / per - 1e6 / base:+.0f} us per traversal unchunked "
            f"({per / base:.2f}x the batched write rate)"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--traversals", type=int, default=200)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--beams", type=int, default=360)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    travs = synthetic_traversals(args.traversals, args.steps, args.beams)
    print(
        f"run log rates: {args.traversals} traversals, {args.steps}-step (N, 2) float64 "
        f"encoders + truth wheels, {args.beams}-beam scans; best of {args.repeats}"
    )
    print(format_rates(log_rates(travs, repeats=args.repeats)))


if __name__ == "__main__":
    main()
