"""GVG extraction from an occupancy grid: :func:`extract_gvg`.

The pipeline (each step its own module):

1. :mod:`hsslam.gvg.raster`: pad the free mask with an obstacle border (the outside of the map
   is an obstacle, unknown cells too), feature transform, scikit-image skeleton, and per
   skeleton pixel its clearance and *separation angle* (how far apart, seen from the pixel, the
   nearest obstacle points around it lie).
2. Pixels with clearance below ``min_clearance`` are dropped (no passage that narrow).
3. :mod:`hsslam.gvg.pixelgraph`: junction clusters become nodes, the pixel paths between them
   edges.
4. :mod:`hsslam.gvg.prune`: a dead end keeps only its part, from its meet node on, that sees
   two distinct obstacles (separation angle >= ``min_angle``); dead ends that do not reach
   out of their junction go; degree-2 points dissolve; forks closer than their clearance
   merge into one meet node; repeated until stable (removing a spur can turn a junction into
   a pass-through point, whose merged edge can then be a spur).
5. The pixel chains become world-frame polylines (lightly smoothed) and the
   :class:`~hsslam.gvg.graph.GVG` is built.

Conventions
-----------
- Meet nodes have degree >= 3; boundary nodes degree 1 (the ends of dead ends).
- A cycle with no meet node on it (a ring corridor round one obstacle) keeps one node of type
  ``meet`` and degree 2 holding the cycle as a self-loop, placed at the cycle's point of
  largest clearance. It is the only kind of node of degree 2.
- A room (a free region with no obstacle inside) has no cycle; concave corners are not GVG
  edges (the two walls of a corner are one obstacle seen at 90 degrees), so a rectangular room
  gives one edge along its long axis between two boundary nodes that sit half the room's
  width from the end walls (a square room gives nothing).
- A meet node sits on the skeleton pixel of largest clearance in its junction; that is the
  true meet point for a crossing, and within a few cells of it for a T (whose meet point,
  equidistant to the far wall and the two corners, lies w/8 off the through corridor's
  centre line for corridors w wide, where a thinned skeleton puts the junction).
- Node ids are assigned in order of position (lowest y first, then lowest x).
- Clearances are distances to the nearest obstacle cell's edge, to about half a cell.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import networkx as nx
import numpy as np

from hsslam.errors import GVGError
from hsslam.gvg.graph import GVG, NodeType
from hsslam.gvg.pixelgraph import PixelGraph, trace_skeleton
from hsslam.gvg.prune import anchor_cycles, drop_isolated, keep_largest_component, prune
from hsslam.gvg.raster import skeleton_pixels
from hsslam.world.grid import OccupancyGrid

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class GVGParams:
    """Extraction parameters as used (metres and radians, after defaults were filled in)."""

    min_clearance: float
    min_angle: float
    min_branch_length: float
    spur_ratio: float
    merge_ratio: float
    smooth: int
    tangent_scale: float
    largest_only: bool


def extract_gvg(
    grid: OccupancyGrid,
    *,
    min_clearance: float | None = None,
    min_angle: float = np.deg2rad(120.0),
    min_branch_length: float | None = None,
    spur_ratio: float = 1.0,
    merge_ratio: float = 1.0,
    smooth: int = 5,
    tangent_scale: float = 1.5,
    largest_only: bool = True,
) -> GVG:
    """Extract the Generalized Voronoi Graph of the free space of ``grid``.

    Parameters
    ----------
    grid
        The world. Unknown cells and the outside of the grid count as obstacles.
    min_clearance
        Metres. Skeleton points closer than this to an obstacle are not part of the GVG (a
        passage narrower than twice this is closed). Default: 1.5 cells.
    min_angle
        Radians. A point is equidistant to two *distinct* obstacles when its nearest obstacle
        points lie at least this far apart in direction, seen from the point. Facing walls are
        at pi, a concave corner's bisector at pi/2, the ripples of a rough wall far below; the
        default (120 degrees) keeps corridors and drops corner bisectors and ripples. Only
        dead ends are cut by it (from the first run of three non-distinct pixels past half
        their meet node's clearance), so no through edge is ever broken.
    min_branch_length
        Metres. A dead end is kept only when it reaches at least this far beyond its meet
        node's clearance circle (``length - clearance(meet node)``). Default: 4 cells.
    spur_ratio
        ... and at least ``spur_ratio`` times its own end clearance beyond it, so that dents
        in a wall give no branch: with 1.0 an alcove is a dead end when it is at least as
        deep as it is wide.
    merge_ratio
        Two meet nodes joined by an edge shorter than ``merge_ratio`` times the smaller of
        their clearances (each lies in the other's clearance disc) are merged into one, at the
        point of largest clearance between them; a self-loop shorter than ``merge_ratio``
        times twice its node's clearance is dropped.
    smooth
        Moving-average window (points) applied to the polyline interiors to remove the
        staircase of the pixel chain (lengths of diagonal edges are otherwise ~5 % long);
        1 disables it.
    tangent_scale
        Passed to :class:`~hsslam.gvg.graph.GVG`: edge directions at a node are measured to
        the polyline point ``tangent_scale * clearance`` metres away.
    largest_only
        Keep only the connected component of largest total edge length (the free space a
        robot can reach; pockets of free cells inside scanned obstacles and beyond the outer
        wall are dropped). False keeps every component.

    Returns
    -------
    GVG
        Nodes carry ``xy`` (world metres), ``type`` and ``clearance`` (metres); edges carry
        ``polyline`` (world metres, from ``start``), ``clearance`` (metres per point) and
        ``start``. The graph attribute ``params`` holds the :class:`GVGParams` used.

    Raises
    ------
    GVGError
        When ``grid`` is not an OccupancyGrid, a parameter is out of range, or no GVG is
        left (no free space wide enough).
    """
    if not isinstance(grid, OccupancyGrid):
        # A bare array has no resolution or origin: the GVG's metres cannot be computed.
        raise GVGError(
            f"extract_gvg: argument 'grid': a {type(grid).__module__}.{type(grid).__name__}: "
            "must be an hsslam.world.OccupancyGrid (wrap a free-space mask with "
            "OccupancyGrid.from_free_mask(mask, resolution))"
        )
    params = _params(
        grid,
        min_clearance,
        min_angle,
        min_branch_length,
        spur_ratio,
        merge_ratio,
        smooth,
        tangent_scale,
        largest_only,
    )
    res = grid.resolution
    sk = skeleton_pixels(grid.free)
    keep = sk.clearance >= params.min_clearance / res
    g = trace_skeleton(sk.mask, sk.rc, keep, sk.clearance)
    distinct = sk.distinct(params.min_angle)
    prune(
        g,
        distinct,
        spur_ratio=params.spur_ratio,
        min_branch=params.min_branch_length / res,
        merge_ratio=params.merge_ratio,
    )
    drop_isolated(g)
    if params.largest_only:
        keep_largest_component(g)
    anchor_cycles(g)
    if not g.edges:
        raise GVGError(
            f"gvg: no GVG edge left in the {grid.shape[0]} x {grid.shape[1]} grid "
            f"(min_clearance {params.min_clearance:g} m); is there free space?"
        )
    graph = _to_networkx(g, grid, params)
    gvg = GVG(graph, tangent_scale=params.tangent_scale)
    logger.debug(
        "gvg of a %d x %d grid at %g m: %d nodes (%d meet), %d edges",
        grid.shape[0],
        grid.shape[1],
        res,
        len(gvg),
        len(gvg.meet_nodes),
        len(gvg.edges),
    )
    return gvg


def _params(
    grid: OccupancyGrid,
    min_clearance: float | None,
    min_angle: float,
    min_branch_length: float | None,
    spur_ratio: float,
    merge_ratio: float,
    smooth: int,
    tangent_scale: float,
    largest_only: bool,
) -> GVGParams:
    res = grid.resolution
    p = GVGParams(
        min_clearance=1.5 * res if min_clearance is None else float(min_clearance),
        min_angle=float(min_angle),
        min_branch_length=4.0 * res if min_branch_length is None else float(min_branch_length),
        spur_ratio=float(spur_ratio),
        merge_ratio=float(merge_ratio),
        smooth=int(smooth),
        tangent_scale=float(tangent_scale),
        largest_only=bool(largest_only),
    )
    checks = {
        "min_clearance": p.min_clearance >= 0,
        "min_angle": 0 < p.min_angle <= np.pi,
        "min_branch_length": p.min_branch_length >= 0,
        "spur_ratio": p.spur_ratio >= 0,
        "merge_ratio": p.merge_ratio >= 0,
        "smooth": p.smooth >= 1,
        "tangent_scale": p.tangent_scale > 0,
    }
    for name, ok in checks.items():
        value = getattr(p, name)
        if not (ok and np.isfinite(value)):
            raise GVGError(f"extract_gvg: parameter '{name}' out of range, got {value!r}")
    return p


def _smooth(xy: np.ndarray, window: int) -> np.ndarray:
    """Moving average of the interior points; the two ends stay where they are."""
    if window <= 1 or len(xy) <= 2:
        return xy
    half = min(window // 2, (len(xy) - 1) // 2)
    if half == 0:
        return xy
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    padded = np.concatenate([np.repeat(xy[:1], half, 0), xy, np.repeat(xy[-1:], half, 0)])
    out = np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in (0, 1)], axis=1)
    out[0], out[-1] = xy[0], xy[-1]
    return out


def _to_networkx(g: PixelGraph, grid: OccupancyGrid, params: GVGParams) -> nx.MultiGraph:
    res = grid.resolution
    # Padded cell (r, c) is grid cell (r - 1, c - 1).
    world = grid.index_to_world(g.rc - 1)
    order = sorted(g.node_pix, key=lambda n: (g.rc[g.node_pix[n], 0], g.rc[g.node_pix[n], 1]))
    new_id = {n: i for i, n in enumerate(order)}
    graph = nx.MultiGraph(params=params)
    for n in order:
        pix = g.node_pix[n]
        graph.add_node(
            new_id[n],
            xy=world[pix].copy(),
            type=NodeType.BOUNDARY if g.degree(n) == 1 else NodeType.MEET,
            clearance=float(g.clearance[pix] * res),
        )
    edges = []
    for e, (u, v, _) in g.edges.items():
        a, b = new_id[u], new_id[v]
        path = g.path(e) if a <= b else g.path(e)[::-1]
        edges.append((min(a, b), max(a, b), g.rc[path[1], 0] if len(path) > 2 else -1, e, path))
    edges.sort(key=lambda t: t[:3])
    for a, b, _, _, path in edges:
        poly = _smooth(world[path], params.smooth)
        graph.add_edge(a, b, polyline=poly, clearance=g.clearance[path] * res, start=a)
    return graph
