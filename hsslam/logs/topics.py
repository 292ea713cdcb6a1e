"""The topics of a run log, their JSON Schemas and their message (de)coding.

==================== ========================= ==============================================
topic                schema name               message
==================== ========================= ==============================================
``/hsslam/header``   ``hsslam.RunHeader``      one, first: :class:`RunHeader`
``/hsslam/start``    ``hsslam.Observation``    one: the observation at the start node
``/hsslam/truth``    ``hsslam.TruthRecord``    per traversal, just *before* it: ``{step, truth}``
``/hsslam/traversal`` ``hsslam.Traversal``     per traversal: the :class:`Traversal` less truth
``/hsslam/event/*``  ``hsslam.Event``          free-form ``{after_step, data}`` records
==================== ========================= ==============================================

Truth precedes its traversal so that a traversal in the file implies its truth is there too:
a cut between the two loses the whole traversal, never half of it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from hsslam.errors import LogError
from hsslam.logs.codec import decode_fields, encode_fields, free_to_json, json_schema
from hsslam.logs.header import RunHeader
from hsslam.robot.records import Observation, Traversal, TraversalTruth

PREFIX = "/hsslam/"
HEADER = PREFIX + "header"
START = PREFIX + "start"
TRUTH = PREFIX + "truth"
TRAVERSAL = PREFIX + "traversal"
EVENT_PREFIX = PREFIX + "event/"

_NO_TRUTH = frozenset({"truth"})
_SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"


@dataclass(frozen=True)
class LogEvent:
    """A free-form record on ``/hsslam/event/<name>``, written after ``after_step``
    traversals (``-1``: before the first)."""

    name: str
    after_step: int
    data: dict[str, Any]


def _document(schema: dict[str, Any], title: str) -> bytes:
    doc = {"$schema": _SCHEMA_URI, **schema, "title": title}
    return json.dumps(doc, sort_keys=True).encode()


def schemas() -> dict[str, tuple[str, bytes]]:
    """Topic -> (schema name, JSON Schema document bytes), for every fixed topic; event
    topics all use :func:`event_schema`."""
    truth = {
        "type": "object",
        "properties": {"step": {"type": "integer"}, "truth": json_schema(TraversalTruth)},
        "required": ["step", "truth"],
    }
    return {
        HEADER: ("hsslam.RunHeader", _document(json_schema(RunHeader), "RunHeader")),
        START: ("hsslam.Observation", _document(json_schema(Observation), "Observation")),
        TRUTH: ("hsslam.TruthRecord", _document(truth, "TruthRecord")),
        TRAVERSAL: (
            "hsslam.Traversal",
            _document(json_schema(Traversal, exclude=_NO_TRUTH), "Traversal"),
        ),
    }


def event_schema() -> tuple[str, bytes]:
    """Schema name and document of the event topics."""
    schema = {
        "type": "object",
        "properties": {"after_step": {"type": "integer"}, "data": {"type": "object"}},
        "required": ["after_step", "data"],
    }
    return "hsslam.Event", _document(schema, "Event")


def _dumps(obj: Any) -> bytes:
    # allow_nan=False: a stray inf must fail here, not produce JSON that Foxglove rejects.
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()


def encode_header(header: RunHeader) -> bytes:
    return _dumps(encode_fields(header, RunHeader, "header"))


def encode_observation(obs: Observation) -> bytes:
    return _dumps(encode_fields(obs, Observation, "start"))


def encode_traversal(trav: Traversal) -> bytes:
    return _dumps(encode_fields(trav, Traversal, f"traversal {trav.step}", exclude=_NO_TRUTH))


def encode_truth(step: int, truth: TraversalTruth) -> bytes:
    body = encode_fields(truth, TraversalTruth, f"truth {step}")
    return _dumps({"step": int(step), "truth": body})


def encode_event(after_step: int, data: dict[str, Any]) -> bytes:
    if not isinstance(data, dict):
        raise LogError(f"event: data must be a dict, got {type(data).__name__}")
    return _dumps({"after_step": int(after_step), "data": free_to_json(data, "event")})


def loads(data: bytes, where: str) -> Any:
    """Parse a message's JSON bytes; bad UTF-8 or JSON raise :class:`LogError`."""
    try:
        return json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LogError(f"{where}: bad JSON ({exc})") from None


