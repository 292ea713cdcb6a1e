"""The sweep table: one :class:`SweepRecord` per run, as a CSV file that is appended crash-safely.

Each run's record is one physical CSV line (no field holds a newline), written with one
``write`` and then flushed and ``fsync``\\ ed, so a process killed at any moment leaves the
finished rows intact and at most one partial last line, which :func:`read_table` ignores
and :class:`TableAppender` cuts off before appending again. Lists and mappings (the open
nodes after each new node, the package versions) are compact JSON strings in one column.

The columns are the fields of :class:`SweepRecord` in order: the run's spec, its results, and
last the timing columns (:data:`TIMING_COLUMNS`), the only ones that differ between two
executions of the same run. :func:`write_canonical` rewrites a table sorted by the spec
(atomically: a temporary file and ``os.replace``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, get_type_hints

from hsslam.errors import SweepError  # re-exported: its home is hsslam.errors
from hsslam.eval.sweep_spec import RunSpec, run_key, sort_key
from hsslam.safeio import open_regular

if TYPE_CHECKING:
    from hsslam.eval.report import RunReport
    from hsslam.slam.injection import InjectionStats
    from hsslam.slam.tracker import HypothesisStats


@dataclass(frozen=True)
class SweepRecord:
    """One row of a sweep table: the run's spec and its summary, flattened.

    Distances in metres; ``success_rate`` is a fraction (0-1); ``status`` is ``complete``,
    ``step_limit``, ``diverged: ...`` or ``error: ...`` (a world or config the run refused; the
    result fields are then NaN / 0).
    """

    key: str
    strategy: str
    overrides: str
    uncertainty: float
    E_d: float
    E_b: float
    seed_index: int
    world_seed: int
    sim_seed: int
    blocks: str = "varied"
    layout: str = "grid"
    #: ``mlda`` or ``robust:KERNEL`` (``association.associator`` and ``robust_kernel``).
    associator: str = "mlda"
    status: str = "complete"
    gvg_nodes: int = 0
    gvg_edges: int = 0
    mapped_nodes: int = 0
    arrivals: int = 0
    correct: int = 0
    false_match: int = 0
    missed_match: int = 0
    ambiguous: int = 0
    success_rate: float = math.nan
    map_correct: bool = False
    #: The map right where the robot observed the world (``summary.json``
    #: ``perception_faults.map_correct_observed``; :mod:`hsslam.eval.metrics`).
    map_correct_observed: bool = False
    first_error: int = -1
    clean_fraction: float = math.nan
    travel_length_m: float = math.nan
    odometric_travel_m: float = math.nan
    max_open_nodes: int = 0
    node_ate_m: float = math.nan
    rejected_closures: int = 0
    far_scan_tests: int = 0
    far_scan_passes: int = 0
    new_place_rejections: int = 0
    calibrations: int = 0
    est_E_d: float = math.nan
    est_E_b: float = math.nan
    open_nodes_after_new: str = "[]"
    versions: str = "{}"
    #: Multi-hypothesis association (``summary.json`` ``hypotheses``): the most alive at
    #: once, forks, commits, hypotheses the bound dropped, and revivals of pruned ones.
    hypotheses_max_alive: int = 0
    hypotheses_forks: int = 0
    hypotheses_commits: int = 0
    hypotheses_bound: int = 0
    hypotheses_revivals: int = 0
    #: Injected false closures (``injection.false_closures``; ``summary.json``
    #: ``injected_false_closures``): forced, detected, undone.
    injected: int = 0
    injected_detected: int = 0
    injected_undone: int = 0
    wall_time_s: float = math.nan
    step_time_median_ms: float = math.nan
    step_time_p95_ms: float = math.nan

    @property
    def sort_key(self) -> tuple:
        """The canonical order (see :func:`hsslam.eval.sweep_spec.sort_key`)."""
        return sort_key(
            self.strategy, self.overrides, self.uncertainty, (self.E_d, self.E_b), self.seed_index
        )

    def open_nodes(self) -> list[int]:
        """Open nodes after each new map node (the column decoded)."""
        return [int(v) for v in json.loads(self.open_nodes_after_new)]


COLUMNS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(SweepRecord))
#: Columns that measure the machine, not the run; excluded when comparing tables.
TIMING_COLUMNS: tuple[str, ...] = ("wall_time_s", "step_time_median_ms", "step_time_p95_ms")
_TYPES = get_type_hints(SweepRecord)


def record_from_report(spec: RunSpec, report: RunReport) -> SweepRecord:
    """Flatten a :func:`hsslam.pipeline.run` report into a record of ``spec`` (a live run:
    it has ground truth)."""
    m, travel = report.metrics, report.travel_length_m
    if m is None or travel is None:
        raise SweepError(f"run {spec.key}: no ground truth ({report.ground_truth_note})")
    s = report.slam_report
    a = m.associations
    steps = report.step_time_ms
    return SweepRecord(
        **_spec_fields(spec),
        status=_one_line(report.status),
        gvg_nodes=report.gvg_nodes,
        gvg_edges=report.gvg_edges,
        mapped_nodes=s.mapped_nodes,
        arrivals=report.arrivals,
        correct=a.correct,
        false_match=a.false_match,
        missed_match=a.missed_match,
        ambiguous=a.ambiguous,
        success_rate=float(m.success_rate),
        map_correct=bool(m.map_correct),
        map_correct_observed=bool(m.map_correct_observed),
        first_error=_int_or(m.first_error, -1),
        clean_fraction=_float(m.clean_fraction),
        travel_length_m=float(travel),
        odometric_travel_m=float(s.odometric_travel_m),
        max_open_nodes=s.max_open_nodes,
        node_ate_m=_float(m.node_ate_m),
        rejected_closures=s.rejected_closures,
        far_scan_tests=s.new_place.far_scan_tests,
        far_scan_passes=s.new_place.far_scan_passes,
        new_place_rejections=s.new_place.rejections,
        calibrations=len(s.calibrations),
        est_E_d=_float(s.odometry.systematic.E_d),
        est_E_b=_float(s.odometry.systematic.E_b),
        open_nodes_after_new=json.dumps([int(v) for v in s.open_after_new]),
        versions=json.dumps(report.versions, sort_keys=True, separators=(",", ":")),
        **_hypothesis_fields(s.hypotheses),
        **_injection_fields(s.injection),
        wall_time_s=_float(report.wall_time_s),
        step_time_median_ms=_float(steps.median),
        step_time_p95_ms=_float(steps.p95),
    )


def _hypothesis_fields(h: HypothesisStats) -> dict[str, int]:
    """The ``hypotheses_*`` columns of a run's :class:`~hsslam.slam.tracker.HypothesisStats`."""
    return {
        "hypotheses_max_alive": int(h.max_alive),
        "hypotheses_forks": int(h.forks),
        "hypotheses_commits": int(h.commits),
        "hypotheses_bound": int(h.pruned.get("bound", 0)),
        "hypotheses_revivals": int(h.revivals),
    }


