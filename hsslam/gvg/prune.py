"""Pruning of a :class:`~hsslam.gvg.pixelgraph.PixelGraph` into the GVG's topology.

Each step is one rule; :func:`prune` repeats them until nothing changes, because removing a
spur can turn a junction into a pass-through point, whose two edges then merge into one that
may itself be a spur. All lengths and clearances are in cells here.

- :func:`trim_ends`: a dead end keeps its part, from its meet node on, that sees two distinct
  obstacles (the ripples of a rough wall and the bisectors of concave corners go).
- :func:`remove_spurs`: a dead end that reaches beyond its meet node's clearance circle by
  less than ``min_branch`` or ``spur_ratio`` times its own end clearance goes, shortest
  first, and so does one whose tip lies within a corner bisector's span of its meet node
  (:data:`CORNER_SPAN`); so does a lone segment shorter than ``min_branch``.
- :func:`dissolve_degree2`: a node with exactly two edge ends is not a node; its edges merge.
- :func:`contract_short`: two meet nodes joined by an edge shorter than ``merge_ratio`` times
  the smaller of their clearances are one junction (a thinned crossing splits into two forks).
- :func:`remove_small_loops`: a self-loop shorter than ``merge_ratio`` times twice its node's
  clearance goes round no obstacle worth a loop.
"""

from __future__ import annotations

import numpy as np

from hsslam.gvg.pixelgraph import PixelGraph

#: Fraction of a meet node's clearance within which its dead ends are not cut by the
#: distinctness test. The skeleton of a crossing of corridors w wide is non-distinct up to
#: 0.21 w (= 0.30 clearances) from the centre, that of a T junction up to 0.09 w (0.14
#: clearances) from its meet point.
JUNCTION_CORE: float = 0.5

#: A dead end whose tip lies closer to its meet node than this many times the node's
#: clearance is at most the bisector of a concave corner (a right-angled one, from a node of
#: clearance c, runs sqrt(2) c to the corner and its kept part, down to ``min_clearance``,
#: stops short of it), whatever the distinctness test says of it: on staircase walls (walls
#: oblique to the grid) the separation angle along a corner bisector is noisy and may stay
#: above ``min_angle`` all the way.
CORNER_SPAN: float = float(np.sqrt(2.0))


def trim_ends(g: PixelGraph, distinct: np.ndarray, run: int = 3) -> bool:
    """Cut the free ends of the skeleton down to their part on the GVG.

    A dead end attached to a meet node keeps its pixels from the node up to the first run of
    ``run`` consecutive non-distinct pixels outside the node's core (:data:`JUNCTION_CORE`):
    past it the skeleton is no longer equidistant to two distinct obstacles, so whatever lies
    beyond (the far part of a corner bisector, a crack at its tip) is not connected to the
    GVG. An edge with two free ends (a room's axis)
    is cut from each end to where a run of ``run`` distinct pixels begins. Runs shorter than
    ``run`` are pixel noise.
    """
    changed = False
    for n in [n for n in g.node_pix if g.degree(n) == 1]:
        if n not in g.node_pix or g.degree(n) != 1:
            continue
        (e,) = g.inc[n]
        other = g.other(e, n)
        path = g.path(e, start=other)  # other ... n
        flags = distinct[path[1:]]
        if g.degree(other) == 1:
            keep = len(flags) - _first_run(flags[::-1], run)
            keep = len(flags) + 1 if keep > len(flags) else keep
        else:
            # Near the meet node the skeleton is the junction itself, where two nearest
            # obstacle points can be close in angle (the corners of a crossing seen from its
            # centre are 90 degrees apart): no cut there.
            offset = g.rc[path[1:]] - g.rc[path[0]]
            reach = JUNCTION_CORE * g.node_clearance(other)
            near = np.hypot(offset[:, 0], offset[:, 1]) <= reach
            keep = _distinct_prefix(flags | near, run)
        if keep == len(flags):
            continue
        changed = True
        if keep <= 0 or keep > len(flags):
            g.remove_node(n)
            continue
        g.remove_edge(e)
        g.move_node(n, int(path[keep]))
        g.add_edge(other, n, path[1:keep])
    return changed


