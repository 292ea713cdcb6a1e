"""A SLAM run drawn over its world: the estimated graph against the true GVG, the wrong
associations, and each node's uncertainty relative to the node it was reached from.

What a reader looks for first is whether the map is the world: the true GVG is drawn wide
and pale, the estimated graph (straight segments between node estimates) thin and dark on top
of it, a map edge with no true edge under it red, and each wrong association a red cross at
the map node it was put on with a dashed line to the node the robot truly was at.

The estimates are placed by the best rigid fit of the map nodes onto their true nodes (the
alignment of the node ATE), so that the graphs can be compared edge by edge; without an
evaluation they are drawn through the true start pose (the SLAM's map frame).

The ellipses are not the nodes' marginal covariances: after a long exploration those are
dominated by the global heading's uncertainty (a rotation of the whole map about its start,
hundreds of metres far from it) and hide the map. Each node's ellipse is the covariance of
its pose relative to the node it was first reached from (:func:`hsslam.geometry.
relative_covariance`), which leaves out what the two share; the full marginals are
:meth:`hsslam.backend.PoseGraph.marginal`'s and the covariance notebook's.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.patches import Ellipse

from hsslam.eval.metrics import place_xy, se2_alignment
from hsslam.geometry import relative_covariance
from hsslam.gvg.graph import GVG
from hsslam.plot.base import map_figure
from hsslam.world.grid import OccupancyGrid

if TYPE_CHECKING:
    from hsslam.eval.metrics import RunMetrics
    from hsslam.eval.report import RunReport
    from hsslam.robot.records import Phantom
    from hsslam.slam import HSSLAM

TRUE_COLOUR = "#9ecae1"
MAP_COLOUR = "0.1"
WRONG_COLOUR = "red"
ELLIPSE_COLOUR = "tab:purple"
WRONG_VERDICTS = ("false_match", "missed_match")


def ellipse_axes(cov_xy: np.ndarray, n_sigma: float) -> tuple[float, float, float]:
    """Full width, full height and angle (degrees) of the ``n_sigma`` ellipse of a 2x2
    covariance (metres squared)."""
    values, vectors = np.linalg.eigh(0.5 * (cov_xy + cov_xy.T))
    values = np.maximum(values, 0.0)
    angle = float(np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1])))
    return 2 * n_sigma * float(np.sqrt(values[1])), 2 * n_sigma * float(np.sqrt(values[0])), angle


def plot_run(
    grid: OccupancyGrid,
    gvg: GVG,
    slam: HSSLAM,
    start_pose: np.ndarray,
    path: str | Path,
    *,
    report: RunReport | None = None,
    metrics: RunMetrics | None = None,
    phantoms: Mapping[int, Phantom] | None = None,
    n_sigma: float = 2.0,
    dpi: int = 150,
) -> Path:
    """Write a PNG of a run (see the module docstring).

    With ``metrics`` (the run's evaluation against ``gvg``) the estimates are fitted onto the
    truth and wrong map edges and wrong associations are marked; without it the estimates
    are drawn through the true start pose ``start_pose`` (world ``x, y, theta``; the SLAM's
    map frame is the robot's start pose) and only the graphs are drawn. ``phantoms``: the
    places a perception fault made up (by negative id), where a wrong association's true
    place may be one. The title gives the run's figures when its ``report`` is passed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = map_figure(grid, faded=True, extra_height=1.3)
    handles = draw_run(
        ax, gvg, slam, start_pose, metrics=metrics, phantoms=phantoms, n_sigma=n_sigma
    )
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.07),
        ncol=2,
        fontsize=8,
        frameon=False,
    )
    ax.set_title(_title(report, n_sigma), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def draw_run(
    ax: Axes,
    gvg: GVG,
    slam: HSSLAM,
    start_pose: np.ndarray,
    *,
    metrics: RunMetrics | None = None,
    phantoms: Mapping[int, Phantom] | None = None,
    n_sigma: float = 2.0,
) -> list[Artist]:
    """Draw a run on ``ax`` (the layers of :func:`plot_run`); returns the legend handles."""
    _draw_truth(ax, gvg)
    corr = metrics.correspondence if metrics is not None else {}
    world, placed = place_estimates(slam.estimates(), corr, gvg, start_pose)
    _draw_map_graph(ax, world, slam.map_edges(), gvg, corr, placed)
    ellipses = _draw_relative_ellipses(ax, slam, world, n_sigma)
    if metrics is not None:
        _draw_wrong_associations(ax, world, slam, metrics, gvg, phantoms or {})
    handles, _ = ax.get_legend_handles_labels()
    return handles if ellipses is None else [*handles, ellipses]


def place_estimates(
    estimates: dict[int, np.ndarray],
    corr: dict[int, int],
    gvg: GVG,
    start_pose: np.ndarray,
) -> tuple[dict[int, np.ndarray], str]:
    """World poses ``(x, y, theta)`` of the map nodes, and how they were placed.

    ``estimates`` are map-frame poses, ``corr`` maps map nodes to true GVG nodes. With two
    or more corresponding nodes the poses are moved by the best rigid fit of those nodes onto
    their true nodes (the alignment of the node ATE); otherwise they are composed onto the
    true ``start_pose`` (world ``x, y, theta``), the map frame being the robot's start pose.
    """
    ids = [n for n in sorted(estimates) if n in corr and corr[n] in gvg.graph]
    if len(ids) >= 2:
        est = np.array([estimates[n][:2] for n in ids])
        rot, shift = se2_alignment(est, np.array([gvg.node(corr[n]).xy for n in ids]))
        turn = float(np.arctan2(rot[1, 0], rot[0, 0]))
        world = {n: np.array([*(rot @ p[:2] + shift), p[2] + turn]) for n, p in estimates.items()}
        return world, "rigidly fitted to the truth"
    origin = gtsam.Pose2(*np.asarray(start_pose, dtype=float))
    return {n: _to_world(origin, p) for n, p in estimates.items()}, "from the true start"


def _draw_truth(ax: Axes, gvg: GVG) -> None:
    label = f"true GVG ({len(gvg)} nodes, {len(gvg.edges)} edges)"
    lines = [e.polyline for e in gvg.edges]
    ax.add_collection(
        LineCollection(lines, colors=TRUE_COLOUR, linewidths=2.2, zorder=1, label=label)
    )
    xy = np.array([gvg.node(i).xy for i in gvg.node_ids]).reshape(-1, 2)
    ax.plot(xy[:, 0], xy[:, 1], ls="", marker="o", ms=4, color=TRUE_COLOUR, zorder=1)


def _draw_map_graph(
    ax: Axes,
    world: dict[int, np.ndarray],
    edges: Sequence[tuple[int, int]],
    gvg: GVG,
    corr: dict[int, int],
    placed: str,
) -> None:
    true_pairs = {tuple(sorted((e.u, e.v))) for e in gvg.edges}
    right, wrong = [], []
    for a, b in edges:
        if a == b or a not in world or b not in world:
            continue  # a self-loop has no straight segment to draw
        segment = [world[a][:2], world[b][:2]]
        known = a in corr and b in corr
        ok = not known or tuple(sorted((corr[a], corr[b]))) in true_pairs
        (right if ok else wrong).append(segment)
    label = f"estimated graph ({len(world)} nodes, {len(edges)} edges; {placed})"
    ax.add_collection(
        LineCollection(right, colors=MAP_COLOUR, linewidths=0.7, zorder=3, label=label)
    )
    if wrong:
        ax.add_collection(
            LineCollection(
                wrong,
                colors=WRONG_COLOUR,
                linewidths=1.2,
                zorder=4,
                label=f"map edges with no true edge ({len(wrong)})",
            )
        )
    xy = np.array([world[n][:2] for n in sorted(world)]).reshape(-1, 2)
    ax.plot(xy[:, 0], xy[:, 1], ls="", marker="o", ms=2.0, color=MAP_COLOUR, zorder=4)


def reached_from(visits: Sequence[Any]) -> dict[int, int]:
    """Map node -> the map node the robot came from when it first reached it (every node
    but the first one visited); ``visits`` in order, each with a ``node``."""
    parent: dict[int, int] = {}
    seen = {visits[0].node} if visits else set()
    for before, visit in pairwise(visits):
        if visit.node not in seen and before.node != visit.node:
            parent[visit.node] = before.node
        seen.add(visit.node)
    return parent


def relative_ellipses(
    slam: HSSLAM, poses: dict[int, np.ndarray], n_sigma: float
) -> list[tuple[np.ndarray, float, float, float]]:
    """The ``n_sigma`` ellipse of every map node (but the first) relative to the node it was
    first reached from: ``(centre, width, height, angle)`` in the frame of ``poses`` (map
    node -> ``(x, y, theta)``: the SLAM's map frame, or the world after a fit), metres and
    degrees; nodes missing from ``poses`` are left out (see the module docstring)."""
    graph = slam.graph
    children: dict[int, list[int]] = defaultdict(list)
    for node, parent in reached_from(slam.best.visits).items():
        if node in poses and parent in poses:
            children[parent].append(node)
    est = slam.estimates()
    out = []
    for parent, nodes in sorted(children.items()):
        joints = graph.joint_marginals(parent, nodes)
        for node in nodes:
            rel = relative_covariance(
                gtsam.Pose2(*est[parent]), gtsam.Pose2(*est[node]), joints[node]
            )
            # ``rel`` is in the node's frame: turn it with the node's heading in ``poses``.
            c, s = np.cos(poses[node][2]), np.sin(poses[node][2])
            rot = np.array([[c, -s], [s, c]])
            w, h, a = ellipse_axes(rot @ rel[:2, :2] @ rot.T, n_sigma)
            out.append((np.asarray(poses[node][:2], dtype=float), w, h, a))
    return out


def _draw_relative_ellipses(
    ax: Axes, slam: HSSLAM, world: dict[int, np.ndarray], n_sigma: float
) -> Ellipse | None:
    """Draw the relative ellipses; returns a legend proxy (a collection of ellipses has no
    legend handle of its own), ``None`` when there is none to draw."""
    ellipses = relative_ellipses(slam, world, n_sigma)
    centres = [e[0] for e in ellipses]
    widths = [e[1] for e in ellipses]
    heights = [e[2] for e in ellipses]
    angles = [e[3] for e in ellipses]
    if not centres:
        return None
    ax.add_collection(
        EllipseCollection(
            widths,
            heights,
            angles,
            units="xy",
            offsets=np.array(centres),
            offset_transform=ax.transData,
            facecolors="none",
            edgecolors=ELLIPSE_COLOUR,
            linewidths=0.6,
            zorder=5,
        )
    )
    return Ellipse(
        (0.0, 0.0),
        1.0,
        0.5,
        fill=False,
        edgecolor=ELLIPSE_COLOUR,
        label=f"{n_sigma:g}-sigma of each node relative to the node it\n"
        "was reached from (global heading left out)",
    )


def _draw_wrong_associations(
    ax: Axes,
    world: dict[int, np.ndarray],
    slam: HSSLAM,
    metrics: RunMetrics,
    gvg: GVG,
    phantoms: Mapping[int, Phantom],
) -> None:
    pairs = []
    for arrival, verdict, truth in zip(
        slam.arrivals, metrics.outcomes, metrics.true_nodes_of_arrivals, strict=False
    ):
        # (A true place that is a phantom the caller did not pass has nowhere to be drawn.)
        known = truth in gvg.graph or truth in phantoms
        if verdict in WRONG_VERDICTS and arrival.map_node in world and known:
            pairs.append((world[arrival.map_node][:2], place_xy(truth, gvg, phantoms)))
    if not pairs:
        return
    ax.add_collection(
        LineCollection(
            [list(p) for p in pairs],
            colors=WRONG_COLOUR,
            linewidths=0.9,
            linestyles="dashed",
            zorder=6,
        )
    )
    at = np.array([p[0] for p in pairs])
    ax.plot(
        at[:, 0],
        at[:, 1],
        ls="",
        marker="x",
        ms=7,
        mew=1.5,
        color=WRONG_COLOUR,
        zorder=7,
        label=f"wrong associations ({len(pairs)}): map node, dashed to the true node",
    )


def _to_world(origin: gtsam.Pose2, pose: np.ndarray) -> np.ndarray:
    p = origin.compose(gtsam.Pose2(*pose))
    return np.array([p.x(), p.y(), p.theta()])


def _title(report: RunReport | None, n_sigma: float) -> str:
    note = (
        f"ellipses: {n_sigma:g}-sigma position relative to the node each was reached from "
        "(the global heading's share left out)"
    )
    if report is None:
        return f"HS-SLAM run\n{note}"
    mapped = report.slam_report.mapped_nodes
    m = report.metrics
    if m is None:
        return (
            f"HS-SLAM: {mapped} nodes mapped, no ground truth (map frame "
            f"drawn from the start node, heading unknown)\n{note}"
        )
    return (
        f"HS-SLAM: {mapped} of {report.gvg_nodes} nodes mapped, "
        f"{100 * m.success_rate:.1f} % correct, map {'correct' if m.map_correct else 'WRONG'}\n"
        f"{note}"
    )
