"""The map belief: the SLAM's topological map, which the exploration strategies plan on.

A map node is what the SLAM believes is one GVG node. It keeps its edge **slots** in
counter-clockwise order (directions in the node frame, radians) and its type. Each slot is
either *unexplored* or *leads to* ``(map node k, slot j)`` through an edge of known odometric
length (metres). A node is **open** while one of its slots is unexplored.

The belief never sees ground truth: node ids are assigned here (0, 1, 2, ... in creation
order, never reused after a merge or removal), and every link is a decision of the SLAM's
data association. Self-loops (``a == b`` through two different slots) and parallel edges are
legal, as in the GVG.

Shortest paths run a Dijkstra of our own over the slot table rather than networkx, because the
moves must come out as ``(node, slot)`` pairs (parallel edges are distinct moves) and the tie
break must be deterministic: equal lengths are resolved by the lower node id, then the lower
slot index.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import networkx as nx
import numpy as np

from hsslam.errors import ExploreError
from hsslam.records import NodeType


@dataclass(frozen=True)
class SlotLink:
    """Where an explored slot leads: slot ``slot`` of map node ``node``, through an edge of
    odometric length ``length`` (metres)."""

    node: int
    slot: int
    length: float


@dataclass(frozen=True)
class BeliefEdge:
    """One known edge, listed once: slot ``slot_a`` of ``a`` to slot ``slot_b`` of ``b``."""

    a: int
    slot_a: int
    b: int
    slot_b: int
    length: float


class _Node:
    """Mutable per-node record (private: the public API hands out copies and ids)."""

    __slots__ = ("angles", "links", "n_unexplored", "type")

    def __init__(self, angles: tuple[float, ...], node_type: NodeType) -> None:
        self.angles = angles
        self.type = node_type
        self.links: list[SlotLink | None] = [None] * len(angles)
        self.n_unexplored = len(angles)


def _check_ccw(angles: tuple[float, ...]) -> None:
    """Raise unless ``angles`` are finite and wind at most once counter-clockwise."""
    if not all(math.isfinite(a) for a in angles):
        raise ExploreError(f"belief: slot angles must be finite, got {list(angles)}")
    turn = sum((b - a) % (2 * math.pi) for a, b in itertools.pairwise(angles))
    if turn > 2 * math.pi + 1e-9:
        raise ExploreError(
            f"belief: slot angles {list(angles)} are not in counter-clockwise order "
            f"(they wind {turn:.3f} rad > 2 pi)"
        )


class MapBelief:
    """The SLAM's topological map: nodes, their slots, and which slots lead where.

    All angles are in the node's own frame (radians); lengths are odometric metres.
    """

    def __init__(self) -> None:
        self._nodes: dict[int, _Node] = {}
        self._open: set[int] = set()
        self._next_id = 0
        self._version = 0
        self._lengths: tuple[int, tuple[float, ...]] | None = None

    # --- building -----------------------------------------------------------------------
    def add_node(self, slot_angles: Iterable[float], node_type: NodeType | str) -> int:
        """Add a node and return its id.

        Parameters
        ----------
        slot_angles
            Directions of its edge ends in the node frame (radians), counter-clockwise.
        node_type
            ``"meet"`` or ``"boundary"``.
        """
        angles = tuple(float(a) for a in np.asarray(list(slot_angles), dtype=float).ravel())
        _check_ccw(angles)
        try:
            kind = NodeType(node_type)
        except ValueError:
            raise ExploreError(
                f"belief: node_type must be 'meet' or 'boundary', got {node_type!r}"
            ) from None
        n = self._next_id
        self._next_id += 1
        self._nodes[n] = _Node(angles, kind)
        self._version += 1
        if angles:
            self._open.add(n)
        return n

    def link(self, a: int, slot_a: int, b: int, slot_b: int, length: float) -> None:
        """Record that slot ``slot_a`` of ``a`` and slot ``slot_b`` of ``b`` are the two ends
        of one edge of odometric length ``length`` (metres, > 0). Both slots must be
        unexplored; ``a == b`` (a self-loop) needs two different slots."""
        self._check_unexplored(a, slot_a)
        self._check_unexplored(b, slot_b)
        if a == b and slot_a == slot_b:
            raise ExploreError(f"belief: cannot link slot {slot_a} of node {a} to itself")
        if not (isinstance(length, int | float | np.floating) and math.isfinite(length)):
            raise ExploreError(f"belief: edge length must be a finite number, got {length!r}")
        if length <= 0:
            raise ExploreError(f"belief: edge length must be > 0 metres, got {length!r}")
        self._set(a, slot_a, SlotLink(b, slot_b, float(length)))
        self._set(b, slot_b, SlotLink(a, slot_a, float(length)))

    def unlink(self, a: int, slot_a: int) -> SlotLink:
        """Undo the link through slot ``slot_a`` of ``a`` (both ends become unexplored) and
        return where it led."""
        link = self.neighbour_link(a, slot_a)
        if link is None:
            raise ExploreError(f"belief: slot {slot_a} of node {a} is not linked")
        self._set(a, slot_a, None)
        self._set(link.node, link.slot, None)
        return link

    def merge(self, keep: int, drop: int, slot_map: Mapping[int, int]) -> None:
        """Decide that node ``drop`` is node ``keep``: move every link of ``drop`` onto the
        slot ``slot_map[drop_slot]`` of ``keep``, then delete ``drop``.

        Every linked slot of ``drop`` must be in ``slot_map``; the targets must be distinct,
        unexplored slots of ``keep``. A link between ``drop`` and ``keep`` becomes a
        self-loop of ``keep``; a self-loop of ``drop`` becomes one of ``keep``. Validation
        happens before any change, so a refused merge leaves the belief untouched.
        """
        if keep == drop:
            raise ExploreError(f"belief: cannot merge node {keep} into itself")
        dn, kn = self._node(drop), self._node(keep)
        for ds, ks in slot_map.items():
            self._check_slot(drop, ds)
            self._check_slot(keep, ks)
        if len(set(slot_map.values())) != len(slot_map):
            raise ExploreError(f"belief: slot_map {dict(slot_map)} maps two slots to one")
        moved: list[tuple[int, SlotLink]] = []
        for ds, link in enumerate(dn.links):
            if link is None:
                continue
            if ds not in slot_map:
                raise ExploreError(
                    f"belief: merge {drop} -> {keep}: linked slot {ds} of {drop} is not in "
                    f"slot_map {dict(slot_map)}"
                )
            ks = slot_map[ds]
            if kn.links[ks] is not None:
                raise ExploreError(
                    f"belief: merge {drop} -> {keep}: slot {ks} of {keep} is already explored"
                )
            moved.append((ks, link))
        # Re-point each far end at keep; both ends of drop's self-loops are remapped, and a
        # drop-keep edge becomes a self-loop of keep.
        for ks, link in moved:
            far = (keep, slot_map[link.slot]) if link.node == drop else (link.node, link.slot)
            self._set(keep, ks, SlotLink(far[0], far[1], link.length))
            self._set(far[0], far[1], SlotLink(keep, ks, link.length))
        del self._nodes[drop]
        self._open.discard(drop)
        self._version += 1

    def reslot(self, n: int, slot_angles: Iterable[float], old_to_new: Mapping[int, int]) -> None:
        """Give node ``n`` new slots (a branch found or found false): ``slot_angles`` are the
        new slot directions (counter-clockwise), ``old_to_new`` sends each old slot that is
        kept to its new index. Every explored slot must be kept (only unexplored ones may go);
        new slots are unexplored. Links through ``n`` are renumbered at both ends. Validation
        happens before any change."""
        node = self._node(n)
        angles = tuple(float(a) for a in np.asarray(list(slot_angles), dtype=float).ravel())
        _check_ccw(angles)
        moves = {int(o): int(k) for o, k in old_to_new.items()}
        for o, k in moves.items():
            self._check_slot(n, o)
            if not 0 <= k < len(angles):
                raise ExploreError(f"belief: reslot {n}: new slot {k} out of range ({len(angles)})")
        if len(set(moves.values())) != len(moves):
            raise ExploreError(f"belief: reslot {n}: {moves} maps two slots to one")
        for o, link in enumerate(node.links):
            if link is not None and o not in moves:
                raise ExploreError(f"belief: reslot {n}: explored slot {o} must be kept")
        links: list[SlotLink | None] = [None] * len(angles)
        for o, k in moves.items():
            link = node.links[o]
            if link is not None:
                far = moves[link.slot] if link.node == n else link.slot
                links[k] = SlotLink(link.node, far, link.length)
        for k, link in enumerate(links):
            if link is not None and link.node != n:
                self._nodes[link.node].links[link.slot] = SlotLink(n, k, link.length)
        node.angles, node.links = angles, links
        node.n_unexplored = sum(link is None for link in links)
        if node.n_unexplored:
            self._open.add(n)
        else:
            self._open.discard(n)
        self._version += 1

    def remove_node(self, n: int) -> None:
        """Delete node ``n`` and unlink everything it was linked to (the far ends become
        unexplored), e.g. to undo a provisional new node."""
        node = self._node(n)
        for link in node.links:
            if link is not None and link.node != n:
                self._set(link.node, link.slot, None)
        del self._nodes[n]
        self._open.discard(n)
        self._version += 1

    def copy(self) -> MapBelief:
        """An independent copy (the node records are copied, links are immutable)."""
        other = MapBelief.__new__(MapBelief)
        nodes = {}
        for n, node in self._nodes.items():
            twin = _Node.__new__(_Node)
            twin.angles, twin.type = node.angles, node.type
            twin.links, twin.n_unexplored = list(node.links), node.n_unexplored
            nodes[n] = twin
        other._nodes = nodes
        other._open = set(self._open)
        other._next_id = self._next_id
        other._version = self._version
        other._lengths = self._lengths
        return other

    # --- queries --------------------------------------------------------------------------
    @property
    def version(self) -> int:
        """A counter that changes with every change of the belief (nodes, links), so that a
        planned path can tell whether it still holds."""
        return self._version

    def __len__(self) -> int:
        return len(self._nodes)

    def __contains__(self, n: object) -> bool:
        return n in self._nodes

    @property
    def node_ids(self) -> list[int]:
        """All node ids, sorted."""
        return sorted(self._nodes)

    def degree(self, n: int) -> int:
        """Number of slots of ``n``."""
        return len(self._node(n).angles)

    def slot_angles(self, n: int) -> tuple[float, ...]:
        """Slot directions of ``n`` in its node frame (radians), counter-clockwise."""
        return self._node(n).angles

    def node_type(self, n: int) -> NodeType:
        """The type of ``n``."""
        return self._node(n).type

    def is_open(self, n: int) -> bool:
        """Whether ``n`` has an unexplored slot."""
        return self._node(n).n_unexplored > 0

    def open_nodes(self) -> list[int]:
        """Ids of the open nodes, sorted."""
        return sorted(self._open)

    def n_open(self) -> int:
        """Number of open nodes (O(1))."""
        return len(self._open)

    def unexplored_slots(self, n: int) -> list[int]:
        """Indices of the unexplored slots of ``n``, in counter-clockwise order."""
        return [s for s, link in enumerate(self._node(n).links) if link is None]

    def slot_links(self, n: int) -> tuple[SlotLink | None, ...]:
        """Where each slot of ``n`` leads, in slot order (None for an unexplored one): every
        slot at once, for walks over the whole map (:mod:`hsslam.slam.planarity`)."""
        return tuple(self._node(n).links)

    def is_explored(self, n: int, slot: int) -> bool:
        """Whether slot ``slot`` of ``n`` is linked."""
        return self.neighbour_link(n, slot) is not None

    def neighbour_link(self, n: int, slot: int) -> SlotLink | None:
        """Where slot ``slot`` of ``n`` leads, with the edge length, or None if unexplored."""
        self._check_slot(n, slot)
        return self._nodes[n].links[slot]

    def neighbour(self, n: int, slot: int) -> tuple[int, int] | None:
        """``(m, slot_m)`` at the other end of slot ``slot`` of ``n``, or None if unexplored."""
        link = self.neighbour_link(n, slot)
        return None if link is None else (link.node, link.slot)

    def edges(self) -> list[BeliefEdge]:
        """Every known edge once, ordered by ``(a, slot_a)``."""
        out = []
        for a in sorted(self._nodes):
            for sa, link in enumerate(self._nodes[a].links):
                if link is not None and (a, sa) < (link.node, link.slot):
                    out.append(BeliefEdge(a, sa, link.node, link.slot, link.length))
        return out

    def to_networkx(self) -> nx.MultiGraph:
        """The known topology as a MultiGraph (node attr ``type``, edge attrs ``length``,
        ``slots`` = ``(slot_a, slot_b)``)."""
        g = nx.MultiGraph()
        for n, node in sorted(self._nodes.items()):
            g.add_node(n, type=str(node.type))
        for e in self.edges():
            g.add_edge(e.a, e.b, length=e.length, slots=(e.slot_a, e.slot_b))
        return g

    # --- planning ---------------------------------------------------------------------------
    def shortest_path(self, a: int, b: int) -> list[tuple[int, int]]:
        """The moves ``[(node, slot), ...]`` of the shortest known path from ``a`` to ``b`` by
        edge length (empty when ``a == b``); raises :class:`ExploreError` if none is known."""
        self._node(b)
        _, prev, hit = self._dijkstra(a, lambda n: n == b)
        if hit is None:
            raise ExploreError(f"belief: no known path from node {a} to node {b}")
        return self._moves_to(b, prev)

    def shortest_path_length(self, a: int, b: int) -> float:
        """Length (metres) of the shortest known path from ``a`` to ``b``; raises
        :class:`ExploreError` if none is known."""
        self._node(b)
        dist, _, hit = self._dijkstra(a, lambda n: n == b)
        if hit is None:
            raise ExploreError(f"belief: no known path from node {a} to node {b}")
        return dist[b]

    def closest_open(self, a: int) -> int | None:
        """The open node nearest to ``a`` by known path length (``a`` itself when open; ties
        go to the lower id), or None when no open node is reachable."""
        return self._dijkstra(a, self._open.__contains__)[2]

    def path_to_closest_open(self, a: int) -> list[tuple[int, int]] | None:
        """The moves from ``a`` to :meth:`closest_open`, or None when there is none."""
        _, prev, hit = self._dijkstra(a, self._open.__contains__)
        return None if hit is None else self._moves_to(hit, prev)

    def open_nodes_near(
        self, a: int, slack: float = 1.0, tolerance: float = 0.0
    ) -> dict[int, float]:
        """The open nodes whose known path length from ``a`` is at most ``slack`` times that
        of the closest one plus ``tolerance``, with their path lengths (metres); empty when
        none is reachable.

        Parameters
        ----------
        slack
            >= 1; 1 with ``tolerance`` 0 gives the closest open node(s) only.
        tolerance
            >= 0 metres added to the bound: path lengths that equal the closest one's within
            ``tolerance`` count as ties.
        """
        if not (math.isfinite(slack) and slack >= 1.0):
            raise ExploreError(f"belief: slack must be a finite number >= 1, got {slack!r}")
        if not (math.isfinite(tolerance) and tolerance >= 0.0):
            raise ExploreError(
                f"belief: tolerance must be a finite number >= 0 metres, got {tolerance!r}"
            )
        dist, _, hit = self._dijkstra(a, self._open.__contains__)
        if hit is None:
            return {}
        bound = slack * dist[hit] + tolerance + 1e-9 * (1.0 + dist[hit])
        dist, _, _ = self._dijkstra(a, lambda n: False, bound=bound)
        return {n: d for n, d in dist.items() if n in self._open}

    def edge_lengths(self) -> tuple[float, ...]:
        """The odometric lengths (metres) of the known edges, in :meth:`edges`' order;
        remembered until the belief changes (the SLAM asks for them at every arrival of
        every hypothesis, and most arrivals change nothing: a known move)."""
        if self._lengths is None or self._lengths[0] != self._version:
            self._lengths = (self._version, tuple(e.length for e in self.edges()))
        return self._lengths[1]

    def median_edge_length(self) -> float | None:
        """The median odometric length (metres) of the known edges, or None when none is
        known: the scale of one step of the map, e.g. for telling tied path lengths apart."""
        lengths = self.edge_lengths()
        return float(np.median(lengths)) if lengths else None

    def path_lengths(self, a: int) -> dict[int, float]:
        """Known path length (metres) from ``a`` to every node reachable from it."""
        return self._dijkstra(a, lambda n: False)[0]

    # --- internals --------------------------------------------------------------------------
    def _dijkstra(
        self, a: int, stop: Callable[[int], bool], bound: float = math.inf
    ) -> tuple[dict[int, float], dict[int, tuple[int, int] | None], int | None]:
        """Dijkstra from ``a`` until a node for which ``stop`` holds is settled, or until the
        next node is farther than ``bound`` (metres).

        Returns the settled distances (metres), the predecessor move of each settled node and
        the stopping node (None when none is reachable). Heap entries order by (distance,
        node id, slot) and lengths are > 0, so among equally near stopping nodes the lowest
        id is settled first.
        """
        self._node(a)
        dist: dict[int, float] = {}
        prev: dict[int, tuple[int, int] | None] = {}
        heap: list[tuple[float, int, int, int]] = [(0.0, a, -1, -1)]
        while heap:
            d, n, pn, ps = heapq.heappop(heap)
            if d > bound:
                break
            if n in dist:
                continue
            dist[n] = d
            prev[n] = None if pn < 0 else (pn, ps)
            if stop(n):
                return dist, prev, n
            for s, link in enumerate(self._nodes[n].links):
                if link is not None and link.node not in dist:
                    heapq.heappush(heap, (d + link.length, link.node, n, s))
        return dist, prev, None

    @staticmethod
    def _moves_to(b: int, prev: dict[int, tuple[int, int] | None]) -> list[tuple[int, int]]:
        moves: list[tuple[int, int]] = []
        step = prev[b]
        while step is not None:
            moves.append(step)
            step = prev[step[0]]
        return moves[::-1]

    def _node(self, n: int) -> _Node:
        try:
            return self._nodes[n]
        except (KeyError, TypeError):
            raise ExploreError(f"belief: no map node {n!r}") from None

    def _check_slot(self, n: int, slot: int) -> None:
        node = self._node(n)
        if not isinstance(slot, int | np.integer) or not 0 <= slot < len(node.angles):
            raise ExploreError(f"belief: node {n} has no slot {slot!r} (degree {len(node.angles)})")

    def _check_unexplored(self, n: int, slot: int) -> None:
        self._check_slot(n, slot)
        if self._nodes[n].links[slot] is not None:
            link = self._nodes[n].links[slot]
            raise ExploreError(
                f"belief: slot {slot} of node {n} is already explored "
                f"(leads to node {link.node} slot {link.slot})"
            )

    def _set(self, n: int, slot: int, link: SlotLink | None) -> None:
        """Set one slot's status, keeping the unexplored count and the open set in step."""
        self._version += 1
        node = self._nodes[n]
        was_open = node.links[slot] is None
        node.links[slot] = link
        node.n_unexplored += int(link is None) - int(was_open)
        if node.n_unexplored:
            self._open.add(n)
        else:
            self._open.discard(n)
