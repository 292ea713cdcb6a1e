"""Reading a run log back, record by record, robust to a cut anywhere in the file.

A log cut at any byte (a killed run, a partial copy) reads back every complete record before
the cut; the cut itself is reported, not raised, unless ``strict=True``. A traversal and its
truth are one record: a truth whose traversal was cut off is dropped. Anything else that is
wrong (not MCAP, bad JSON, a field of the wrong type, a schema version newer than this code)
raises :class:`LogError` naming the file, the topic, the byte offset and the field.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from mcap.records import Channel, Message, Schema, Statistics

from hsslam.errors import LogError, LogTruncatedError
from hsslam.logs import topics
from hsslam.logs.header import SCHEMA_VERSION, RunHeader
from hsslam.logs.mcap_scan import ScanEnd, scan
from hsslam.logs.topics import LogEvent
from hsslam.robot.records import Observation, Traversal, TraversalTruth
from hsslam.safeio import open_regular


@dataclass(frozen=True)
class Truncation:
    """The last item :func:`iter_run_log` yields for a cut log (``strict=False``).

    ``offset`` is the byte where the last complete record ends (the file is ``size`` bytes);
    ``records`` the number of complete records read."""

    path: Path
    offset: int
    size: int
    records: int
    message: str


@dataclass(frozen=True)
class RunLog:
    """A run log read back.

    Attributes
    ----------
    path
        The file read.
    header
        The run header (``None`` only if the file was cut before it).
    start
        The observation at the start node (``None`` if cut before it).
    traversals
        Every complete traversal in order, with ``truth`` attached (``None`` if the log has
        no ground truth).
    events
        The free-form event records.
    truncated
        Whether the file was cut (no footer); the records above are those before the cut.
    message
        Human-readable description of the cut (file, byte offset, records read); ``""`` for a
        complete log.
    """

    path: Path
    header: RunHeader | None
    start: Observation | None
    traversals: list[Traversal] = field(default_factory=list)
    events: list[LogEvent] = field(default_factory=list)
    truncated: bool = False
    message: str = ""


RunRecord = RunHeader | Observation | Traversal | LogEvent | Truncation


class _Decoder:
    """Turns MCAP messages into run records, checking the order a writer produces."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.header_seen = False
        self.start_seen = False
        self.last_step: int | None = None
        self.pending_truth: tuple[int, TraversalTruth] | None = None
        self.counts = {"header": 0, "start": 0, "traversals": 0, "events": 0}
        self.messages = 0
        self.good_end = 0  # byte where the last complete run record ends

    def channel(self, ch: Channel, offset: int) -> None:
        known = self.channels.get(ch.id)
        if known is not None and (known.topic, known.schema_id) != (ch.topic, ch.schema_id):
            raise LogError(f"{self.name}: channel {ch.id} redefined at byte {offset}")
        if ch.topic.startswith(topics.PREFIX) and ch.message_encoding != "json":
            raise LogError(
                f"{self.name}: {ch.topic} has message encoding {ch.message_encoding!r}, "
                "expected 'json'"
            )
        self.channels[ch.id] = ch

    def message(self, msg: Message, offset: int) -> RunRecord | None:
        self.messages += 1
        ch = self.channels.get(msg.channel_id)
        if ch is None:
            raise LogError(
                f"{self.name}: message at byte {offset} on undeclared channel {msg.channel_id}"
            )
        topic = ch.topic
        if not topic.startswith(topics.PREFIX):
            return None  # another tool's data in the same file: not ours to judge
        where = f"{self.name}: {topic} message {msg.sequence} at byte {offset}"
        try:
            return self._decode(topic, topics.loads(msg.data, "message"))
        except _Newer:
            raise
        except LogError as exc:
            raise LogError(f"{where}: {exc}") from None
        except RecursionError:
            # json and the record decoder recurse per level: 100 000 nested lists end here.
            raise LogError(f"{where}: JSON nested too deep to be a run record") from None

    def _decode(self, topic: str, value: Any) -> RunRecord | None:
        if topic == topics.HEADER:
            return self._header(value)
        if not self.header_seen:
            raise LogError(f"{topic} before the header")
        if topic == topics.START:
            if self.start_seen:
                raise LogError("a second start observation")
            self.start_seen = True
            self.counts["start"] += 1
            return topics.decode_observation(value, "start")
        if topic == topics.TRUTH:
            if self.pending_truth is not None:
                raise LogError(f"two truths in a row (step {self.pending_truth[0]})")
            self.pending_truth = topics.decode_truth(value, "truth")
            return None
        if topic == topics.TRAVERSAL:
            return self._traversal(value)
        if topic.startswith(topics.EVENT_PREFIX):
            self.counts["events"] += 1
            return topics.decode_event(topic.removeprefix(topics.EVENT_PREFIX), value, "event")
        return None  # a topic of a newer writer of the same schema version

    def _header(self, value: Any) -> RunHeader:
        if self.header_seen:
            raise LogError("a second header")
        version = value.get("schema_version") if isinstance(value, dict) else None
        if type(version) is not int or version < 1:
            raise LogError(f"header.schema_version: expected a positive integer, got {version!r}")
        if version > SCHEMA_VERSION:
            # Raised without the topic/offset prefix noise: this is the message users see.
            raise _Newer(
                f"schema version {version} is newer than this hsslam supports ({SCHEMA_VERSION})"
            )
        self.header_seen = True
        self.counts["header"] += 1
        return topics.decode_header(value, "header")

    def _traversal(self, value: Any) -> Traversal:
        truth = None
        if self.pending_truth is not None:
            step, truth = self.pending_truth
            self.pending_truth = None
            if not isinstance(value, dict) or value.get("step") != step:
                raise LogError(f"truth of step {step} precedes another traversal")
        trav = topics.decode_traversal(value, truth, "traversal")
        if self.last_step is not None and trav.step <= self.last_step:
            raise LogError(f"traversal step {trav.step} after step {self.last_step}")
        self.last_step = trav.step
        self.counts["traversals"] += 1
        return trav

    def records_read(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        c = self.counts
        return (
            f"{c['header']} header, {c['start']} start, {c['traversals']} traversals, "
            f"{c['events']} events"
        )


class _Newer(LogError):
    pass


def iter_run_log(path: str | Path | BinaryIO, *, strict: bool = False) -> Iterator[RunRecord]:
    """Yield the records of a run log one at a time, in the order written.

    Yields :class:`RunHeader` first, then the start :class:`Observation`, then
    :class:`Traversal` (truth attached) and :class:`LogEvent` records; for a cut file a
    final :class:`Truncation`.

    Parameters
    ----------
    path
        The ``.mcap`` run log, or a seekable binary file holding one (its ``name``, if any,
        is used in messages; it is not closed).
    strict
        Raise :class:`LogTruncatedError` at a cut instead of yielding a :class:`Truncation`.

    Raises
    ------
    LogError
        For a file that is not a run log, is corrupt, or has a newer schema version.
    """
    if hasattr(path, "read"):
        f, name, own = path, str(getattr(path, "name", "<stream>")), False
    else:
        name, own = str(path), True
        f = open_regular(path, LogError, "run log")  # a FIFO would block for ever
    dec = _Decoder(name)
    path = Path(name)
    try:
        for item in scan(f, name):
            if isinstance(item, ScanEnd):
                yield from _finish(dec, item, path, strict)
                return
            rec = item.record
            if isinstance(rec, Schema):
                dec.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                dec.channel(rec, item.offset)
            elif isinstance(rec, Message):
                try:
                    out = dec.message(rec, item.offset)
                except _Newer as exc:
                    raise LogError(f"{name}: {exc}") from None
                if out is not None:
                    dec.good_end = item.end
                    yield out
            elif isinstance(rec, Statistics) and rec.message_count != dec.messages:
                raise LogError(
                    f"{name}: the summary counts {rec.message_count} messages, "
                    f"the file holds {dec.messages}"
                )
    finally:
        if own:
            f.close()


def _finish(dec: _Decoder, end: ScanEnd, path: Path, strict: bool) -> Iterator[Truncation]:
    if end.clean:
        if not dec.header_seen:
            raise LogError(f"{path}: not a run log (no {topics.HEADER} message)")
        if dec.pending_truth is not None:
            raise LogError(f"{path}: truth of step {dec.pending_truth[0]} has no traversal")
        return
    dropped = "" if dec.pending_truth is None else " (and the truth of the cut traversal)"
    message = (
        f"{path}: truncated at byte {end.size} ({end.detail} from byte {end.offset}); read "
        f"{dec.summary()}{dropped}, complete up to byte {dec.good_end}"
    )
    if strict:
        raise LogTruncatedError(message)
    yield Truncation(path, dec.good_end, end.size, dec.records_read(), message)


def read_run_log(path: str | Path | BinaryIO, *, strict: bool = False) -> RunLog:
    """Read a whole run log (see :func:`iter_run_log` for the rules).

    Returns
    -------
    RunLog
        With ``truncated=True`` and a ``message`` naming the file, the byte offset and the
        records read if the file was cut (``strict=False``).
    """
    header: RunHeader | None = None
    start: Observation | None = None
    traversals: list[Traversal] = []
    events: list[LogEvent] = []
    cut: Truncation | None = None
    for rec in iter_run_log(path, strict=strict):
        if isinstance(rec, RunHeader):
            header = rec
        elif isinstance(rec, Observation):
            start = rec
        elif isinstance(rec, Traversal):
            traversals.append(rec)
        elif isinstance(rec, LogEvent):
            events.append(rec)
        else:
            cut = rec
    return RunLog(
        path=Path(str(getattr(path, "name", path))),
        header=header,
        start=start,
        traversals=traversals,
        events=events,
        truncated=cut is not None,
        message="" if cut is None else cut.message,
    )
