"""The header record of a run log, the schema version, and world references.

Schema versioning: ``SCHEMA_VERSION`` is the layout this code writes and the newest it reads.
Adding a record field *with a default* keeps the version (older logs read with the default,
older readers ignore the new key); removing or re-typing a field, or adding one without a
default, needs a new version.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hsslam import __version__
from hsslam.errors import LogError
from hsslam.logs.codec import free_to_json
from hsslam.safeio import open_regular

SCHEMA_VERSION = 1


def _now_utc() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


@dataclass(frozen=True)
class RunHeader:
    """What a run log says about the run, written once at the start.

    Attributes
    ----------
    world
        Free-form JSON object naming the world, e.g. ``{"kind": "hse", "size_m": 3700,
        "nodes": 240, "seed": 0, "resolution": 1.0}`` or :func:`map_reference` of a map file.
    robot
        Free-form JSON object of the robot parameters (e.g. ``RobotParams.to_dict()``).
    seed
        The simulator seed (``None`` if not simulated).
    schema_version
        Layout version of the log (see the module docstring).
    hsslam_version
        Version of the hsslam that wrote the log.
    created_utc
        ISO-8601 UTC time the log was created.
    extra
        Any further free-form JSON object the caller wants kept.
    """

    world: dict[str, Any]
    robot: dict[str, Any]
    seed: int | None = None
    schema_version: int = SCHEMA_VERSION
    hsslam_version: str = __version__
    created_utc: str = field(default_factory=_now_utc)
    extra: dict[str, Any] = field(default_factory=dict)


def make_header(header: RunHeader | Mapping[str, Any]) -> RunHeader:
    """A :class:`RunHeader` from itself or a mapping with the same keys (``world``,
    ``robot``, optional ``seed`` and ``extra``); ``world`` and ``robot`` may also be
    dataclasses (``to_dict()`` is used when they have one). Values are made JSON-native."""
    if isinstance(header, RunHeader):
        raw = {f.name: getattr(header, f.name) for f in dataclasses.fields(RunHeader)}
    elif isinstance(header, Mapping):
        known = {f.name for f in dataclasses.fields(RunHeader)}
        unknown = set(header) - known
        if unknown:
            raise LogError(f"run log header: unknown keys {sorted(unknown)}")
        for key in ("world", "robot"):
            if key not in header:
                raise LogError(f"run log header: missing {key!r}")
        raw = dict(header)
    else:
        raise LogError(f"run log header: expected a RunHeader or a dict, got {type(header)}")
    for key in ("world", "robot", "extra"):
        if key in raw:
            raw[key] = free_to_json(raw[key], f"header.{key}")
            if not isinstance(raw[key], dict):
                raise LogError(f"run log header: {key} must be a JSON object")
    return RunHeader(**raw)


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (to pin the map a run used)."""
    digest = hashlib.sha256()
    with open_regular(path, LogError, "file to hash") as f:  # a FIFO would block for ever
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def map_reference(path: str | Path, *also: str | Path) -> dict[str, Any]:
    """World reference to a map file: ``{"kind": "map", "path", "sha256"}``; the hashes of
    companion files (e.g. the image a ``map.yaml`` names) go under ``"files"``."""
    ref: dict[str, Any] = {"kind": "map", "path": str(path), "sha256": file_sha256(path)}
    if also:
        ref["files"] = {str(p): file_sha256(p) for p in also}
    return ref


def check_map_reference(world: Mapping[str, Any], path: str | Path) -> None:
    """Raise :class:`LogError` unless ``path`` has the SHA-256 the log's world reference
    recorded (replaying a log against another map would give meaningless results)."""
    want = world.get("sha256")
    if world.get("kind") != "map" or not isinstance(want, str):
        raise LogError(f"run log world reference is not a map file: {dict(world)!r:.80}")
    got = file_sha256(path)
    if got != want:
        raise LogError(f"{path}: sha256 {got[:12]}... differs from the run log's {want[:12]}...")
