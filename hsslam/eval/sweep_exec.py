"""Executors of a sweep: each maps a run function over specs and yields the results as the runs
finish (completion order; the table is put in canonical order afterwards).

- ``serial``: in this process, one run after the other.
- ``processes``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes
  started with ``spawn`` (a forked child would inherit the parent's threads, e.g. the progress
  bar's monitor, and their locks); needs nothing beyond the standard library.
- ``dask``: :mod:`dask.distributed`, either an existing cluster (``scheduler``, an address such as
  ``tcp://HOST:PORT``; hsslam must be installed on its workers and map files readable there) or a
  :class:`~distributed.LocalCluster` of ``workers`` single-threaded worker processes on
  127.0.0.1, secured by TLS with temporary credentials (``Security.temporary()``: no other
  client can submit work to it). Dask moves pickles, so a ``scheduler`` must be a cluster you
  trust: whoever controls it runs code in this process. Dask is the ``distributed`` extra and
  is imported only here, only when asked for.
"""

from __future__ import annotations

import logging
import multiprocessing
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Literal, TypeVar

from hsslam.eval.sweep_table import SweepError

Executor = Literal["serial", "processes", "dask"]
EXECUTORS: tuple[str, ...] = ("serial", "processes", "dask")

T = TypeVar("T")
R = TypeVar("R")


def execute(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    executor: Executor = "serial",
    workers: int = 1,
    scheduler: str | None = None,
    connect_timeout_s: float = 10.0,
) -> Generator[R, None, None]:
    """Yield ``fn(item)`` for every item, in completion order.

    ``fn`` must be a top-level function and the items picklable for ``processes`` and
    ``dask``. Closing the generator early (an error in the consumer, Ctrl-C) cancels the runs
    not yet started and shuts the workers down."""
    check_executor(executor, workers, scheduler)
    if not items:
        return _serial(fn, ())
    if executor == "serial":
        return _serial(fn, items)
    if executor == "processes":
        return _processes(fn, items, workers)
    return _dask(fn, items, workers, scheduler, connect_timeout_s)


def check_executor(executor: str, workers: int, scheduler: str | None) -> None:
    """Raise :class:`SweepError` for an unknown executor, workers < 1 or a malformed
    scheduler address (before anything is written or started)."""
    if executor not in EXECUTORS:
        raise SweepError(f"unknown executor {executor!r} (known: {', '.join(EXECUTORS)})")
    if workers < 1:
        raise SweepError(f"workers must be >= 1, got {workers}")
    if scheduler is not None and executor != "dask":
        raise SweepError(f"a scheduler address is for the dask executor, not {executor!r}")
    if scheduler is not None:
        _check_address(scheduler)


def _serial(fn: Callable[[T], R], items: Sequence[T]) -> Generator[R, None, None]:
    for item in items:
        yield fn(item)


def _processes(fn: Callable[[T], R], items: Sequence[T], workers: int) -> Generator[R, None, None]:
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
    try:
        futures = [pool.submit(fn, item) for item in items]
        for future in as_completed(futures):
            yield future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise SweepError(
            "the dask executor needs dask.distributed: pip install 'hsslam[distributed]'"
        ) from None
    return distributed


def _dask(
    fn: Callable[[T], R],
    items: Sequence[T],
    workers: int,
    scheduler: str | None,
    connect_timeout_s: float,
) -> Generator[R, None, None]:
    distributed = _import_distributed()
    cluster = None
    if scheduler is None:
        # Dask moves pickles: a cluster open to any local user runs their code as ours. TLS
        # with temporary credentials (a CA and certificate made for this cluster, held in
        # memory by this process and its workers) refuses every client but ours.
        cluster = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.ERROR,
            security=_temporary_security(distributed),
        )
        client = distributed.Client(cluster)
    else:
        client = connect(scheduler, connect_timeout_s)
    try:
        # pure=False: every run is a task of its own even if two specs were equal.
        futures = client.map(fn, list(items), pure=False)
        for future in distributed.as_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _temporary_security(distributed: Any) -> Any:
    """``distributed``'s TLS security with temporary credentials (needs ``cryptography``)."""
    try:
        return distributed.security.Security.temporary()
    except ImportError:
        raise SweepError(
            "the dask executor's local cluster uses TLS and needs the cryptography package: "
            "pip install 'hsslam[distributed]'"
        ) from None


def _check_address(address: str) -> None:
    if "://" not in address:
        raise SweepError(
            f"option '--scheduler': expected an address like tcp://HOST:PORT, got {address!r}"
        )


def connect(address: str, timeout_s: float) -> Any:
    """A :class:`distributed.Client` of the scheduler at ``address``; an address that does not
    answer within ``timeout_s`` seconds raises :class:`SweepError`."""
    distributed = _import_distributed()
    _check_address(address)
    try:
        return distributed.Client(address, timeout=timeout_s)
    except (OSError, TimeoutError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SweepError(
            f"option '--scheduler': no Dask scheduler answered at {address} within "
            f"{timeout_s:g} s ({first})"
        ) from None
    except ValueError as exc:
        raise SweepError(f"option '--scheduler': bad address {address!r} ({exc})") from None