def decode_header(v: Any, where: str) -> RunHeader:
    return RunHeader(**decode_fields(v, RunHeader, where))


def decode_observation(v: Any, where: str) -> Observation:
    return Observation(**decode_fields(v, Observation, where))


def _bad(where: str, field: str, value: Any, why: str) -> LogError:
    shown = " ".join(np.array2string(np.asarray(value), precision=3, threshold=4).split())[:40]
    return LogError(f"{where}: field '{field}': {shown}: {why}")


def check_observation(obs: Observation, where: str) -> None:
    """Raise :class:`LogError` ``WHERE: field 'NAME': VALUE: why`` unless ``obs`` is what the
    SLAM needs of an observation (the reader decodes any record of the right types; a replay
    checks its meaning with this): a non-empty scan of ranges >= 0 (``inf`` for no
    return), finite edge angles, one per degree."""
    ranges = np.asarray(obs.scan.ranges, dtype=float)
    if ranges.ndim != 1 or ranges.size == 0:
        raise _bad(where, "scan.ranges", ranges, "must be a non-empty list of ranges")
    if np.isnan(ranges).any() or (ranges < 0).any():
        raise _bad(where, "scan.ranges", ranges, "ranges must be >= 0 metres (inf: no return)")
    for name in ("angle_min", "angle_increment", "max_range"):
        value = getattr(obs.scan, name)
        if not np.isfinite(value) or (name != "angle_min" and value <= 0):
            raise _bad(where, f"scan.{name}", value, "must be a finite number (> 0 but angle_min)")
    angles = np.asarray(obs.edge_angles, dtype=float)
    if angles.shape != (obs.degree,) or not np.isfinite(angles).all():
        raise _bad(where, "edge_angles", angles, f"must be {obs.degree} finite angles (degree)")


def check_traversal(t: Traversal, where: str) -> None:
    """Raise :class:`LogError` (as :func:`check_observation`) unless ``t`` and its arrival
    are what the SLAM needs of a traversal: finite odometry (x, y, theta), a symmetric
    positive semi-definite 3 x 3 covariance, finite (N, 2) encoder steps, a length >= 0."""
    odometry = np.asarray(t.odometry, dtype=float)
    if odometry.shape != (3,) or not np.isfinite(odometry).all():
        raise _bad(where, "odometry", odometry, "must be 3 finite numbers (x, y, theta)")
    cov = np.asarray(t.covariance, dtype=float)
    if cov.shape != (3, 3) or not np.isfinite(cov).all():
        raise _bad(where, "covariance", cov, "must be a finite 3 x 3 matrix")
    scale = max(float(np.abs(cov).max()), 1e-300)
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * scale):
        raise _bad(where, "covariance", cov, "must be symmetric")
    if np.linalg.eigvalsh(cov).min() < -1e-9 * scale:
        raise _bad(where, "covariance", cov, "must be positive semi-definite (a variance < 0)")
    encoders = np.asarray(t.encoders, dtype=float)
    if encoders.ndim != 2 or encoders.shape[1] != 2 or not np.isfinite(encoders).all():
        raise _bad(where, "encoders", encoders, "must be finite (N, 2) wheel steps")
    if not (np.isfinite(t.length) and t.length >= 0):
        raise _bad(where, "length", t.length, "must be a finite distance >= 0 metres")
    check_observation(t.arrival, f"{where}: arrival")


def decode_truth(v: Any, where: str) -> tuple[int, TraversalTruth]:
    if not isinstance(v, dict) or type(v.get("step")) is not int or "truth" not in v:
        raise LogError(f"{where}: expected an object {{step: int, truth}}")
    truth = TraversalTruth(**decode_fields(v["truth"], TraversalTruth, f"{where}: truth"))
    return v["step"], truth


def decode_traversal(v: Any, truth: TraversalTruth | None, where: str) -> Traversal:
    return Traversal(**decode_fields(v, Traversal, where, exclude=_NO_TRUTH), truth=truth)


def decode_event(name: str, v: Any, where: str) -> LogEvent:
    if not isinstance(v, dict) or type(v.get("after_step")) is not int:
        raise LogError(f"{where}: expected an object {{after_step: int, data}}")
    if not isinstance(v.get("data"), dict):
        raise LogError(f"{where}: data must be an object")
    return LogEvent(name=name, after_step=v["after_step"], data=v["data"])
