"""The skeleton as a mutable graph of pixel chains, and its construction from a skeleton mask.

A :class:`PixelGraph` has nodes (each sitting on one skeleton pixel) and edges (an ordered
chain of skeleton pixels from ``u`` to ``v``, the node pixels excluded). Pixel ids index the
arrays of :class:`hsslam.gvg.raster.SkeletonPixels`. It is the working form for pruning; the
final :class:`hsslam.gvg.graph.GVG` is made from it once.

Construction (:func:`trace_skeleton`) is vectorised: pixels with three or more skeleton
neighbours are junction pixels, grouped into clusters (one node each, at the cluster pixel of
largest clearance); the other pixels form simple paths and cycles, ordered all at once by one
depth-first search from a virtual root joined to one end of every path (a depth-first order of
a chain is the chain).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, depth_first_order

_OFFSETS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


@dataclass
class PixelGraph:
    """Nodes on pixels and edges as pixel chains (mutable; see the module docstring).

    Attributes
    ----------
    rc
        ``(P, 2)`` pixel coordinates (padded cells).
    clearance
        ``(P,)`` clearance in cells.
    node_pix
        Node id -> pixel id of the node.
    edges
        Edge id -> ``(u, v, chain)``; ``chain`` holds the pixel ids strictly between the nodes.
    inc
        Node id -> ids of incident edges (a self-loop appears once).
    """

    rc: np.ndarray
    clearance: np.ndarray
    node_pix: dict[int, int] = field(default_factory=dict)
    edges: dict[int, tuple[int, int, np.ndarray]] = field(default_factory=dict)
    inc: dict[int, set[int]] = field(default_factory=dict)
    _next_node: int = 0
    _next_edge: int = 0
    _length: dict[int, float] = field(default_factory=dict)

    # --- nodes and edges ------------------------------------------------------------------
    def add_node(self, pix: int) -> int:
        n = self._next_node
        self._next_node += 1
        self.node_pix[n] = int(pix)
        self.inc[n] = set()
        return n

    def remove_node(self, n: int) -> None:
        for e in list(self.inc[n]):
            self.remove_edge(e)
        del self.node_pix[n], self.inc[n]

    def add_edge(self, u: int, v: int, chain: np.ndarray) -> int:
        e = self._next_edge
        self._next_edge += 1
        self.edges[e] = (u, v, np.asarray(chain, dtype=np.int64))
        self.inc[u].add(e)
        self.inc[v].add(e)
        return e

    def remove_edge(self, e: int) -> None:
        u, v, _ = self.edges.pop(e)
        self._length.pop(e, None)
        self.inc[u].discard(e)
        self.inc[v].discard(e)

    def degree(self, n: int) -> int:
        """Edge ends at ``n`` (a self-loop counts twice)."""
        return sum(2 if self.edges[e][0] == self.edges[e][1] else 1 for e in self.inc[n])

    def move_node(self, n: int, pix: int) -> None:
        self.node_pix[n] = int(pix)
        for e in self.inc[n]:
            self._length.pop(e, None)

    # --- geometry -------------------------------------------------------------------------
    def path(self, e: int, start: int | None = None) -> np.ndarray:
        """Pixel ids of edge ``e`` including both node pixels, from ``start`` (default ``u``)."""
        u, v, chain = self.edges[e]
        p = np.concatenate([[self.node_pix[u]], chain, [self.node_pix[v]]]).astype(np.int64)
        return p[::-1] if start is not None and start != u else p

    def length(self, e: int) -> float:
        """Length of edge ``e`` in cells (polyline through its pixel centres)."""
        if e not in self._length:
            xy = self.rc[self.path(e)].astype(float)
            self._length[e] = float(np.hypot(*np.diff(xy, axis=0).T).sum())
        return self._length[e]

    def node_clearance(self, n: int) -> float:
        return float(self.clearance[self.node_pix[n]])

    def other(self, e: int, n: int) -> int:
        u, v, _ = self.edges[e]
        return v if u == n else u


def trace_skeleton(
    mask: np.ndarray, rc: np.ndarray, keep: np.ndarray, clearance: np.ndarray
) -> PixelGraph:
    """Build a :class:`PixelGraph` from the kept skeleton pixels.

    Parameters
    ----------
    mask
        Padded image shape donor (only its shape is used).
    rc
        ``(P, 2)`` padded coordinates of all skeleton pixels.
    keep
        ``(P,)`` bool: which pixels take part (the others are treated as background).
    clearance
        ``(P,)`` clearance in cells (picks the node pixel of a junction cluster).
    """
    g = PixelGraph(rc, clearance)
    ids = np.flatnonzero(keep)
    if ids.size == 0:
        return g
    index = np.full(mask.shape, -1, dtype=np.int64)
    index[rc[ids, 0], rc[ids, 1]] = ids
    nbr = index[rc[ids, 0][:, None] + _OFFSETS[:, 0], rc[ids, 1][:, None] + _OFFSETS[:, 1]]
    deg = np.zeros(len(rc), dtype=np.int64)
    deg[ids] = (nbr >= 0).sum(axis=1)
    nbrs = np.full((len(rc), 8), -1, dtype=np.int64)
    nbrs[ids] = nbr
    junction = keep & (deg >= 3)
    chainpix = keep & (deg >= 1) & ~junction

    cluster_node = _junction_nodes(g, nbrs, junction, clearance)
    _chains(g, nbrs, chainpix, junction, cluster_node)
    return g


def _pairs(nbrs: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Adjacent pixel pairs (p, q) with ``a[p]`` and ``b[q]``."""
    p = np.repeat(np.flatnonzero(a), 8)
    q = nbrs[a].ravel()
    ok = q >= 0
    p, q = p[ok], q[ok]
    ok = b[q]
    return p[ok], q[ok]


