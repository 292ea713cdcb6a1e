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

from hsslam.explore import MapBelief, SlotLink


def _rotation(belief: MapBelief) -> dict[int, list[tuple[int, SlotLink]]]:
    """The explored slots of each node with at least one, in counter-clockwise order, each
    with where it leads."""
    out: dict[int, list[tuple[int, SlotLink]]] = {}
    for n in belief.node_ids:
        slots = [(s, link) for s, link in enumerate(belief.slot_links(n)) if link is not None]
        if slots:
            out[n] = slots
    return out


def _components(rotation: dict[int, list[tuple[int, SlotLink]]]) -> int:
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
            for _, link in rotation[n]:
                if link.node not in seen:
                    seen.add(link.node)
                    stack.append(link.node)
    return pieces


def _faces(rotation: dict[int, list[tuple[int, SlotLink]]]) -> tuple[int, int]:
    """(faces, darts) of the rotation system."""
    # A dart (n, s) is followed on its face by the slot after the other end's slot.
    after = {
        (n, s): (n, slots[(k + 1) % len(slots)][0])
        for n, slots in rotation.items()
        for k, (s, _) in enumerate(slots)
    }
    other = {(n, s): (link.node, link.slot) for n, slots in rotation.items() for s, link in slots}
    seen: set[tuple[int, int]] = set()
    faces = 0
    for dart in after:
        if dart in seen:
            continue
        faces += 1
        d = dart
        while d not in seen:
            seen.add(d)
            d = after[other[d]]
    return faces, len(after)


def genus(belief: MapBelief) -> int:
    """The genus of the map's embedding (0 for a map a planar world can produce)."""
    rotation = _rotation(belief)
    if not rotation:
        return 0
    faces, darts = _faces(rotation)
    pieces = _components(rotation)
    return (2 * pieces - len(rotation) + darts // 2 - faces) // 2


__all__ = ["genus"]