def _injection_fields(inj: InjectionStats | None) -> dict[str, int]:
    """The ``injected*`` columns (0 without injection)."""
    if inj is None:
        return {"injected": 0, "injected_detected": 0, "injected_undone": 0}
    return {
        "injected": int(inj.injected),
        "injected_detected": int(inj.detected),
        "injected_undone": int(inj.undone),
    }


def _int_or(value: Any, default: int) -> int:
    return default if value is None else int(value)


def record_of_error(spec: RunSpec, error: Exception) -> SweepRecord:
    """The record of a run that refused its input (a deterministic outcome, not retried)."""
    return SweepRecord(**_spec_fields(spec), status=_one_line(f"error: {error}"))


def _spec_fields(spec: RunSpec) -> dict[str, Any]:
    return {
        "key": spec.key,
        "strategy": spec.strategy,
        "overrides": spec.overrides_json,
        "uncertainty": spec.uncertainty,
        "E_d": spec.systematic[0],
        "E_b": spec.systematic[1],
        "seed_index": spec.seed_index,
        "world_seed": spec.world_seed,
        "sim_seed": spec.sim_seed,
        "blocks": spec.blocks,
        "layout": spec.layout,
        "associator": associator_label(spec),
    }


def associator_label(spec: RunSpec) -> str:
    """``mlda`` or ``robust:KERNEL``: the association of ``spec``'s config."""
    a = spec.config().association
    return "mlda" if a.associator == "mlda" else f"robust:{a.robust_kernel}"


