"""Monte Carlo sweeps: :func:`run_sweep` runs a :class:`SweepSpec`'s grid on an executor and
keeps the results in a table that survives being killed.

A sweep directory holds:

- ``sweep.csv``: one row per finished run (:class:`SweepRecord`), appended durably as each run
  finishes and rewritten in canonical order (sorted by the run's spec) when the sweep ends;
- ``sweep.json``: the world, base config, root seed, grid and package versions;
- ``config.yaml``: the base config.

Started again on the same directory, a sweep skips every run whose row is already in the table
(a row is written only once its run has finished, so nothing is lost and nothing runs twice);
rows of runs outside the new grid stay in the table. A directory is tied to one world, base
config, root seed and set of perception faults: a different one is refused rather than mixed
in (a ``sweep.json`` written before faults existed ran none). One sweep at a time may write a
directory (an advisory lock, released by the system when the process dies).

Tables of the same sweep are byte-identical whatever the executor, the number of workers or the
interruptions, except for the timing columns (:data:`TIMING_COLUMNS`, the last three), which
measure the machine.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from collections.abc import Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hsslam.config import SLAMConfig
from hsslam.errors import HSSLAMError
from hsslam.eval.sweep_exec import Executor, check_executor, execute
from hsslam.eval.sweep_spec import RunSpec, SweepSpec
from hsslam.eval.sweep_table import (
    TIMING_COLUMNS,
    SweepError,
    SweepRecord,
    TableAppender,
    canonical,
    read_table,
    record_from_report,
    record_of_error,
    write_canonical,
)
from hsslam.robot.faults import PerceptionFaults
from hsslam.safeio import read_text

TABLE_NAME = "sweep.csv"
META_NAME = "sweep.json"
#: Fields of ``sweep.json`` that must match for a sweep to continue in a directory.
_IDENTITY = ("world", "config", "root_seed", "faults")
_LABELS = {"root_seed": "root seed", "faults": "set of perception faults"}


def run_one(spec: RunSpec) -> SweepRecord:
    """Run one spec (no files written) and flatten its report; a world or config that the
    run refuses (an :class:`HSSLAMError`) becomes a record with status ``error: ...``, since the
    same spec would fail the same way again."""
    from hsslam.pipeline import WorldSpec, run

    world = WorldSpec(
        map=None if spec.map is None else Path(spec.map),
        size_m=spec.size_m,
        nodes=spec.nodes,
        seed=spec.world_seed,
        resolution=spec.resolution,
        blocks=spec.blocks,
        layout=spec.layout,
    )
    try:
        result = run(
            world,
            uncertainty=spec.uncertainty,
            seed=spec.sim_seed,
            systematic=spec.systematic,
            config=spec.config(),
            out=None,
            progress=False,
            faults=spec.faults,
        )
    except HSSLAMError as exc:
        return record_of_error(spec, exc)
    return record_from_report(spec, result)


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    table
        The canonical table file.
    records
        The grid's records in canonical order.
    ran, reused
        Runs executed now, and runs whose rows were already in the table.
    wall_time_s
        Wall time of this call (seconds).
    """

    table: Path
    records: tuple[SweepRecord, ...]
    ran: int
    reused: int
    wall_time_s: float


def run_sweep(
    spec: SweepSpec,
    out: Path,
    *,
    executor: Executor = "serial",
    workers: int = 1,
    scheduler: str | None = None,
    connect_timeout_s: float = 10.0,
    progress: bool = True,
) -> SweepResult:
    """Run every run of ``spec`` not yet in ``out``'s table and return the grid's records.

    Parameters
    ----------
    spec
        The grid.
    out
        The sweep directory (created if missing; see the module docstring).
    executor
        ``serial``, ``processes`` or ``dask`` (see :mod:`hsslam.eval.sweep_exec`).
    workers
        Worker processes of ``processes``, or of the Dask ``LocalCluster`` when no
        ``scheduler`` is given.
    scheduler
        Address of an existing Dask scheduler (``tcp://HOST:PORT``); implies ``dask``.
    connect_timeout_s
        Seconds to wait for ``scheduler`` before giving up with :class:`SweepError`.
    progress
        Show a progress bar (runs done / total and the time left) on stderr.
    """
    began = time.perf_counter()
    if scheduler is not None:
        executor = "dask"
    check_executor(executor, workers, scheduler)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / TABLE_NAME
    runs = spec.runs()
    with _locked(out):
        meta = _check_meta(out, spec)
        # Read (and so check) the table before anything in the directory is written: a
        # sweep refused for its table leaves the directory as it was.
        existing = read_table(table) if table.exists() else []
        _write_meta(out, spec, meta)
        done = {r.key for r in existing}
        todo = [r for r in runs if r.key not in done]
        new: list[SweepRecord] = []
        stream = execute(
            run_one,
            todo,
            executor=executor,
            workers=workers,
            scheduler=scheduler,
            connect_timeout_s=connect_timeout_s,
        )
        bar_context = _bar(len(runs), len(runs) - len(todo), progress)
        with TableAppender(table) as appender, closing(stream), bar_context as bar:
            for record in stream:
                appender.append(record)
                new.append(record)
                bar.update(1)
        rows = canonical([*existing, *new])
        write_canonical(table, rows)
    keys = {r.key for r in runs}
    return SweepResult(
        table=table,
        records=tuple(r for r in rows if r.key in keys),
        ran=len(new),
        reused=len(runs) - len(todo),
        wall_time_s=time.perf_counter() - began,
    )


