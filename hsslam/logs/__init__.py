"""Run logs: record a run as it happens and read it back (MCAP, JSON messages, JSON Schemas).

Topics: ``/hsslam/header`` (:class:`RunHeader`), ``/hsslam/start`` (the start observation),
``/hsslam/truth`` and ``/hsslam/traversal`` (each traversal, its ground truth on its own
topic), ``/hsslam/event/<name>`` (free-form records). See :mod:`hsslam.logs.topics` for the
layout, :mod:`hsslam.logs.codec` for the JSON conventions (inf/NaN, arrays) and
:mod:`hsslam.logs.writer` for the durability guarantee.
"""

from hsslam.logs.header import (
    SCHEMA_VERSION,
    RunHeader,
    check_map_reference,
    file_sha256,
    map_reference,
)
from hsslam.logs.reader import RunLog, Truncation, iter_run_log, read_run_log
from hsslam.logs.topics import LogEvent
from hsslam.logs.writer import RunLogWriter

__all__ = [
    "SCHEMA_VERSION",
    "LogEvent",
    "RunHeader",
    "RunLog",
    "RunLogWriter",
    "Truncation",
    "check_map_reference",
    "file_sha256",
    "iter_run_log",
    "map_reference",
    "read_run_log",
]
