"""Writing a run log: MCAP, JSON messages with a JSON Schema per topic, written as it happens.

Durability: with ``durable=True`` (the default) every record (the header, the start
observation, a traversal with its truth, an event) is pushed to the operating system before
the call returns, so a process killed at any moment (SIGKILL included) leaves a file whose
complete records all read back. Unchunked (``compression="none"``) writes each message as a
top-level MCAP record; with ``"zstd"``/``"lz4"`` each record becomes its own compressed chunk.
``durable=False`` batches 1 MiB chunks instead (smaller, faster, but a crash loses the
unfinished chunk). ``fsync=True`` also survives power loss, at a large cost per record.

A cleanly closed log has MCAP's summary and footer (statistics, indexes) so Foxglove and the
``mcap`` tool open it directly.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from mcap.writer import CompressionType, Writer

from hsslam import __version__
from hsslam.errors import LogError
from hsslam.logs import topics
from hsslam.logs.header import RunHeader, make_header
from hsslam.robot.records import Observation, Traversal

Compression = Literal["none", "zstd", "lz4"]
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
#: The chunk compressions a run log may be written with.
COMPRESSIONS: tuple[str, ...] = ("zstd", "lz4", "none")


def check_compression(compression: str, where: str = "run log") -> str:
    """``compression`` if it is one of :data:`COMPRESSIONS`, else :class:`LogError`
    ``WHERE: VALUE: why`` (a run checks it before it starts)."""
    if compression not in COMPRESSIONS:
        raise LogError(
            f"{where}: {str(compression)[:30]!r}: unknown compression (zstd, lz4 or none)"
        )
    return compression


class RunLogWriter:
    """Record a run to ``path`` as it happens.

    Parameters
    ----------
    path
        The ``.mcap`` file to create (overwritten if it exists).
    header
        A :class:`RunHeader` or a dict of its fields (``world``, ``robot``, ``seed``, ...).
    compression
        ``"none"`` (unchunked), ``"zstd"`` or ``"lz4"`` chunk compression.
    durable
        Flush every record to the OS as it is written (see the module docstring).
    fsync
        Also ``os.fsync`` after every record.
    clock
        Nanosecond clock for MCAP log times (default wall time); kept non-decreasing.

    Examples
    --------
    >>> with RunLogWriter(out / "run.mcap", {"world": ref, "robot": params}) as log:
    ...     log.write_start(sim.observe())
    ...     log.write_traversal(sim.traverse(0))
    """

    def __init__(
        self,
        path: str | Path,
        header: RunHeader | Mapping[str, Any],
        *,
        compression: Compression = "none",
        durable: bool = True,
        fsync: bool = False,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        check_compression(compression, str(path))
        self.path = Path(path)
        self.header = make_header(header)
        self._durable = durable
        self._fsync = fsync
        self._clock = clock
        self._last_time = 0
        self._sequence: dict[int, int] = {}
        self._started = False
        self._last_step = -1
        self._closed = False
        header_bytes = topics.encode_header(self.header)  # fail before creating the file
        self._file = open(self.path, "wb")
        self._chunked = compression != "none"
        self._mcap = Writer(
            self._file,
            use_chunking=self._chunked,
            compression=_COMPRESSION.get(compression, CompressionType.NONE),
            chunk_size=1 << 20,
        )
        self._mcap.start(profile="", library=f"hsslam/{__version__}")
        self._channels = {
            topic: self._register(topic, name, doc)
            for topic, (name, doc) in topics.schemas().items()
        }
        event_name, event_doc = topics.event_schema()
        self._event_schema = self._mcap.register_schema(
            name=event_name, encoding="jsonschema", data=event_doc
        )
        self._add(topics.HEADER, header_bytes)
        self._record_done()

    def _register(self, topic: str, name: str, doc: bytes) -> int:
        schema_id = self._mcap.register_schema(name=name, encoding="jsonschema", data=doc)
        return self._mcap.register_channel(
            topic=topic,
            message_encoding="json",
            schema_id=schema_id,
            metadata={"hsslam_schema_version": str(self.header.schema_version)},
        )

    def _check_open(self) -> None:
        if self._closed:
            raise LogError(f"{self.path}: the run log is closed")

    def _add(self, topic: str, data: bytes) -> None:
        channel = self._channels[topic]
        now = max(self._clock(), self._last_time)
        self._last_time = now
        seq = self._sequence.get(channel, 0)
        self._sequence[channel] = seq + 1
        self._mcap.add_message(channel, log_time=now, data=data, publish_time=now, sequence=seq)

    def _record_done(self) -> None:
        if not self._durable:
            return
        if self._chunked:
            self._mcap.flush()  # closes the chunk: one chunk per record
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def write_start(self, obs: Observation) -> None:
        """Record the observation at the start node (once, before any traversal)."""
        self._check_open()
        if self._started or self._last_step >= 0:
            raise LogError(f"{self.path}: write_start must come once, before the traversals")
        data = topics.encode_observation(obs)
        self._started = True
        self._add(topics.START, data)
        self._record_done()

    def write_traversal(self, trav: Traversal) -> None:
        """Record a traversal and (on its own topic, just before it) its ground truth.

        A traversal whose ``truth`` is ``None`` (a log without ground truth) writes no truth.
        """
        self._check_open()
        if trav.step <= self._last_step:
            raise LogError(f"{self.path}: traversal step {trav.step} after step {self._last_step}")
        body = topics.encode_traversal(trav)
        truth = None if trav.truth is None else topics.encode_truth(trav.step, trav.truth)
        if truth is not None:
            self._add(topics.TRUTH, truth)
        self._add(topics.TRAVERSAL, body)
        self._last_step = trav.step
        self._record_done()

    def write_event(self, name: str, data: dict[str, Any]) -> None:
        """Record a free-form JSON object on ``/hsslam/event/<name>`` (e.g. a SLAM decision,
        a config snapshot); it is stamped with the last traversal step written."""
        self._check_open()
        if not name or not all(c.isalnum() or c in "_-." for c in name):
            raise LogError(f"{self.path}: bad event name {name!r} (letters, digits, _-.)")
        body = topics.encode_event(self._last_step, data)
        topic = topics.EVENT_PREFIX + name
        if topic not in self._channels:
            self._channels[topic] = self._mcap.register_channel(
                topic=topic, message_encoding="json", schema_id=self._event_schema
            )
        self._add(topic, body)
        self._record_done()

    def add_channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
    ) -> None:
        """Declare a channel of another tool's data (e.g. a Foxglove scene) in the same file.

        Its topic may not be under ``/hsslam/`` (those are the run records); the readers of
        :mod:`hsslam.logs.reader` skip it."""
        self._check_open()
        if topic.startswith(topics.PREFIX) or topic in self._channels:
            raise LogError(f"{self.path}: channel {topic!r} is taken or reserved")
        schema_id = self._mcap.register_schema(
            name=schema_name, encoding=schema_encoding, data=schema_data
        )
        self._channels[topic] = self._mcap.register_channel(
            topic=topic, message_encoding=message_encoding, schema_id=schema_id
        )

    def write_messages(self, messages: Sequence[tuple[str, bytes]]) -> None:
        """Write ``(topic, data)`` messages on channels declared by :meth:`add_channel`, as
        one record (one flush, one chunk), stamped with the clock like every record."""
        self._check_open()
        for topic, _ in messages:
            if topic.startswith(topics.PREFIX) or topic not in self._channels:
                raise LogError(f"{self.path}: no channel {topic!r} declared by add_channel")
        for topic, data in messages:
            self._add(topic, data)
        self._record_done()

    def close(self) -> None:
        """Write MCAP's summary and footer and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        finally:
            self._file.close()

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Close cleanly on an exception too: the records written so far stay valid.
        self.close()
