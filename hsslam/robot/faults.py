"""Perception faults of the simulated robot: their rates, their random streams and each draw.

The paper assumes a robot that never misses a node; a real one following a GVG does. Five
faults, all off by default (:class:`PerceptionFaults`, the ``faults`` field of
:class:`~hsslam.robot.params.RobotParams`):

``missed_nodes`` P
    Each time the robot reaches a meet node at the end of an edge it drives through it
    undetected with probability P, onto the edge that continues straightest (the smallest
    turn from its heading), up to :data:`MAX_MISSED_CHAIN` nodes in a row. The SLAM sees one
    longer edge: the odometry of every leg and the observation of the node where it stops.
    Dead ends (boundary nodes) and spurious nodes are never missed: the robot must stop at a
    dead end, and a spurious node is by definition what it stops at.
``spurious_nodes`` P
    Each GVG edge holds, with probability P, a wide spot that the robot takes for a junction
    of degree 2 every time it drives the edge (a persistent place: a doorway, a lay-by), at a
    uniform point of the middle half of its length. Drawn once, when the simulator starts.
``degree_errors`` P
    At each arrival, with probability P, one branch is misread: half the time a real one
    (not the one the robot came through) is not seen, half the time a false one is seen, in
    a direction at least :data:`FALSE_BRANCH_SEPARATION` from every real one (where one kind
    is impossible, the other; where neither is, none). A false branch that the robot takes is
    a short dead end: it drives half the node's clearance out, stops, and that stub is part
    of the world it perceives from then on (the second kind of spurious node). A branch
    misread at one visit is seen right at the next unless it is misread again.
``stop_jitter`` SIGMA (metres)
    The robot stops at the meet point plus a Gaussian offset, ``SIGMA`` on each world axis
    (so ``SIGMA * sqrt(2)`` radially, RMS); the scan is taken there, the odometry ends there,
    and the next traversal starts by driving from there to the meet point.
``clutter`` P
    Each beam of an arrival's scan hits a moving obstacle with probability P and returns a
    range uniform in ``[0, r)``, ``r`` the beam's true return (``max_range`` when it has
    none).

The start observation is fault free: the robot was put there, and it anchors the map.

Seeding. Every fault draws from its own ``numpy.random.Generator``
(:class:`FaultStreams`), made from the run seed with a spawn key of its own
(:data:`STREAM_KEYS`), never from the simulator's generator: with every fault off a run makes
exactly the draws it made before faults existed (so its decisions are byte-identical), and
turning one fault on leaves the other faults' draws where they were.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from hsslam.errors import RobotError

#: The most meet nodes the robot drives through undetected in one traversal; it stops at the
#: next one. Without a cap ``missed_nodes = 1`` on a world without dead ends never stops.
MAX_MISSED_CHAIN = 8

#: A false branch is seen at least this far (radians, 30 degrees) from every real branch: a
#: misread closer than that would be the real branch seen twice.
FALSE_BRANCH_SEPARATION = math.pi / 6

#: Each fault's spawn key under the run seed (see the module docstring).
STREAM_KEYS = {
    "missed_nodes": 0xF001,
    "spurious_nodes": 0xF002,
    "degree_errors": 0xF003,
    "stop_jitter": 0xF004,
    "clutter": 0xF005,
}


def check_probability(value: Any, field: str) -> float:
    """``value`` as a float, or :class:`RobotError` (``FIELD: VALUE: why``) when it is not a
    finite number in ``[0, 1]``."""
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    if not ok or not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise RobotError(f"{field}: {str(value)[:40]}: must be a probability in [0, 1]")
    return float(value)


def check_sigma(value: Any, field: str) -> float:
    """``value`` as a float, or :class:`RobotError` when it is not a finite number >= 0."""
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    if not ok or not math.isfinite(value) or value < 0:
        raise RobotError(f"{field}: {str(value)[:40]}: must be a finite number >= 0 (metres)")
    return float(value)


def first_unknown_field(cls: type, data: dict[str, Any]) -> str | None:
    """The first (sorted) key of ``data`` that is not a field of dataclass ``cls``, or
    ``None``: what a ``from_dict`` refuses."""
    unknown = sorted(str(k) for k in set(data) - {f.name for f in fields(cls)})
    return unknown[0] if unknown else None


@dataclass(frozen=True)
class PerceptionFaults:
    """The fault rates of a simulated robot (see the module docstring); all 0: none.

    Attributes
    ----------
    missed_nodes
        Probability that a meet node reached at the end of an edge is driven through.
    spurious_nodes
        Probability that a GVG edge holds a spurious degree-2 node.
    degree_errors
        Probability that an arrival's observation misses a branch or sees a false one.
    stop_jitter
        Standard deviation (metres) of the stop's offset from the meet point, per world axis.
    clutter
        Probability that a scan beam returns a short range (a moving obstacle).
    """

    missed_nodes: float = 0.0
    spurious_nodes: float = 0.0
    degree_errors: float = 0.0
    stop_jitter: float = 0.0
    clutter: float = 0.0

    def __post_init__(self) -> None:
        for name in ("missed_nodes", "spurious_nodes", "degree_errors", "clutter"):
            value = check_probability(getattr(self, name), f"robot params: field 'faults.{name}'")
            object.__setattr__(self, name, value)
        jitter = check_sigma(self.stop_jitter, "robot params: field 'faults.stop_jitter'")
        object.__setattr__(self, "stop_jitter", jitter)

    @property
    def any(self) -> bool:
        """Whether any fault is on."""
        return any(getattr(self, f.name) > 0 for f in fields(self))

    def to_dict(self) -> dict[str, float]:
        """Plain JSON (the run-log header's ``robot.faults``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Any) -> PerceptionFaults:
        """Inverse of :meth:`to_dict`; unknown fields raise :class:`RobotError`."""
        if not isinstance(data, dict):
            raise RobotError(f"robot params: field 'faults' must be a mapping, got {data!r:.40}")
        unknown = first_unknown_field(cls, data)
        if unknown is not None:
            raise RobotError(f"robot params: unknown field 'faults.{unknown[:40]}'")
        return cls(**data)


NO_FAULTS = PerceptionFaults()


def fault_seed(seed: int | np.random.SeedSequence, name: str) -> np.random.SeedSequence:
    """The seed of fault ``name``'s stream under a run seed (an int, or the ``SeedSequence``
    the simulator was given): the run seed's child with the spawn key ``STREAM_KEYS[name]``,
    apart from the simulator's own stream (the run seed itself)."""
    key = STREAM_KEYS[name]
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, key))
    return np.random.SeedSequence(seed, spawn_key=(key,))


