"""Figures of a Monte Carlo sweep table (:mod:`hsslam.eval.sweep`), after the paper's Figs. 10
and 11, each written as PNG and SVG.

- :func:`plot_success`: percentage of correctly matched nodes against odometry uncertainty, one
  line per strategy (median over seeds, band from the minimum to the maximum);
- :func:`plot_open_nodes`: open nodes against mapped nodes at one uncertainty, one line per
  strategy (median over the seeds that mapped that many nodes, band min to max);
- :func:`plot_travel`: distance driven per strategy and uncertainty (box plots over seeds);
- :func:`plot_sweep`: all three into a directory.

Rows whose run refused its input (status ``error: ...``) are left out.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from hsslam.eval.sweep_table import SweepRecord, read_table
from hsslam.plot.base import new_figure

_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")

Records = Sequence[SweepRecord] | str | Path


def _records(records: Records) -> list[SweepRecord]:
    rows = read_table(Path(records)) if isinstance(records, str | Path) else list(records)
    return [r for r in rows if not r.status.startswith("error")]


def _label(r: SweepRecord) -> str:
    return r.strategy if r.overrides == "{}" else f"{r.strategy} {r.overrides}"


def _by_label(rows: Sequence[SweepRecord]) -> dict[str, list[SweepRecord]]:
    groups: dict[str, list[SweepRecord]] = defaultdict(list)
    for r in rows:
        groups[_label(r)].append(r)
    return dict(sorted(groups.items()))


def _save(fig: Figure, path: str | Path, dpi: int) -> list[Path]:
    stem = Path(path).with_suffix("")
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for suffix in (".png", ".svg"):
        target = stem.with_suffix(suffix)
        fig.savefig(target, dpi=dpi, bbox_inches="tight")
        out.append(target)
    return out


def _seeds_note(rows: Sequence[SweepRecord]) -> str:
    n = len({r.seed_index for r in rows})
    return f"{n} seed{'s' if n != 1 else ''}"


def plot_success(records: Records, path: str | Path, *, dpi: int = 150) -> list[Path]:
    """Fig. 10: the percentage of correctly matched nodes (``success_rate`` x 100) against the
    odometry uncertainty u (percent), one line per strategy: the median over seeds, a band
    from the worst to the best seed, the mean as open markers, and dashed the share of seeds
    whose whole map is right (``map_correct``). Returns the PNG and SVG."""
    rows = _records(records)
    fig = new_figure(6.4, 4.4)
    ax = fig.add_subplot()
    for colour, (label, group) in zip(_COLOURS * 4, _by_label(rows).items(), strict=False):
        per_u: dict[float, list[float]] = defaultdict(list)
        maps: dict[float, list[bool]] = defaultdict(list)
        for r in group:
            per_u[r.uncertainty].append(100.0 * r.success_rate)
            maps[r.uncertainty].append(bool(r.map_correct))
        us = sorted(per_u)
        x = 100.0 * np.array(us)
        values = [np.array(per_u[u]) for u in us]
        median = [float(np.median(v)) for v in values]
        ax.fill_between(
            x, [v.min() for v in values], [v.max() for v in values], color=colour, alpha=0.15
        )
        ax.plot(x, median, "-o", color=colour, ms=4, label=f"{label} (median, min-max band)")
        ax.plot(x, [v.mean() for v in values], "o", mfc="none", color=colour, ms=7, lw=0)
        ax.plot(
            x,
            [100.0 * float(np.mean(maps[u])) for u in us],
            "--",
            color=colour,
            lw=1,
            label=f"{label}: seeds with the map right",
        )
    ax.set_xlabel("odometry uncertainty u (%)")
    ax.set_ylabel("correctly matched nodes / seeds with the map right (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"Data association success ({_seeds_note(rows)}; open circles: mean)", fontsize=10)
    return _save(fig, path, dpi)


def nearest_uncertainty(rows: Sequence[SweepRecord], target: float = 0.2) -> float:
    """The uncertainty of the table closest to ``target`` (the paper's 20 %)."""
    us = sorted({r.uncertainty for r in rows})
    if not us:
        raise ValueError("the sweep table has no rows to plot")
    return min(us, key=lambda u: (abs(u - target), u))


def plot_open_nodes(
    records: Records, path: str | Path, *, uncertainty: float | None = None, dpi: int = 150
) -> list[Path]:
    """Fig. 11: open nodes against mapped nodes at one uncertainty (default: the one nearest
    0.2), one line per strategy, from the ``open_nodes_after_new`` column (the count after each
    new map node; the start node makes the first new node the second mapped one). The line is
    the median over the seeds, drawn while at least half of them mapped that many nodes, the
    band min to max; runs that go on past that (maps broken by missed matches, which grow past
    the world) are thin lines of their own."""
    rows = _records(records)
    u = nearest_uncertainty(rows) if uncertainty is None else uncertainty
    rows = [r for r in rows if r.uncertainty == u]
    fig = new_figure(6.4, 4.4)
    ax = fig.add_subplot()
    for colour, (label, group) in zip(_COLOURS * 4, _by_label(rows).items(), strict=False):
        series = [r.open_nodes() for r in group]
        longest = max((len(s) for s in series), default=0)
        if longest == 0:
            continue
        x = np.arange(longest) + 2
        stacked = np.full((len(series), longest), np.nan)
        for i, s in enumerate(series):
            stacked[i, : len(s)] = s
        ax.fill_between(
            x, np.nanmin(stacked, axis=0), np.nanmax(stacked, axis=0), color=colour, alpha=0.15
        )
        reached = np.sum(~np.isnan(stacked), axis=0)
        half = reached * 2 >= len(series)
        ax.plot(
            x[half],
            np.nanmedian(stacked[:, half], axis=0),
            color=colour,
            lw=1.5,
            label=f"{label} (median)",
        )
        for s in series:
            if len(s) > int(np.count_nonzero(half)):
                ax.plot(np.arange(len(s)) + 2, s, color=colour, lw=0.6, alpha=0.6)
    ax.set_xlabel("mapped nodes")
    ax.set_ylabel("open nodes")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(
        f"Open nodes while mapping, u = {100 * u:g} % ({_seeds_note(rows)}; band: min-max)",
        fontsize=10,
    )
    return _save(fig, path, dpi)


def plot_travel(records: Records, path: str | Path, *, dpi: int = 150) -> list[Path]:
    """Distance driven (kilometres, from ground truth) per strategy at every uncertainty: a box
    plot over the seeds whose run closed the map (``status`` complete; a run stopped as
    diverged drove an arbitrary distance), box: quartiles, whiskers: 1.5 IQR, points beyond."""
    everything = _records(records)
    rows = [r for r in everything if r.status == "complete"]
    groups = _by_label(rows)
    us = sorted({r.uncertainty for r in rows})
    fig = new_figure(max(6.4, 0.9 * len(us) * max(len(groups), 1)), 4.4)
    ax = fig.add_subplot()
    width = 0.8 / max(len(groups), 1)
    for k, (colour, (label, group)) in enumerate(zip(_COLOURS * 4, groups.items(), strict=False)):
        data = [[r.travel_length_m / 1000.0 for r in group if r.uncertainty == u] for u in us]
        positions = np.arange(len(us)) + (k - (len(groups) - 1) / 2) * width
        keep = [i for i, d in enumerate(data) if d]
        box = ax.boxplot(
            [data[i] for i in keep],
            positions=positions[keep],
            widths=0.9 * width,
            patch_artist=True,
            manage_ticks=False,
            flierprops={"markersize": 3, "markeredgecolor": colour},
            medianprops={"color": "black"},
        )
        for patch in box["boxes"]:
            patch.set_facecolor(colour)
            patch.set_alpha(0.5)
        ax.plot([], [], "s", color=colour, alpha=0.5, label=label)
    ax.set_xticks(np.arange(len(us)), [f"{100 * u:g}" for u in us])
    ax.set_xlabel("odometry uncertainty u (%)")
    ax.set_ylabel("travel length (km)")
    ax.grid(alpha=0.3, axis="y")
    if groups:
        ax.legend(loc="best", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no run closed the map", transform=ax.transAxes, ha="center")
    dropped = len(everything) - len(rows)
    note = f"; {dropped} stopped run{'s' if dropped != 1 else ''} left out" if dropped else ""
    ax.set_title(f"Distance driven to close the map ({_seeds_note(everything)}{note})", fontsize=10)
    return _save(fig, path, dpi)


def plot_sweep(
    records: Records, out: str | Path, *, uncertainty: float | None = None, dpi: int = 150
) -> list[Path]:
    """Write ``success``, ``open_nodes`` and ``travel`` figures (PNG and SVG) into ``out``."""
    out = Path(out)
    rows = _records(records)
    if not rows:
        return []
    return [
        *plot_success(rows, out / "success", dpi=dpi),
        *plot_open_nodes(rows, out / "open_nodes", uncertainty=uncertainty, dpi=dpi),
        *plot_travel(rows, out / "travel", dpi=dpi),
    ]
