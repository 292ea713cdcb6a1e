"""A SLAM run drawn over its world: the estimated nodes with covariance ellipses and the
robot's estimated trajectory, next to the true GVG."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np
from matplotlib.collections import EllipseCollection

from hsslam.gvg.graph import GVG
from hsslam.plot.base import map_figure
from hsslam.world.grid import OccupancyGrid

if TYPE_CHECKING:
    from hsslam.slam import HSSLAM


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
    summary: dict[str, Any] | None = None,
    n_sigma: float = 2.0,
    dpi: int = 150,
) -> Path:
    """Write a PNG of a run.

    The SLAM's map frame is the robot's start pose, so its estimates are drawn through the
    true start pose ``start_pose`` (world ``x, y, theta``): what is seen is the SLAM's own
    drift, not an after-the-fact fit. Ellipses are the nodes' ``n_sigma`` marginal position
    covariances rotated into the world.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = map_figure(grid)
    for edge in gvg.edges:
        ax.plot(edge.polyline[:, 0], edge.polyline[:, 1], color="0.6", lw=0.8, zorder=1)
    origin = gtsam.Pose2(*np.asarray(start_pose, dtype=float))
    est = slam.estimates()
    nodes = sorted(est)
    world = np.array([_to_world(origin, est[n]) for n in nodes]).reshape(-1, 3)
    traj = np.array([_to_world(origin, p) for p in slam.trajectory()]).reshape(-1, 3)
    if len(traj) > 1:
        ax.plot(
            traj[:, 0],
            traj[:, 1],
            color="tab:green",
            lw=0.6,
            alpha=0.6,
            zorder=2,
            label="estimated trajectory (node to node)",
        )
    widths, heights, angles = [], [], []
    for n, pose in zip(nodes, world, strict=True):
        cov = slam.graph.marginal(n)[:2, :2]
        c, s = np.cos(pose[2]), np.sin(pose[2])
        rot = np.array([[c, -s], [s, c]])
        w, h, a = ellipse_axes(rot @ cov @ rot.T, n_sigma)
        widths.append(w)
        heights.append(h)
        angles.append(a)
    if nodes:
        ax.add_collection(
            EllipseCollection(
                widths,
                heights,
                angles,
                units="xy",
                offsets=world[:, :2],
                offset_transform=ax.transData,
                facecolors="none",
                edgecolors="tab:red",
                linewidths=0.7,
                zorder=3,
            )
        )
        ax.plot(
            world[:, 0],
            world[:, 1],
            ls="",
            marker="o",
            ms=2.5,
            color="tab:red",
            zorder=4,
            label=f"estimated nodes ({len(nodes)}) with {n_sigma:g}-sigma ellipses",
        )
    gxy = np.array([gvg.node(i).xy for i in gvg.node_ids]).reshape(-1, 2)
    ax.plot(
        gxy[:, 0],
        gxy[:, 1],
        ls="",
        marker="+",
        ms=4,
        color="tab:blue",
        zorder=2,
        label=f"true GVG nodes ({len(gvg)})",
    )
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(_title(summary))
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path


def _to_world(origin: gtsam.Pose2, pose: np.ndarray) -> tuple[float, float, float]:
    p = origin.compose(gtsam.Pose2(*pose))
    return p.x(), p.y(), p.theta()


def _title(summary: dict[str, Any] | None) -> str:
    if not summary:
        return "HS-SLAM run"
    rate = summary.get("success_rate")
    rate_text = f"{100 * rate:.1f} %" if isinstance(rate, float) else "n/a"
    return (
        f"HS-SLAM: {summary.get('mapped_nodes')} of {summary.get('gvg_nodes')} nodes mapped, "
        f"{rate_text} correct, map {'correct' if summary.get('map_correct') else 'WRONG'}"
    )
