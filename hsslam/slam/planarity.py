"""Planarity of a topological map: the genus of the embedding its edge orders give.

A planar world's GVG is a plane graph, and the counter-clockwise order of the edges at each
node (the slots) is its embedding. The map of a correct hypothesis is a sub-embedding of it
(explored edges between mapped nodes; an unexplored slot is a pendant edge, which changes
nothing and is left out), so its genus is 0. A wrong closure that joins two slots lying on
different faces of the map raises the genus to 1: no planar world can have produced that
map. Savelli and Kuipers (IROS 2004) prune loop-closing hypotheses this way.

The genus comes from Euler's formula per connected piece, ``V - E + F = 2 - 2g``, with the
faces ``F`` traced from the rotation system: a dart ``(n, s)`` (leaving ``n`` through slot
``s``) is followed, on its face, by the next explored slot counter-clockwise after the slot
through which the edge enters its other end.
"""

from __future__ import annotations

from hsslam.explore import MapBelief


def _rotation(belief: MapBelief) -> dict[int, list[int]]:
    """The explored slots of each node with at least one, in counter-clockwise order."""
    out: dict[int, list[int]] = {}
    for n in belief.node_ids:
        slots = [s for s in range(belief.degree(n)) if belief.neighbour(n, s) is not None]
        if slots:
            out[n] = slots
    return out


def _components(belief: MapBelief, rotation: dict[int, list[int]]) -> int:
    seen: set[int] = set()
    pieces = 0
    for start in rotation:
        if start in seen:
            continue
        pieces += 1
        stack = [start]
        seen.add(start)
        while stack:
            n = stack.pop()
            for s in rotation[n]:
                m = belief.neighbour(n, s)[0]
                if m not in seen:
                    seen.add(m)
                    stack.append(m)
    return pieces


def _faces(belief: MapBelief, rotation: dict[int, list[int]]) -> tuple[int, int]:
    """(faces, darts) of the rotation system."""
    nxt = {
        (n, s): (n, slots[(k + 1) % len(slots)])
        for n, slots in rotation.items()
        for k, s in enumerate(slots)
    }
    seen: set[tuple[int, int]] = set()
    faces = 0
    for dart in nxt:
        if dart in seen:
            continue
        faces += 1
        d = dart
        while d not in seen:
            seen.add(d)
            d = nxt[belief.neighbour(*d)]
    return faces, len(nxt)


def genus(belief: MapBelief) -> int:
    """The genus of the map's embedding (0 for a map a planar world can produce)."""
    rotation = _rotation(belief)
    if not rotation:
        return 0
    faces, darts = _faces(belief, rotation)
    pieces = _components(belief, rotation)
    return (2 * pieces - len(rotation) + darts // 2 - faces) // 2


__all__ = ["genus"]
