"""The world as the robot perceives it: the GVG, and the places its faults add.

A **place** is where the robot can stop: a GVG node (its id) or a phantom (a negative id, see
:class:`~hsslam.robot.records.Phantom`): a spurious degree-2 node splitting an edge, or the
dead end of a false branch the robot drove. A place's **ways** are the paths that leave it:
a GVG node's slots in their order, then the false branches driven from it in order of
creation; a spurious node's way 0 runs back to its edge's ``u`` end and way 1 on to ``v``; a
dead end's only way runs back to its junction. Following a way gives the polyline (world
metres, from the place) and the place and way where it ends.

Without phantoms this is the GVG itself: a GVG node's ways are :meth:`GVG.follow` of its slots,
the same arrays, so a fault-free run drives exactly the paths it drove before.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hsslam.gvg.graph import GVG, EdgeKey
from hsslam.records import NodeType
from hsslam.robot.kinematics import wrap_angle
from hsslam.robot.records import Phantom


@dataclass(frozen=True, eq=False)
class Way:
    """One path leaving a place: its world direction there (radians), its polyline (world
    metres, from the place), and the place and way index it ends at."""

    angle: float
    polyline: np.ndarray
    to_place: int
    to_way: int


def _arclength(polyline: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))])


def split_polyline(polyline: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """``polyline`` cut at arclength ``s`` (metres): the part before and the part after, the
    cut point the last of one and the first of the other."""
    arc = _arclength(polyline)
    s = float(np.clip(s, 0.0, arc[-1]))
    point = np.array([np.interp(s, arc, polyline[:, 0]), np.interp(s, arc, polyline[:, 1])])
    head = np.vstack([polyline[arc < s], point])
    tail = np.vstack([point, polyline[arc > s]])
    return head, tail


def direction_along(polyline: np.ndarray, reach: float) -> float:
    """World direction (radians) from a polyline's first point to its point at arclength
    ``reach`` (capped at its length), as :class:`GVG` measures an edge's direction."""
    arc = _arclength(polyline)
    d = min(max(reach, 1e-9), arc[-1])
    x = np.interp(d, arc, polyline[:, 0]) - polyline[0, 0]
    y = np.interp(d, arc, polyline[:, 1]) - polyline[0, 1]
    return float(wrap_angle(math.atan2(y, x)))


