"""The Generalized Voronoi Graph as a typed wrapper over a networkx ``MultiGraph``.

Nodes are meet points (degree >= 3) and boundary nodes (degree 1; the dead ends). Each node
keeps its world position, type and clearance (distance to the nearest obstacle, metres). Each
edge keeps its polyline in world metres from ``u`` to ``v``, its length and its clearance
profile. Self-loops and parallel edges are legal: loops inside loops are what hyper-symmetric
worlds are made of.

A node's **slots** are the ends of edges that leave it, in counter-clockwise order of their
world-frame direction (angles in ``[-pi, pi)``). A self-loop gives its node two slots. A slot
is what the robot chooses at a node, and what it arrives through at the next one.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import networkx as nx
import numpy as np

from hsslam.errors import GVGError
from hsslam.records import NodeType  # re-exported: its home is the bottom layer

EdgeKey = tuple[int, int, int]


@dataclass(frozen=True)
class Slot:
    """One edge end at a node.

    Attributes
    ----------
    node
        The node id.
    index
        Position in the node's counter-clockwise slot order.
    angle
        World-frame direction (radians, ``[-pi, pi)``) in which the edge leaves the node.
    edge
        ``(u, v, key)`` of the edge in the MultiGraph.
    reverse
        True when the edge leaves this node from its ``v`` end (its polyline runs backwards).
    """

    node: int
    index: int
    angle: float
    edge: EdgeKey
    reverse: bool


@dataclass(frozen=True, eq=False)
class GVGEdge:
    """An edge: ``polyline`` ``(N, 2)`` world metres from node ``u`` to node ``v``,
    ``clearance`` ``(N,)`` metres at each polyline point, ``length`` metres."""

    u: int
    v: int
    key: int
    polyline: np.ndarray
    clearance: np.ndarray
    length: float


@dataclass(frozen=True, eq=False)
class GVGNode:
    """A node: world position ``xy`` (metres), ``type``, ``clearance`` (metres) and ``slots``
    in counter-clockwise order."""

    id: int
    xy: np.ndarray
    type: NodeType
    clearance: float
    slots: tuple[Slot, ...]

    @property
    def degree(self) -> int:
        """Number of edge ends at the node (a self-loop counts twice)."""
        return len(self.slots)

    @property
    def edge_angles(self) -> np.ndarray:
        """World-frame edge directions (radians), counter-clockwise."""
        return np.array([s.angle for s in self.slots])


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _direction(polyline: np.ndarray, distance: float) -> float:
    """World direction from the polyline's first point to its point at arclength ``distance``."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    d = min(distance, arc[-1])
    x = np.interp(d, arc, polyline[:, 0])
    y = np.interp(d, arc, polyline[:, 1])
    return _wrap(float(np.arctan2(y - polyline[0, 1], x - polyline[0, 0])))