def _first_run(flags: np.ndarray, run: int) -> int:
    """Index where the first run of ``run`` True values starts (a shorter all-True array
    counts); -1 when there is none."""
    if len(flags) == 0:
        return -1
    run = min(run, len(flags))
    window = np.convolve(flags.astype(np.int64), np.ones(run, dtype=np.int64), mode="valid")
    hits = np.flatnonzero(window == run)
    return int(hits[0]) if hits.size else -1


def _distinct_prefix(flags: np.ndarray, run: int) -> int:
    """Length of the prefix of ``flags`` that ends at its last True before the first run of
    ``run`` False values (or before an all-False tail)."""
    padded = np.concatenate([flags, np.zeros(run, dtype=bool)])
    start = _first_run(~padded, run)
    head = flags[:start]
    true = np.flatnonzero(head)
    return int(true[-1]) + 1 if true.size else 0


def remove_spurs(g: PixelGraph, spur_ratio: float, min_branch: float) -> bool:
    """Remove dead ends that do not reach out of their junction, shortest first.

    A dead end from meet node ``j`` to tip ``n`` goes when its length beyond ``j``'s
    clearance circle is below ``max(min_branch, spur_ratio * clearance(n))``, or when the tip
    lies less than :data:`CORNER_SPAN` times ``clearance(j)`` from ``j`` (straight-line, so
    that the staircase of the pixel chain does not lengthen it): such a branch is no longer
    than a corner bisector and is one whenever ``trim_ends`` could not tell.
    """
    spurs = []
    for n in g.node_pix:
        if g.degree(n) == 1:
            (e,) = g.inc[n]
            spurs.append((g.length(e), e, n))
    changed = False
    for length, e, n in sorted(spurs):
        if e not in g.edges or g.degree(n) != 1:
            continue
        j = g.other(e, n)
        if g.degree(j) == 1:
            # a lone segment (a room's axis): kept unless shorter than min_branch
            if length < min_branch:
                g.remove_node(n)
                g.remove_node(j)
                changed = True
            continue
        if g.degree(j) < 3:
            continue
        reach = length - g.node_clearance(j)
        span = float(np.hypot(*(g.rc[g.node_pix[n]] - g.rc[g.node_pix[j]])))
        short = reach < max(min_branch, spur_ratio * g.node_clearance(n))
        if short or span < CORNER_SPAN * g.node_clearance(j):
            g.remove_node(n)
            changed = True
    return changed


def dissolve_degree2(g: PixelGraph) -> bool:
    """Merge the two edges of every node with exactly two edge ends (not a lone self-loop)."""
    changed = False
    for n in list(g.node_pix):
        if n not in g.node_pix or len(g.inc[n]) != 2 or g.degree(n) != 2:
            continue
        e1, e2 = sorted(g.inc[n])
        a, b = g.other(e1, n), g.other(e2, n)
        p1 = g.path(e1, start=a)  # a ... n
        p2 = g.path(e2, start=n)  # n ... b
        chain = np.concatenate([p1[1:], p2[1:-1]])
        g.remove_edge(e1)
        g.remove_edge(e2)
        del g.node_pix[n], g.inc[n]
        g.add_edge(a, b, chain)
        changed = True
    return changed


