"""Writing a live run's Foxglove scene into its run log, beside the ``/hsslam/*`` records.

Topics, each with the schema of its Foxglove message type (protobuf):

- ``/scene/map`` (``foxglove.Grid``): the world's occupancy grid, once, at the start;
- ``/scene/gvg`` (``foxglove.SceneUpdate``): the true GVG, once, at the start;
- ``/scene/tf/map``, ``/scene/tf/robot_true``, ``/scene/tf/robot_est``
  (``foxglove.FrameTransform``): ``world -> map`` once, at the start; ``world ->
  robot_true`` and ``map -> robot_est`` at the start and at every arrival (a topic per
  frame, so that Foxglove, which on a seek restores the latest message of each topic, always
  has every frame);
- ``/scene/pose/true`` and ``/scene/pose/estimate`` (``foxglove.PoseInFrame``, frame
  ``world``): the robot's true and estimated pose, at the start and at every arrival;
- ``/scene/scan`` (``foxglove.LaserScan``, frame ``robot_true``): the scan taken there;
- ``/scene/graph`` (``foxglove.SceneUpdate``, frame ``map``): the SLAM's map graph
  (entity ``map_graph``) and its 2-sigma ellipses (entity ``ellipses``), at the start, every
  ``graph_every`` arrivals and at the end.

Frames: ``world`` is the grid's (metres); ``map`` is the SLAM's map frame, the robot's true
start pose in the world (the SLAM puts map node 0 at the origin, heading 0);
``robot_true`` is the robot's true pose, ``robot_est`` its estimate (the estimated pose of
the map node it is at, composed with its heading there). ``/scene/pose/estimate`` is that
estimate carried into ``world`` through ``map``, so that a Plot panel compares it with
``/scene/pose/true`` coordinate by coordinate.

Every message is stamped, as its log time and its ``timestamp``, with simulated time
(:class:`hsslam.scene.clock.SimClock`): at an arrival, the distance truly driven since the
start over the robot's speed, the time stamps of ``trajectory.tum``.

The map graph's ellipses are those of ``map.png`` (:func:`hsslam.plot.run.relative_ellipses`):
each node's position relative to the node it was first reached from, ``n_sigma`` sigma, from
the pose graph's joint marginals. The nodes' own marginals are left out as ``map.png`` leaves
them out: far from the start they are the global heading's uncertainty. The ellipses cost a joint-marginal query per parent node (0.13 s for the 248 nodes of the default world),
hence the update every ``graph_every`` arrivals rather than at each.
"""

from __future__ import annotations

import logging
from typing import Any

import gtsam
import numpy as np
from foxglove.messages import FrameTransform, Grid, LaserScan, PoseInFrame, SceneUpdate

from hsslam.errors import HSSLAMError, LogError
from hsslam.gvg.graph import GVG
from hsslam.logs import RunLogWriter
from hsslam.robot.records import Observation, Traversal
from hsslam.scene import messages as fx
from hsslam.scene.clock import SimClock
from hsslam.world.grid import OccupancyGrid

logger = logging.getLogger(__name__)

WORLD, MAP, ROBOT_TRUE, ROBOT_EST = "world", "map", "robot_true", "robot_est"

MAP_TOPIC = "/scene/map"
GVG_TOPIC = "/scene/gvg"
TF_MAP_TOPIC = "/scene/tf/map"
TF_TRUE_TOPIC = "/scene/tf/robot_true"
TF_EST_TOPIC = "/scene/tf/robot_est"
POSE_TRUE_TOPIC = "/scene/pose/true"
POSE_EST_TOPIC = "/scene/pose/estimate"
SCAN_TOPIC = "/scene/scan"
GRAPH_TOPIC = "/scene/graph"

#: Topic -> the Foxglove message type it carries (its schema is the type's own).
TOPICS: dict[str, Any] = {
    MAP_TOPIC: Grid,
    GVG_TOPIC: SceneUpdate,
    TF_MAP_TOPIC: FrameTransform,
    TF_TRUE_TOPIC: FrameTransform,
    TF_EST_TOPIC: FrameTransform,
    POSE_TRUE_TOPIC: PoseInFrame,
    POSE_EST_TOPIC: PoseInFrame,
    SCAN_TOPIC: LaserScan,
    GRAPH_TOPIC: SceneUpdate,
}

#: Default arrivals between two map-graph updates. On the default world (1048 arrivals) every
#: 25 gives 43 updates, 0.5 MB of run.mcap and 2.5 s of marginals; every 10, 1.2 MB and 6 s.
GRAPH_EVERY = 25


