"""The simulator: a differential-drive robot that drives GVG edges from node to node.

At a node the robot observes (edge directions relative to its heading, degree, type, a range
scan). Told to take the edge at index ``slot`` of that observation, it turns in place onto the
edge and follows its polyline exactly (GVG edge following is sensor based, so the true path is
the edge). The true wheel distances of every small step (the turn included) go through the
robot's true systematic error and the Chong-Kleeman random error to become encoder readings;
the odometry integrates these with the *nominal* wheelbase.

Determinism: one ``numpy.random.Generator`` made from ``seed``. Order of draws: at
construction the start observation (edge-angle noise: ``degree`` normals, then range noise:
``n_beams`` normals); then for each traversal the encoder noise (``2 x N`` normals, right row
first), then the arrival observation (edge angles, then ranges). :meth:`Simulator.observe`
draws nothing, so the same seed and the same slot choices give the same run bit for bit.
"""

from __future__ import annotations

import numpy as np

from hsslam.errors import RobotError
from hsslam.gvg.graph import GVG
from hsslam.robot.covariance import odometry_covariance
from hsslam.robot.kinematics import encoder_readings, integrate, wheels_along_polyline, wrap_angle
from hsslam.robot.params import RobotParams
from hsslam.robot.records import Observation, Traversal, TraversalTruth
from hsslam.robot.sensor import RayCaster, observe_edges, take_scan
from hsslam.world.grid import OccupancyGrid


def relative_pose(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Pose ``end`` expressed in the frame of pose ``start`` (both world ``(x, y, theta)``),
    heading wrapped."""
    c, s = np.cos(start[2]), np.sin(start[2])
    dx, dy = end[0] - start[0], end[1] - start[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(end[2] - start[2]))])


class Simulator:
    """Drive a robot over the GVG of a world.

    Parameters
    ----------
    world
        The occupancy grid (ray casting).
    gvg
        The world's GVG (the paths and the node signatures).
    params
        The robot, its true systematic error and its random-error coefficients.
    seed
        Seed of the run's one random generator (an int, or a ``SeedSequence``).
    start_node
        GVG node id to start at (default: the lowest id); the robot starts facing world
        heading 0.
    """

    def __init__(
        self,
        world: OccupancyGrid,
        gvg: GVG,
        params: RobotParams,
        seed: int | np.random.SeedSequence = 0,
        start_node: int | None = None,
    ) -> None:
        if not isinstance(params, RobotParams):
            raise RobotError(
                f"simulator: 'params' must be RobotParams, got {type(params).__name__}"
            )
        if len(gvg) == 0:
            raise RobotError("simulator: the GVG has no nodes")
        node = gvg.node_ids[0] if start_node is None else start_node
        if node not in gvg.node_ids:
            raise RobotError(f"simulator: 'start_node' {start_node!r} is not a GVG node")
        self.world = world
        self.gvg = gvg
        self.params = params
        self.rng = np.random.default_rng(seed)
        self._caster = RayCaster(world)
        self._node = int(node)
        xy = gvg.node(self._node).xy
        self._pose = np.array([xy[0], xy[1], 0.0])
        self._step = 0
        self._observation, self._order = self._observe(None)

    # --- state -----------------------------------------------------------------------------
    @property
    def node(self) -> int:
        """True GVG node id the robot is at (ground truth)."""
        return self._node

    @property
    def pose(self) -> np.ndarray:
        """True world pose ``(x, y, theta)`` (ground truth)."""
        return self._pose.copy()

    @property
    def steps(self) -> int:
        """Number of traversals driven."""
        return self._step

    def observe(self) -> Observation:
        """The observation at the current node (made on arrival; draws nothing)."""
        return self._observation

    def gvg_slot(self, slot: int) -> int:
        """The GVG slot index behind index ``slot`` of the current observation."""
        degree = self._observation.degree
        if isinstance(slot, bool) or not isinstance(slot, int | np.integer):
            raise RobotError(f"simulator: 'slot' must be an integer, got {slot!r}")
        if not 0 <= slot < degree:
            raise RobotError(
                f"simulator: 'slot' {slot} is not an edge of node {self._node} (degree {degree})"
            )
        return int(self._order[int(slot)])

    # --- driving -------------------------------------------------------------------------
    def traverse(self, slot: int) -> Traversal:
        """Take the edge at index ``slot`` of the current observation to the next node."""
        p = self.params
        from_slot = self.gvg_slot(slot)
        polyline, arrival = self.gvg.follow(self._node, from_slot)
        start = self._pose
        if np.hypot(*(polyline[0] - start[:2])) > 1e-9:
            polyline = np.vstack([start[:2], polyline])
        actual_b = p.wheelbase * p.systematic.E_b
        ds_r, ds_l, true_poses = wheels_along_polyline(polyline, actual_b, start[2], p.step)
        m_r, m_l = encoder_readings(ds_r, ds_l, p.systematic, p.k_r, p.k_l, self.rng)
        odometry, covariance = odometry_covariance(
            m_r, m_l, p.wheelbase, p.k_r, p.k_l, p.second_order, p.cov_floor
        )
        end = true_poses[-1].copy()
        end[2] = float(wrap_angle(end[2]))
        truth = TraversalTruth(
            from_node=self._node,
            to_node=int(arrival.node),
            from_slot=from_slot,
            to_slot=int(arrival.index),
            delta=relative_pose(start, end),
            start_pose=start.copy(),
            end_pose=end,
            wheels=np.stack([ds_r, ds_l], axis=1),
        )
        self._node, self._pose = int(arrival.node), end
        self._observation, self._order = self._observe(int(arrival.index))
        traversal = Traversal(
            step=self._step,
            slot=int(slot),
            odometry=odometry,
            covariance=covariance,
            encoders=np.stack([m_r, m_l], axis=1),
            length=float(np.abs(0.5 * (m_r + m_l)).sum()),
            arrival=self._observation,
            truth=truth,
        )
        self._step += 1
        return traversal

    def _observe(self, arrival_slot: int | None) -> tuple[Observation, np.ndarray]:
        p = self.params
        node = self.gvg.node(self._node)
        angles, order = observe_edges(node.edge_angles, self._pose[2], p.angle_sigma, self.rng)
        scan = take_scan(self._caster, self._pose, p.n_beams, p.max_range, p.range_sigma, self.rng)
        index = None if arrival_slot is None else int(np.flatnonzero(order == arrival_slot)[0])
        obs = Observation(
            degree=node.degree,
            node_type=str(node.type.value),
            edge_angles=angles,
            arrival_index=index,
            scan=scan,
        )
        return obs, order


def odometry_path(traversal: Traversal, wheelbase: float) -> np.ndarray:
    """The odometry path ``(N + 1, 3)`` of a traversal in its departure frame (metres,
    radians), re-integrated from its encoders with ``wheelbase``."""
    return integrate(traversal.encoders[:, 0], traversal.encoders[:, 1], wheelbase)