def _junction_nodes(
    g: PixelGraph, nbrs: np.ndarray, junction: np.ndarray, clearance: np.ndarray
) -> np.ndarray:
    """One node per 8-connected cluster of junction pixels; returns pixel -> node id (or -1)."""
    n = len(junction)
    cluster_node = np.full(n, -1, dtype=np.int64)
    jid = np.flatnonzero(junction)
    if jid.size == 0:
        return cluster_node
    p, q = _pairs(nbrs, junction, junction)
    adj = csr_matrix((np.ones(len(p)), (p, q)), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    lab = labels[jid]
    # The node pixel: largest clearance in the cluster (the meet point is a clearance maximum).
    order = np.lexsort((-clearance[jid], lab))
    first = np.ones(len(order), dtype=bool)
    first[1:] = lab[order][1:] != lab[order][:-1]
    reps = jid[order][first]
    node_of_label = {}
    for pix in reps:
        node_of_label[labels[pix]] = g.add_node(pix)
    cluster_node[jid] = [node_of_label[v] for v in lab]
    return cluster_node


def _chains(
    g: PixelGraph,
    nbrs: np.ndarray,
    chainpix: np.ndarray,
    junction: np.ndarray,
    cluster_node: np.ndarray,
) -> None:
    """Order the non-junction pixels into chains and add them as edges."""
    n = len(chainpix)
    cid = np.flatnonzero(chainpix)
    if cid.size == 0:
        return
    p, q = _pairs(nbrs, chainpix, chainpix)
    adj = csr_matrix((np.ones(len(p)), (p, q)), shape=(n + 1, n + 1))
    _, labels = connected_components(adj, directed=False)
    rdeg = np.asarray(adj.sum(axis=1)).ravel().astype(np.int64)
    lab = labels[cid]
    order = np.lexsort((rdeg[cid], lab))
    first = np.ones(len(order), dtype=bool)
    first[1:] = lab[order][1:] != lab[order][:-1]
    starts = cid[order][first]
    root = n
    rows = np.concatenate([p, np.full(len(starts), root)])
    cols = np.concatenate([q, starts])
    tree = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n + 1, n + 1))
    seq, pred = depth_first_order(tree, root, directed=True, return_predecessors=True)
    seq = seq[1:]
    cuts = np.flatnonzero(pred[seq] == root)
    bounds = np.append(cuts, len(seq))

    def end_nodes(pix: int) -> list[int]:
        nb = nbrs[pix]
        nb = nb[nb >= 0]
        return sorted({int(cluster_node[x]) for x in nb if junction[x]})

    for a, b in itertools.pairwise(bounds):
        chain = seq[a:b]
        head, tail = int(chain[0]), int(chain[-1])
        if len(chain) >= 3 and rdeg[head] == 2:
            # A cycle with no junction on it: one anchor node holds it as a self-loop.
            node = g.add_node(head)
            g.add_edge(node, node, chain[1:])
            continue
        if len(chain) == 1:
            ends = end_nodes(head)
            if len(ends) == 2:
                g.add_edge(ends[0], ends[1], chain)
            elif len(ends) == 1 and rdeg[head] == 0 and len(nbrs[head][nbrs[head] >= 0]) == 1:
                g.add_edge(ends[0], g.add_node(head), chain[:0])
            continue
        hn, tn = end_nodes(head), end_nodes(tail)
        inner = chain
        if hn:
            u = hn[0]
        else:
            u = g.add_node(head)
            inner = inner[1:]
        if tn:
            v = tn[0]
        else:
            v = g.add_node(tail)
            inner = inner[:-1]
        g.add_edge(u, v, inner)