class SceneWriter:
    """A live run's Foxglove scene, written into ``log`` as the run goes.

    Call :meth:`start` after the start observation, register the writer as a SLAM observer
    (``slam.observers.append(scene)``: it is called after each arrival is processed) and call
    :meth:`finish` when the run ends. The log's clock must be ``clock``, advanced by each
    traversal's true length before it is logged.

    Parameters
    ----------
    log
        The run log to write into.
    clock
        The run's simulated clock.
    world, gvg
        The world's grid and the true GVG of the piece explored.
    slam
        The SLAM (:class:`hsslam.slam.HSSLAM`) whose map is drawn.
    graph_every
        Arrivals between two map-graph updates (>= 1).
    n_sigma
        Size of the ellipses.
    """

    def __init__(
        self,
        log: RunLogWriter,
        clock: SimClock,
        world: OccupancyGrid,
        gvg: GVG,
        slam: Any,
        *,
        graph_every: int = GRAPH_EVERY,
        n_sigma: float = 2.0,
    ) -> None:
        if graph_every < 1:
            raise LogError(f"scene: graph_every must be >= 1, got {graph_every}")
        self.log, self.clock, self.world, self.gvg, self.slam = log, clock, world, gvg, slam
        self.graph_every = graph_every
        self.n_sigma = n_sigma
        scale = gvg.median_edge_length() if gvg.edges else 10 * world.resolution
        self._node_m = 0.06 * scale
        self._origin = gtsam.Pose2()
        self._arrivals = 0
        self._graph_at = -1  # arrivals counted at the last map-graph update
        self._ellipse_failure_logged = False
        for topic, kind in TOPICS.items():
            schema = kind.get_schema()
            log.add_channel(topic, schema.name, schema.encoding, bytes(schema.data), "protobuf")

    def start(self, obs: Observation, true_pose: np.ndarray) -> None:
        """The world, the GVG, the map frame and the robot at the start (time 0);
        ``true_pose`` is the robot's true world pose ``(x, y, theta)``, the map frame."""
        ns = self.clock()
        self._origin = gtsam.Pose2(*np.asarray(true_pose, dtype=float))
        gvg = fx.gvg_entity(self.gvg, ns, WORLD, self.world.resolution, self._node_m)
        self.log.write_messages(
            [
                (MAP_TOPIC, fx.grid(self.world, ns, WORLD).encode()),
                (GVG_TOPIC, fx.scene_update(gvg).encode()),
                (TF_MAP_TOPIC, fx.frame_transform(ns, WORLD, MAP, true_pose).encode()),
                *self._robot(ns, true_pose, obs),
                self._graph(ns),
            ]
        )

    def __call__(self, traversal: Traversal, arrival: Any, decision: Any) -> None:
        """A SLAM observer: the robot at the arrival, and the map graph when due."""
        ns = self.clock()
        self._arrivals += 1
        truth = None if traversal.truth is None else traversal.truth.end_pose
        out = self._robot(ns, truth, traversal.arrival)
        if self._arrivals % self.graph_every == 0:
            out.append(self._graph(ns))
        self.log.write_messages(out)

    def finish(self) -> None:
        """The map graph as the run ends (unless the last arrival just wrote it)."""
        if self._graph_at != self._arrivals:
            self.log.write_messages([self._graph(self.clock())])

    def _robot(self, ns: int, true_pose: Any, obs: Observation) -> list[tuple[str, bytes]]:
        visit = self.slam.best.visits[-1]
        node = self.slam.graph.estimate(visit.node)  # one node: not the whole graph's estimate
        est = node.compose(gtsam.Pose2(0.0, 0.0, visit.heading))
        in_world = self._origin.compose(est)
        est_xyt = (est.x(), est.y(), est.theta())
        out = [
            (TF_EST_TOPIC, fx.frame_transform(ns, MAP, ROBOT_EST, est_xyt).encode()),
            (POSE_EST_TOPIC, fx.pose_in_frame(ns, WORLD, _xyt(in_world)).encode()),
        ]
        if true_pose is not None:  # a live run always knows the truth; kept optional
            out += [
                (TF_TRUE_TOPIC, fx.frame_transform(ns, WORLD, ROBOT_TRUE, true_pose).encode()),
                (POSE_TRUE_TOPIC, fx.pose_in_frame(ns, WORLD, true_pose).encode()),
                (SCAN_TOPIC, fx.laser_scan(ns, ROBOT_TRUE, obs.scan).encode()),
            ]
        return out

    def _graph(self, ns: int) -> tuple[str, bytes]:
        self._graph_at = self._arrivals
        slam = self.slam
        est = slam.estimates()
        edges = slam.map_edges()
        meta = {
            "arrivals": str(self._arrivals),
            "nodes": str(len(est)),
            "edges": str(len(edges)),
            "open_nodes": str(slam.belief.n_open()),
        }
        graph = fx.map_graph_entity(est, edges, ns, MAP, self._node_m, meta)
        ellipses = fx.ellipse_entity(self._ellipses(est), ns, MAP)
        return GRAPH_TOPIC, fx.scene_update(graph, ellipses).encode()

    def _ellipses(self, est: dict[int, np.ndarray]) -> list:
        from hsslam.plot.run import relative_ellipses  # matplotlib: the run draws map.png anyway

        try:
            return relative_ellipses(self.slam, est, self.n_sigma)
        except HSSLAMError as exc:  # a singular graph after a failed step: draw no ellipses
            if not self._ellipse_failure_logged:
                logger.warning("scene: no ellipses at arrival %d: %s", self._arrivals, exc)
                self._ellipse_failure_logged = True
            return []


def _xyt(p: gtsam.Pose2) -> tuple[float, float, float]:
    return p.x(), p.y(), p.theta()