def _bar(total: int, initial: int, enabled: bool):
    from hsslam.progress import progress_bar

    return progress_bar(total, enabled, "sweep", "run", initial=initial, leave=True)


@contextmanager
def _locked(out: Path) -> Iterator[None]:
    with open(out / ".sweep.lock", "w") as lock:
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"{out}: another sweep is writing this directory") from None
        yield


def sweep_meta(spec: SweepSpec) -> dict[str, Any]:
    """The contents of ``sweep.json`` for ``spec``."""
    from hsslam.pipeline import _versions

    return {
        "world": spec.world(),
        "config": spec.config.model_dump(mode="json"),
        "root_seed": spec.root_seed,
        "faults": spec.faults.to_dict(),
        "grid": {
            "strategies": list(spec.strategies),
            "uncertainties": list(spec.uncertainties),
            "systematics": [list(s) for s in spec.systematics],
            "seeds": spec.seeds,
            "overrides": [dict(o) for o in spec.overrides],
        },
        "timing_columns": list(TIMING_COLUMNS),
        "versions": _versions(),
    }


def _check_meta(out: Path, spec: SweepSpec) -> dict[str, Any]:
    """Refuse a directory of another sweep (writing nothing); return ``sweep.json``'s new
    contents."""
    path = out / META_NAME
    meta = json.loads(json.dumps(sweep_meta(spec)))
    if path.exists():
        try:
            old = json.loads(read_text(path, SweepError, "sweep.json"))
        except (json.JSONDecodeError, RecursionError) as exc:
            why = "nested too deep" if isinstance(exc, RecursionError) else str(exc)[:80]
            raise SweepError(f"{path}: unreadable ({why})") from None
        if not isinstance(old, dict):
            raise SweepError(f"{path}: not a sweep.json (a {type(old).__name__}, not an object)")
        if isinstance(old.get("world"), dict) and "size_m" in old["world"]:
            # sweeps written before the generator had kinds ran the varied grid
            old["world"] = {"blocks": "varied", "layout": "grid", **old["world"]}
        # Sweeps written before the faults ran none; their config lacks later sections.
        old.setdefault("faults", PerceptionFaults().to_dict())
        old["config"] = _current_config(old.get("config"))
        for name in _IDENTITY:
            if old.get(name) != meta[name]:
                raise SweepError(
                    f"{path}: this directory holds a sweep of another {_LABELS.get(name, name)} "
                    f"({_shown(name, old.get(name))} here, {_shown(name, meta[name])} asked); "
                    "use another --out"
                )
    return meta


def _current_config(config: Any) -> Any:
    """An older ``sweep.json``'s config as this version writes it (sections added since at
    their defaults), or as it was when it does not load."""
    if not isinstance(config, dict):
        return config
    try:
        return SLAMConfig.from_dict(config).model_dump(mode="json")
    except HSSLAMError:
        return config


def _write_meta(out: Path, spec: SweepSpec, meta: dict[str, Any]) -> None:
    """(Re)write ``sweep.json`` and ``config.yaml``."""
    path = out / META_NAME
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(meta, indent=2) + "\n")
    os.replace(tmp, path)
    spec.config.to_yaml(out / "config.yaml")


def _shown(name: str, value: Any) -> str:
    """An identity field in an error: the faults by their rates that are on, others short."""
    if name == "faults" and isinstance(value, dict):
        on = [f"{k} {v}" for k, v in value.items() if v]
        return _short(", ".join(on) or "none")
    return _short(value)


def _short(value: Any) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 80 else text[:77] + "..."


__all__ = ["SweepResult", "run_one", "run_sweep", "sweep_meta"]
