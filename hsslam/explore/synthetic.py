"""Synthetic GVGs built from abstract graphs, to test and benchmark the strategies without the
GVG extractor.

Edges become polylines in world metres: the first edge between two nodes is straight, each
further parallel edge bends through a midpoint pushed sideways (alternating sides, further
each time), and a self-loop is a triangle leaving and re-entering its node at two different
directions. Node clearances are small against the edge lengths so that each edge's direction
at a node is that of its first polyline segment.
"""

from __future__ import annotations

from collections.abc import Mapping

import networkx as nx
import numpy as np

from hsslam.errors import GVGError
from hsslam.gvg.graph import GVG, NodeType


def _edge_polyline(p: np.ndarray, q: np.ndarray, rank: int, loop_size: float) -> np.ndarray:
    """Polyline from ``p`` to ``q`` for the ``rank``-th edge between them (0 = straight)."""
    if np.allclose(p, q):
        a = 0.4 + 0.9 * rank  # each further self-loop of a node leaves at a new direction
        r = loop_size * (1 + 0.25 * rank)
        return np.array(
            [
                p,
                p + r * np.array([np.cos(a), np.sin(a)]),
                p + r * np.array([np.cos(a + 0.7), np.sin(a + 0.7)]),
                p,
            ]
        )
    if rank == 0:
        return np.array([p, q])
    d = q - p
    normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    side = 1 if rank % 2 else -1
    mid = (p + q) / 2 + side * 0.2 * ((rank + 1) // 2) * np.linalg.norm(d) * normal
    return np.array([p, mid, q])


def gvg_from_graph(
    graph: nx.MultiGraph,
    pos: Mapping[int, np.ndarray | tuple[float, float]],
    *,
    clearance: float = 0.5,
    loop_size: float | None = None,
) -> GVG:
    """A :class:`GVG` whose topology is ``graph`` and whose nodes sit at ``pos`` (metres).

    Degree-1 nodes are boundary nodes, all others meet nodes. ``loop_size`` (metres) is the
    reach of self-loops (default: a third of the shortest non-loop edge, or 1 m).
    """
    if len(graph) == 0:
        raise GVGError("synthetic: the graph has no nodes")
    xy = {int(n): np.asarray(pos[n], dtype=float) for n in graph.nodes}
    spans = [np.linalg.norm(xy[u] - xy[v]) for u, v in graph.edges() if u != v]
    if spans and min(spans) <= 0:
        raise GVGError("synthetic: two linked nodes share a position")
    size = loop_size if loop_size is not None else (min(spans) / 3 if spans else 1.0)
    g = nx.MultiGraph()
    for n in graph.nodes:
        kind = NodeType.BOUNDARY if graph.degree(n) == 1 else NodeType.MEET
        g.add_node(int(n), xy=xy[int(n)], type=kind, clearance=clearance)
    rank: dict[tuple[int, int], int] = {}
    for u, v in graph.edges():
        u, v = int(u), int(v)
        pair = (min(u, v), max(u, v))
        k = rank.get(pair, 0)
        rank[pair] = k + 1
        poly = _edge_polyline(xy[pair[0]], xy[pair[1]], k, size)
        g.add_edge(
            pair[0], pair[1], polyline=poly, clearance=np.full(len(poly), clearance), start=pair[0]
        )
    return GVG(g)


def lattice_gvg(rows: int, cols: int, spacing_m: float = 250.0) -> GVG:
    """A ``rows`` x ``cols`` street lattice (node ``r * cols + c`` at ``(c, r) * spacing_m``),
    the crudest hyper-symmetric world: 15 x 16 gives the paper's 240 nodes on 3.7 km."""
    if rows < 1 or cols < 1 or rows * cols < 2:
        raise GVGError(f"synthetic: lattice needs at least 2 nodes, got {rows} x {cols}")
    grid = nx.grid_2d_graph(rows, cols)
    graph = nx.MultiGraph()
    pos = {}
    for r, c in grid.nodes:
        graph.add_node(r * cols + c)
        pos[r * cols + c] = (c * spacing_m, r * spacing_m)
    for (r1, c1), (r2, c2) in grid.edges:
        graph.add_edge(r1 * cols + c1, r2 * cols + c2)
    return gvg_from_graph(graph, pos, clearance=0.1 * spacing_m)