def contract_short(g: PixelGraph, merge_ratio: float) -> bool:
    """Contract edges between meet nodes shorter than ``merge_ratio * min(c_u, c_v)``."""
    cands = []
    for e, (u, v, _) in g.edges.items():
        if u != v and g.degree(u) >= 3 and g.degree(v) >= 3:
            cands.append((g.length(e), e))
    changed = False
    for _, e in sorted(cands):
        if e not in g.edges:
            continue
        u, v, _ = g.edges[e]
        if u == v or g.degree(u) < 3 or g.degree(v) < 3:
            continue
        if g.length(e) >= merge_ratio * min(g.node_clearance(u), g.node_clearance(v)):
            continue
        path = g.path(e)
        k = int(np.argmax(g.clearance[path]))
        # The merged node sits at the clearance maximum between the two; the other edges of
        # both nodes are extended along the contracted edge to reach it, so that every
        # polyline stays on the skeleton.
        lead = {u: path[:k][::-1], v: path[k + 1 :]}
        g.remove_edge(e)
        empty = np.zeros(0, dtype=np.int64)
        for f in sorted(g.inc[u] | g.inc[v]):
            a, b, chain = g.edges[f]
            g.remove_edge(f)
            head = lead.get(a, empty)
            tail = lead.get(b, empty)[::-1]
            g.add_edge(
                u if a in lead else a, u if b in lead else b, np.concatenate([head, chain, tail])
            )
        del g.node_pix[v], g.inc[v]
        g.move_node(u, int(path[k]))
        changed = True
    return changed


def remove_small_loops(g: PixelGraph, merge_ratio: float) -> bool:
    """Remove self-loops shorter than ``merge_ratio * 2 * clearance`` of their node."""
    changed = False
    for e, (u, v, _) in list(g.edges.items()):
        if u == v and g.length(e) < merge_ratio * 2.0 * g.node_clearance(u):
            g.remove_edge(e)
            changed = True
    return changed


def drop_isolated(g: PixelGraph) -> None:
    """Remove nodes without edges."""
    for n in [n for n in g.node_pix if not g.inc[n]]:
        del g.node_pix[n], g.inc[n]


def keep_largest_component(g: PixelGraph) -> None:
    """Keep only the connected component with the largest total edge length."""
    seen: set[int] = set()
    best: tuple[float, list[int]] = (-1.0, [])
    for start in sorted(g.node_pix):
        if start in seen:
            continue
        comp, stack, total = [], [start], 0.0
        seen.add(start)
        while stack:
            n = stack.pop()
            comp.append(n)
            for e in g.inc[n]:
                m = g.other(e, n)
                if m not in seen:
                    seen.add(m)
                    stack.append(m)
        total = sum(g.length(e) for e in {e for n in comp for e in g.inc[n]})
        if total > best[0]:
            best = (total, comp)
    keep = set(best[1])
    for n in [n for n in g.node_pix if n not in keep]:
        g.remove_node(n)


def anchor_cycles(g: PixelGraph) -> None:
    """Put the node of a lone cycle (a degree-2 node holding one self-loop) on the cycle's
    pixel of largest clearance, so that its place does not depend on the tracing order."""
    for n in list(g.node_pix):
        if len(g.inc[n]) != 1:
            continue
        (e,) = g.inc[n]
        u, v, _ = g.edges[e]
        if u != v:
            continue
        ring = g.path(e)[:-1]
        k = int(np.argmax(g.clearance[ring]))
        g.remove_edge(e)
        g.move_node(n, int(ring[k]))
        g.add_edge(n, n, np.concatenate([ring[k + 1 :], ring[:k]]))


def prune(
    g: PixelGraph,
    distinct: np.ndarray,
    *,
    spur_ratio: float,
    min_branch: float,
    merge_ratio: float,
    max_rounds: int = 50,
) -> int:
    """Apply the rules until the graph no longer changes; returns the rounds used."""
    for rounds in range(1, max_rounds + 1):
        changed = trim_ends(g, distinct)
        changed |= remove_spurs(g, spur_ratio, min_branch)
        changed |= dissolve_degree2(g)
        changed |= contract_short(g, merge_ratio)
        changed |= remove_small_loops(g, merge_ratio)
        changed |= dissolve_degree2(g)
        drop_isolated(g)
        if not changed:
            return rounds
    return max_rounds