def _float(value: Any) -> float:
    return math.nan if value is None else float(value)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _format(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse(name: str, text: str, source: str) -> Any:
    kind = _TYPES[name]
    try:
        if kind is bool:
            if text not in ("true", "false"):
                raise ValueError(text)
            return text == "true"
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
    except ValueError:
        raise SweepError(f"{source}: column '{name}' has a bad value {text!r}") from None
    return text


def format_row(record: SweepRecord) -> str:
    """One CSV line (ending in a newline) of ``record``."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_format(getattr(record, c)) for c in COLUMNS])
    return buf.getvalue()


def _header() -> str:
    return ",".join(COLUMNS) + "\n"


def read_table(path: Path) -> list[SweepRecord]:
    """The complete rows of a sweep table, in file order; a partial last line (a sweep
    killed while writing) is ignored, a malformed complete row raises :class:`SweepError`."""
    text = _read_utf8(Path(path))
    complete = text[: text.rfind("\n") + 1]
    if not complete:
        return []
    lines = complete.split("\n")[:-1]  # "\n" only: str.splitlines also splits at U+2028
    columns = _columns_of(lines[0], path)
    records = []
    for number, row in enumerate(csv.reader(lines[1:]), start=2):
        if len(row) != len(columns):
            raise SweepError(
                f"{path}: line {number} has {len(row)} fields, expected {len(columns)}"
            )
        source = f"{path}: line {number}"
        values = {c: _parse(c, v, source) for c, v in zip(columns, row, strict=True)}
        record = SweepRecord(**values)
        _check_key(record, source)
        records.append(record)
    return records


def _read_utf8(path: Path) -> str:
    """The table's text: a regular file of UTF-8 (a table grows by rows, so no size bound)."""
    with open_regular(path, SweepError, "sweep table") as f:
        data = f.read()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SweepError(
            f"{path}: sweep table is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}); not a table hsslam wrote"
        ) from None


def _check_key(record: SweepRecord, source: str) -> None:
    """Refuse a row whose key is not that of its own grid columns: the sweep would take the
    row for another run's (skip that run, or mix its results in)."""
    want = run_key(
        record.strategy,
        record.overrides,
        record.uncertainty,
        (record.E_d, record.E_b),
        record.seed_index,
    )
    if record.key != want:
        raise SweepError(
            f"{source}: column 'key': {record.key[:60]!r}: is not the key of the row's own "
            f"columns ({want[:60]!r}); the table was edited"
        )


#: Columns added after tables were first written, newest last, one tuple per version that
#: added some; an older table's rows take the fields' defaults (``associator`` ``mlda``, the
#: hypothesis and injection counts 0, ``map_correct_observed`` false: a table written
#: before they were recorded says nothing of them).
_ADDED_COLUMNS: tuple[tuple[str, ...], ...] = (
    ("associator",),
    tuple(c for c in COLUMNS if c.startswith("hypotheses_")),
    ("injected", "injected_detected", "injected_undone"),
    ("map_correct_observed",),
)


def _older_headers() -> dict[str, tuple[str, ...]]:
    """The header of every older table version, with its columns."""
    out = {}
    for k in range(len(_ADDED_COLUMNS)):
        missing = {c for added in _ADDED_COLUMNS[k:] for c in added}
        cols = tuple(c for c in COLUMNS if c not in missing)
        out[",".join(cols)] = cols
    return out


def _columns_of(header: str, path: Path) -> tuple[str, ...]:
    """The columns of a table's header: this version's, or an older one's that lacks only
    added columns (their rows take the defaults)."""
    if header + "\n" == _header():
        return COLUMNS
    older = _older_headers().get(header)
    if older is not None:
        return older
    raise SweepError(
        f"{path}: not a sweep table of this hsslam version (header {header[:60]!r}...)"
    )


def is_current(path: Path) -> bool:
    """Whether the table at ``path`` has this version's header (an older one is rewritten
    in this version's columns before rows are appended: :class:`TableAppender`)."""
    with open_regular(Path(path), SweepError, "sweep table") as f:
        first = f.readline(1 << 16).decode("utf-8", "replace")
    return first == _header()


def unique_by_key(records: Iterable[SweepRecord]) -> list[SweepRecord]:
    """The first record of every key (a row can only repeat if two sweeps shared a table)."""
    seen: dict[str, SweepRecord] = {}
    for r in records:
        seen.setdefault(r.key, r)
    return list(seen.values())


def canonical(records: Iterable[SweepRecord]) -> list[SweepRecord]:
    """Unique records in canonical order."""
    return sorted(unique_by_key(records), key=lambda r: r.sort_key)


def write_canonical(path: Path, records: Iterable[SweepRecord]) -> Path:
    """Atomically (re)write ``path`` with ``records`` unique and in canonical order."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(_header())
        for r in canonical(records):
            f.write(format_row(r))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    return path


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class TableAppender:
    """Appends records to a table, one durable line each (see the module docstring).

    Opening an existing table cuts a partial last line off; a new table gets the header."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if self.path.exists():
            self._cut_partial_line()
            if self.path.stat().st_size and not is_current(self.path):
                # Rows of an older version: rewrite them in this version's columns first, so
                # the rows appended below are read back under the header they were written to.
                write_canonical(self.path, read_table(self.path))
        fresh = not self.path.exists() or self.path.stat().st_size == 0
        self._file = open(self.path, "a", encoding="utf-8", newline="")
        if fresh:
            self._durable(_header())

    def _cut_partial_line(self) -> None:
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            with open(self.path, "r+b") as f:
                f.truncate(end)
                f.flush()
                os.fsync(f.fileno())

    def _durable(self, text: str) -> None:
        self._file.write(text)
        self._file.flush()
        os.fsync(self._file.fileno())

    def append(self, record: SweepRecord) -> None:
        """Write ``record``'s line and make it durable before returning."""
        self._durable(format_row(record))

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TableAppender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def comparable(records: Sequence[SweepRecord]) -> list[tuple]:
    """The records without their timing columns, for comparing two executions."""
    keep = [c for c in COLUMNS if c not in TIMING_COLUMNS]
    return [tuple(_format(getattr(r, c)) for c in keep) for r in records]