class FaultStreams:
    """One generator per fault (see the module docstring), created lazily: a fault that is off
    never makes one."""

    def __init__(self, seed: int | np.random.SeedSequence) -> None:
        self._seed = seed
        self._streams: dict[str, np.random.Generator] = {}

    def __getitem__(self, name: str) -> np.random.Generator:
        if name not in self._streams:
            self._streams[name] = np.random.default_rng(fault_seed(self._seed, name))
        return self._streams[name]


# --- the draws ------------------------------------------------------------------------------


def draw_spurious(
    lengths: np.ndarray, p: float, rng: np.random.Generator
) -> list[tuple[int, float]]:
    """Which edges hold a spurious node, and where: ``(edge index, arclength in metres)`` for
    each edge (in the order of ``lengths``, metres) drawn with probability ``p``, at a uniform
    point of its middle half. Draws two uniforms per edge, whatever ``p``."""
    lengths = np.asarray(lengths, dtype=float)
    hit = rng.random(len(lengths)) < p
    where = 0.25 + 0.5 * rng.random(len(lengths))
    return [(int(i), float(where[i] * lengths[i])) for i in np.flatnonzero(hit)]


def draw_missed(p: float, rng: np.random.Generator) -> bool:
    """Whether a meet node reached is driven through (one uniform)."""
    return bool(rng.random() < p)


