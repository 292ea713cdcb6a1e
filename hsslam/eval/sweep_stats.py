"""Statistics over seeds of a sweep table: one :class:`SweepGroup` per grid point without the
seed (strategy, overrides, uncertainty, systematic error)."""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import astuple, dataclass, fields
from pathlib import Path

import numpy as np

from hsslam.eval.sweep_table import SweepRecord


@dataclass(frozen=True)
class SweepGroup:
    """Statistics over the seeds of one grid point.

    ``success_*`` are fractions (0-1) of correctly matched nodes; ``map_correct`` the fraction
    of seeds whose map equals the GVG; ``clean_mean`` the mean share of the mapping done before
    the first wrong association (:mod:`hsslam.eval.metrics`); ``max_open_*`` over the seeds' maximum open-node
    counts; travel in kilometres; ``incomplete`` counts seeds that stopped at the step limit,
    diverged or refused their input.
    """

    strategy: str
    overrides: str
    uncertainty: float
    E_d: float
    E_b: float
    runs: int
    success_mean: float
    success_min: float
    success_max: float
    map_correct: float
    clean_mean: float
    max_open_median: float
    max_open_max: int
    travel_mean_km: float
    incomplete: int
    wall_time_mean_s: float
    associator: str = "mlda"
    wall_time_median_s: float = float("nan")
    #: The most map hypotheses alive in any of the runs, and the runs that revived pruned ones.
    hypotheses_max_alive: int = 0
    runs_revived: int = 0


def aggregate(records: Iterable[SweepRecord]) -> list[SweepGroup]:
    """One group per (strategy, overrides, u, E_d, E_b), in canonical order."""
    groups: dict[tuple[str, str, float, float, float], list[SweepRecord]] = defaultdict(list)
    for r in records:
        groups[(r.strategy, r.overrides, r.uncertainty, r.E_d, r.E_b)].append(r)
    return [_group(key, rows) for key, rows in sorted(groups.items())]


def _group(key: tuple[str, str, float, float, float], rows: Sequence[SweepRecord]) -> SweepGroup:
    ok = [r for r in rows if not r.status.startswith("error")]
    success = np.array([r.success_rate for r in ok]) if ok else np.array([np.nan])
    max_open = np.array([r.max_open_nodes for r in ok]) if ok else np.array([0])
    strategy, overrides, uncertainty, e_d, e_b = key
    return SweepGroup(
        strategy=strategy,
        overrides=overrides,
        uncertainty=uncertainty,
        E_d=e_d,
        E_b=e_b,
        runs=len(rows),
        success_mean=float(np.mean(success)),
        success_min=float(np.min(success)),
        success_max=float(np.max(success)),
        map_correct=float(np.mean([r.map_correct for r in ok])) if ok else 0.0,
        clean_mean=float(np.mean([r.clean_fraction for r in ok])) if ok else np.nan,
        max_open_median=float(np.median(max_open)),
        max_open_max=int(np.max(max_open)),
        travel_mean_km=float(np.mean([r.travel_length_m for r in ok]) / 1000.0) if ok else np.nan,
        incomplete=sum(r.status != "complete" for r in rows),
        wall_time_mean_s=float(np.mean([r.wall_time_s for r in rows])),
        associator=rows[0].associator,
        wall_time_median_s=float(np.median([r.wall_time_s for r in rows])),
        hypotheses_max_alive=max((r.hypotheses_max_alive for r in ok), default=0),
        runs_revived=sum(r.hypotheses_revivals > 0 for r in ok),
    )


def write_groups(path: Path, groups: Sequence[SweepGroup]) -> Path:
    """Write the groups as CSV (columns: the fields of :class:`SweepGroup`)."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([f.name for f in fields(SweepGroup)])
        for g in groups:
            w.writerow([repr(v) if isinstance(v, float) else v for v in astuple(g)])
    return Path(path)


def format_groups(groups: Sequence[SweepGroup]) -> str:
    """A plain-text table of the groups (percentages, kilometres)."""
    head = (
        f"{'strategy':<14}{'associator':<18}{'u':>6}{'runs':>6}{'success % mean':>16}{'min':>7}"
        f"{'map ok':>8}{'clean %':>9}{'max open med':>14}{'max':>6}{'travel km':>11}{'stopped':>9}"
        f"{'hyp max':>9}{'revived':>9}{'wall med s':>12}"
    )
    lines = [head]
    for g in groups:
        rest = {
            k: v
            for k, v in json.loads(g.overrides).items()
            if k not in ("associator", "robust_kernel")
        }
        name = g.strategy if not rest else f"{g.strategy} {json.dumps(rest, sort_keys=True)}"
        if (g.E_d, g.E_b) != (1.0, 1.0):
            name += f" sys={g.E_d:g},{g.E_b:g}"
        lines.append(
            f"{name:<14}{g.associator:<18}{g.uncertainty:>6g}{g.runs:>6}{100 * g.success_mean:>16.1f}"
            f"{100 * g.success_min:>7.1f}{100 * g.map_correct:>7.0f}%{100 * g.clean_mean:>9.1f}{g.max_open_median:>14g}"
            f"{g.max_open_max:>6}{g.travel_mean_km:>11.1f}{g.incomplete:>9}"
            f"{g.hypotheses_max_alive:>9}{g.runs_revived:>9}{g.wall_time_median_s:>12.0f}"
        )
    return "\n".join(lines)