class GVG:
    """The GVG of a world.

    Parameters
    ----------
    graph
        A ``networkx.MultiGraph`` with integer nodes carrying ``xy`` (2-vector, metres),
        ``type`` (:class:`NodeType` or its string) and ``clearance`` (metres), and edges
        carrying ``polyline`` (``(N, 2)`` from ``u`` to ``v`` as stored in the edge's ``u``
        attribute, see below) and ``clearance`` (``(N,)``). Because networkx does not keep
        the orientation of an undirected edge, each edge must also carry ``start`` (the node
        id at which its polyline starts).
    tangent_scale
        The direction of an edge at a node is measured to the polyline point at arclength
        ``tangent_scale * clearance`` of the node (capped at half the edge length), past the
        curving of the skeleton inside the junction.
    """

    def __init__(self, graph: nx.MultiGraph, *, tangent_scale: float = 1.5) -> None:
        self.graph = graph
        self.tangent_scale = float(tangent_scale)
        self._edges: dict[EdgeKey, GVGEdge] = {}
        ends: dict[int, list[tuple[float, EdgeKey, bool]]] = {n: [] for n in graph.nodes}
        for a, b, key, data in graph.edges(keys=True, data=True):
            start = data.get("start", a)
            u, v = (a, b) if start == a else (b, a)
            poly = np.asarray(data["polyline"], dtype=float)
            clear = np.asarray(data["clearance"], dtype=float)
            if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 2 or len(clear) != len(poly):
                raise GVGError(f"gvg: edge ({a}, {b}, {key}) has a malformed polyline")
            length = float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())
            edge = GVGEdge(u, v, key, poly, clear, length)
            ek: EdgeKey = (u, v, key)
            self._edges[ek] = edge
            for node, reverse in ((u, False), (v, True)):
                path = poly[::-1] if reverse else poly
                reach = min(tangent_scale * float(graph.nodes[node]["clearance"]), length / 2)
                ends[node].append((_direction(path, max(reach, 1e-9)), ek, reverse))
        self._nodes: dict[int, GVGNode] = {}
        self._slot_of: dict[tuple[EdgeKey, bool], Slot] = {}
        for n, data in graph.nodes(data=True):
            ordered = sorted(ends[n], key=lambda e: (e[0], e[1], e[2]))
            slots = tuple(
                Slot(n, i, angle, ek, reverse) for i, (angle, ek, reverse) in enumerate(ordered)
            )
            for s in slots:
                self._slot_of[(s.edge, s.reverse)] = s
            self._nodes[n] = GVGNode(
                int(n),
                np.asarray(data["xy"], dtype=float),
                NodeType(data["type"]),
                float(data["clearance"]),
                slots,
            )

    # --- access ------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._nodes)

    @property
    def node_ids(self) -> list[int]:
        """All node ids, sorted."""
        return sorted(self._nodes)

    def node(self, i: int) -> GVGNode:
        """The node ``i``; raises :class:`GVGError` for an unknown id."""
        try:
            return self._nodes[i]
        except KeyError:
            raise GVGError(f"gvg: no node {i!r}") from None

    def edge(self, key: EdgeKey) -> GVGEdge:
        """The edge ``(u, v, key)`` as stored (polyline from ``u`` to ``v``)."""
        try:
            return self._edges[key]
        except KeyError:
            raise GVGError(f"gvg: no edge {key!r}") from None

    @property
    def edges(self) -> list[GVGEdge]:
        """All edges."""
        return list(self._edges.values())

    def slot(self, node: int, index: int) -> Slot:
        """Slot ``index`` of ``node``; raises :class:`GVGError` when there is none."""
        slots = self.node(node).slots
        if not isinstance(index, int | np.integer) or not 0 <= index < len(slots):
            raise GVGError(f"gvg: node {node} has no slot {index!r} (degree {len(slots)})")
        return slots[int(index)]

    def follow(self, node: int, index: int) -> tuple[np.ndarray, Slot]:
        """Leave ``node`` through slot ``index``.

        Returns
        -------
        polyline
            ``(N, 2)`` world metres from ``node`` to the node at the other end.
        arrival
            The slot of the other node through which the robot arrives.
        """
        s = self.slot(node, index)
        edge = self._edges[s.edge]
        poly = edge.polyline[::-1] if s.reverse else edge.polyline
        return poly, self._slot_of[(s.edge, not s.reverse)]

    # --- summaries -----------------------------------------------------------------------
    def degree_counts(self) -> dict[int, int]:
        """Number of nodes by degree."""
        return dict(sorted(Counter(n.degree for n in self._nodes.values()).items()))

    @property
    def meet_nodes(self) -> list[int]:
        """Ids of meet nodes."""
        return [i for i, n in sorted(self._nodes.items()) if n.type is NodeType.MEET]

    @property
    def boundary_nodes(self) -> list[int]:
        """Ids of boundary nodes."""
        return [i for i, n in sorted(self._nodes.items()) if n.type is NodeType.BOUNDARY]

    def median_edge_length(self) -> float:
        """Median edge length in metres."""
        if not self._edges:
            raise GVGError("gvg: the graph has no edges")
        return float(np.median([e.length for e in self._edges.values()]))

    def is_connected(self) -> bool:
        """Whether the graph is one connected component."""
        return len(self.graph) > 0 and nx.is_connected(self.graph)