def draw_stop_offset(sigma: float, rng: np.random.Generator) -> np.ndarray:
    """The stop's world offset ``(dx, dy)`` from the meet point (metres; two normals)."""
    return rng.standard_normal(2) * sigma


def apply_clutter(
    ranges: np.ndarray, max_range: float, p: float, rng: np.random.Generator
) -> tuple[np.ndarray, int]:
    """``ranges`` (metres, ``inf`` for no return) with each beam, with probability ``p``,
    replaced by a uniform range in ``[0, r)`` (``r`` its return, or ``max_range``), and how
    many were. Draws two uniforms per beam."""
    ranges = np.array(ranges, dtype=float)
    hit = rng.random(len(ranges)) < p
    fraction = rng.random(len(ranges))
    reach = np.where(np.isfinite(ranges), ranges, max_range)
    ranges[hit] = fraction[hit] * reach[hit]
    ranges.setflags(write=False)
    return ranges, int(hit.sum())


@dataclass(frozen=True)
class DegreeError:
    """One misread branch at a visit: ``hidden`` the way (index into the place's ways) not
    seen, or ``false_angle`` the world direction (radians) of a branch seen where there is
    none; both ``None``: no error."""

    hidden: int | None = None
    false_angle: float | None = None

    @property
    def change(self) -> int:
        """Seen degree minus true degree: -1, 0 or +1."""
        return (self.false_angle is not None) - (self.hidden is not None)


def draw_degree_error(
    way_angles: np.ndarray, arrival_way: int | None, p: float, rng: np.random.Generator
) -> DegreeError:
    """The misread branch of one visit to a place whose ways leave in world directions
    ``way_angles`` (radians), entered through ``arrival_way`` (never hidden); see the module
    docstring for the rule."""
    if not rng.random() < p:
        return DegreeError()
    angles = np.asarray(way_angles, dtype=float)
    hideable = [i for i in range(len(angles)) if i != arrival_way]
    want_false = rng.random() < 0.5
    false_angle = _false_direction(angles, rng)
    pick = int(rng.integers(len(hideable))) if hideable else 0
    if (want_false or not hideable) and false_angle is not None:
        return DegreeError(false_angle=false_angle)
    if hideable:
        return DegreeError(hidden=hideable[pick])
    return DegreeError()


def _false_direction(angles: np.ndarray, rng: np.random.Generator) -> float | None:
    """A world direction uniform over the arcs at least :data:`FALSE_BRANCH_SEPARATION` from
    every one of ``angles`` (radians), or ``None`` when there is no such arc. One uniform."""
    u = rng.random()
    sep = FALSE_BRANCH_SEPARATION
    if len(angles) == 0:
        return float(-math.pi + 2 * math.pi * u)
    start = np.sort(np.mod(angles, 2 * math.pi))
    gaps = np.diff(np.append(start, start[0] + 2 * math.pi))
    room = np.maximum(gaps - 2 * sep, 0.0)
    total = float(room.sum())
    if total <= 0.0:
        return None
    at = u * total
    k = int(np.searchsorted(np.cumsum(room), at, side="right"))
    k = min(k, len(room) - 1)
    before = float(np.cumsum(room)[k] - room[k])
    angle = start[k] + sep + (at - before)
    return float((angle + math.pi) % (2 * math.pi) - math.pi)


__all__ = [
    "FALSE_BRANCH_SEPARATION",
    "MAX_MISSED_CHAIN",
    "NO_FAULTS",
    "STREAM_KEYS",
    "DegreeError",
    "FaultStreams",
    "PerceptionFaults",
    "apply_clutter",
    "check_probability",
    "check_sigma",
    "draw_degree_error",
    "draw_missed",
    "draw_spurious",
    "draw_stop_offset",
    "fault_seed",
]
