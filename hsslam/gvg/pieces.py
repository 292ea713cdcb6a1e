"""The connected pieces of a GVG and the one a robot explores.

A real building map often holds closed rooms, a stairwell or a courtyard whose GVG is a
separate piece; a robot maps only the piece it stands in. A *piece* here is a connected
component with at least one meet node: a lone segment between two boundary nodes (a closed
pocket) has no junction to associate and is never a piece. Pieces are ranked largest first
(most nodes; ties by lowest node id), so rank 0 is the default piece.

:func:`select_piece` picks the piece that holds the start (a point in world metres, or by
default the largest piece) and returns it as a :class:`GVG` of its own, node ids kept, so the
simulator, the metrics and the plots see only what the robot can reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import networkx as nx
import numpy as np

from hsslam.errors import GVGError, WorldError
from hsslam.gvg.graph import GVG
from hsslam.world.grid import OccupancyGrid

#: A start point farther than this many median edge lengths from every node is not near
#: the GVG.
START_REACH_EDGES = 3.0


@dataclass(frozen=True)
class Piece:
    """The piece of a GVG a run explores.

    Attributes
    ----------
    gvg
        The piece as a GVG of its own (node ids those of the whole GVG).
    start_node
        The GVG node the robot starts at: the node nearest the requested start, or the
        piece's lowest id.
    rank
        The piece's place among the pieces, largest first (0: the largest).
    pieces
        How many pieces (components with a meet node) the whole GVG has.
    left_out
        Nodes of the whole GVG outside this piece (other pieces and lone segments).
    start_xy
        The requested start point (world metres), ``None`` for the default.
    """

    gvg: GVG
    start_node: int
    rank: int
    pieces: int
    left_out: int
    start_xy: tuple[float, float] | None = None

    def summary(self) -> dict[str, Any]:
        """The JSON entry ``world.piece`` of a run summary."""
        return {
            "rank": self.rank,
            "pieces": self.pieces,
            "nodes": len(self.gvg),
            "edges": len(self.gvg.edges),
            "left_out_nodes": self.left_out,
            "start_node": self.start_node,
            "start_xy": None if self.start_xy is None else list(self.start_xy),
        }


def pieces(gvg: GVG) -> list[frozenset[int]]:
    """Connected components of ``gvg`` with a meet node (degree >= 3), largest first (ties:
    the one with the lowest node id first)."""
    found = [
        frozenset(c)
        for c in nx.connected_components(gvg.graph)
        if any(gvg.node(n).degree >= 3 for n in c)
    ]
    return sorted(found, key=lambda c: (-len(c), min(c)))


def nearest_node(gvg: GVG, nodes: frozenset[int] | set[int], xy: np.ndarray) -> tuple[int, float]:
    """The node of ``nodes`` nearest the world point ``xy`` (metres), and its distance
    (metres); ties go to the lowest id."""
    ids = sorted(nodes)
    pts = np.array([gvg.node(i).xy for i in ids])
    dist = np.hypot(pts[:, 0] - xy[0], pts[:, 1] - xy[1])
    k = int(np.argmin(dist))
    return ids[k], float(dist[k])


def select_piece(
    grid: OccupancyGrid,
    gvg: GVG,
    start: tuple[float, float] | None = None,
    *,
    name: str = "world",
) -> Piece:
    """The piece of ``gvg`` holding ``start``, or the largest piece.

    Parameters
    ----------
    grid
        The world the GVG was extracted from (``start`` must lie on it).
    gvg
        The whole GVG, every piece and lone segment.
    start
        A point in world metres: the run starts at the meet or boundary node nearest to it
        (over all pieces) and explores that node's piece. ``None``: the largest piece, from
        its lowest node id.
    name
        How error messages name the world.

    Raises
    ------
    GVGError
        The GVG has no piece (no meet node).
    WorldError
        ``start`` is not finite, lies outside the map, or is farther than
        :data:`START_REACH_EDGES` median edge lengths from every node of a piece.
    """
    found = pieces(gvg)
    if not found or not gvg.edges:
        raise GVGError(f"{name}: the GVG is empty (no junction of corridors wide enough to follow)")
    if start is None:
        rank, node, xy = 0, min(found[0]), None
    else:
        xy = _check_start(grid, start, name)
        node, dist = nearest_node(gvg, frozenset().union(*found), np.array(xy))
        reach = START_REACH_EDGES * _median_edge(gvg, found)
        if dist > reach:
            raise WorldError(
                f"{name}: 'start' ({xy[0]:g}, {xy[1]:g}) m is {dist:.1f} m from the nearest GVG "
                f"node ({node}), farther than {START_REACH_EDGES:g} median edge lengths "
                f"({reach:.1f} m): choose a point in a corridor"
            )
        rank = next(k for k, c in enumerate(found) if node in c)
    chosen = found[rank]
    piece = gvg if len(chosen) == len(gvg) else _subgvg(gvg, chosen)
    return Piece(piece, node, rank, len(found), len(gvg) - len(chosen), xy)


def _check_start(grid: OccupancyGrid, start: tuple[float, float], name: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in start)
    except (TypeError, ValueError):
        raise WorldError(
            f"{name}: 'start' must be two numbers (x, y) in metres, got {start!r}"
        ) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise WorldError(f"{name}: 'start' must be finite, got ({x:g}, {y:g})")
    if not bool(grid.inside(grid.world_to_index(np.array([x, y])))):
        rows, cols = grid.shape
        corners = grid.cell_to_world(np.array([[0, 0], [0, cols], [rows, cols], [rows, 0]]))
        (x0, y0), (x1, y1) = corners.min(axis=0), corners.max(axis=0)
        raise WorldError(
            f"{name}: 'start' ({x:g}, {y:g}) m is outside the map (x {x0:g} to {x1:g} m, "
            f"y {y0:g} to {y1:g} m)"
        )
    return x, y


def _median_edge(gvg: GVG, found: list[frozenset[int]]) -> float:
    inside = frozenset().union(*found)
    return float(np.median([e.length for e in gvg.edges if e.u in inside]))


def _subgvg(gvg: GVG, nodes: frozenset[int]) -> GVG:
    return GVG(gvg.graph.subgraph(nodes).copy(), tangent_scale=gvg.tangent_scale)