class PerceivedWorld:
    """The GVG with the spurious nodes (``spurious``: ``(edge index into gvg.edges, arclength
    from its u end)``) and the false branches driven so far (:meth:`add_false_branch`)."""

    def __init__(self, gvg: GVG, spurious: Sequence[tuple[int, float]] = ()) -> None:
        self.gvg = gvg
        self.phantoms: dict[int, Phantom] = {}
        self._on_edge: dict[EdgeKey, int] = {}
        self._ways: dict[int, list[Way]] = {}
        edges = gvg.edges
        for index, s in spurious:
            e = edges[index]
            place = self._next_id()
            head, _ = split_polyline(e.polyline, s)
            key: EdgeKey = (e.u, e.v, e.key)
            xy = (float(head[-1, 0]), float(head[-1, 1]))
            self.phantoms[place] = Phantom(place, "pass", xy, key, float(s))
            self._on_edge[key] = place

    def _next_id(self) -> int:
        return -1 - len(self.phantoms)

    # --- places -----------------------------------------------------------------------------
    def xy(self, place: int) -> np.ndarray:
        """The place's world position (metres)."""
        if place >= 0:
            return self.gvg.node(place).xy
        return np.asarray(self.phantoms[place].xy, dtype=float)

    def node_type(self, place: int) -> str:
        """``"meet"`` or ``"boundary"``: what the robot takes the place for."""
        if place >= 0:
            return str(self.gvg.node(place).type.value)
        return "meet" if self.phantoms[place].kind == "pass" else "boundary"

    def is_meet_node(self, place: int) -> bool:
        """Whether the place is a GVG meet node (the kind a robot can drive through)."""
        return place >= 0 and self.gvg.node(place).type is NodeType.MEET

    def clearance(self, place: int) -> float:
        """Distance to the nearest obstacle (metres): the GVG's at a node or on an edge; half
        its junction's at a dead end."""
        if place >= 0:
            return self.gvg.node(place).clearance
        ph = self.phantoms[place]
        if ph.kind == "dead_end":
            return 0.5 * self.clearance(ph.anchor[0])
        e = self.gvg.edge(ph.anchor)  # type: ignore[arg-type]
        return float(np.interp(ph.offset, _arclength(e.polyline), e.clearance))

    def ways(self, place: int) -> list[Way]:
        """The ways leaving ``place`` (see the module docstring)."""
        if place not in self._ways:
            self._ways[place] = self._build_ways(place)
        return self._ways[place]

    # --- moves ------------------------------------------------------------------------------
    def straightest(self, place: int, entered: int, heading: float) -> int:
        """The GVG way of meet node ``place`` other than ``entered`` whose direction is
        closest to ``heading`` (world radians; ties: the lower index): where a robot that
        did not see the node drives on."""
        ways = self.ways(place)[: self.gvg.node(place).degree]
        turns = [
            (abs(float(wrap_angle(w.angle - heading))), i)
            for i, w in enumerate(ways)
            if i != entered
        ]
        return min(turns)[1] if turns else entered

    def add_false_branch(self, junction: int, angle: float) -> int:
        """Make the false branch seen at ``junction`` in world direction ``angle`` a way of
        it (the robot is about to drive it), ending at a new dead end half the junction's
        clearance out; returns its way index."""
        place = self._next_id()
        length = 0.5 * self.clearance(junction)
        start = self.xy(junction)
        end = start + length * np.array([math.cos(angle), math.sin(angle)])
        way = len(self.ways(junction))
        xy = (float(end[0]), float(end[1]))
        self.phantoms[place] = Phantom(place, "dead_end", xy, (junction,), float(length))
        self._ways[junction].append(Way(float(angle), np.vstack([start, end]), place, 0))
        back = float(wrap_angle(angle + math.pi))
        self._ways[place] = [Way(back, np.vstack([end, start]), junction, way)]
        return way

    # --- building ---------------------------------------------------------------------------
    def _build_ways(self, place: int) -> list[Way]:
        if place < 0:
            return self._phantom_ways(self.phantoms[place])
        node = self.gvg.node(place)
        out = []
        for slot in node.slots:
            polyline, arrival = self.gvg.follow(place, slot.index)
            phantom = self._on_edge.get(slot.edge)
            if phantom is None:
                out.append(Way(slot.angle, polyline, int(arrival.node), int(arrival.index)))
                continue
            ph = self.phantoms[phantom]
            length = float(_arclength(polyline)[-1])
            # Leaving from the edge's u end the phantom lies ph.offset along; from v, the rest.
            s = length - ph.offset if slot.reverse else ph.offset
            head, _ = split_polyline(polyline, s)
            out.append(Way(slot.angle, head, phantom, 1 if slot.reverse else 0))
        return out

    def _phantom_ways(self, ph: Phantom) -> list[Way]:
        if ph.kind != "pass":  # a dead end's way is made with it (add_false_branch)
            return self._ways[ph.place]
        e = self.gvg.edge(ph.anchor)  # type: ignore[arg-type]
        head, tail = split_polyline(e.polyline, ph.offset)
        back, on = head[::-1], tail
        reach = self.gvg.tangent_scale * self.clearance(ph.place)
        ends = []
        for end, reverse in ((e.u, False), (e.v, True)):
            slots = self.gvg.node(end).slots
            slot = next(s for s in slots if s.edge == ph.anchor and s.reverse == reverse)
            ends.append((end, slot.index))
        return [
            Way(direction_along(back, min(reach, _arclength(back)[-1] / 2)), back, *ends[0]),
            Way(direction_along(on, min(reach, _arclength(on)[-1] / 2)), on, *ends[1]),
        ]


__all__ = ["PerceivedWorld", "Way", "direction_along", "split_polyline"]
