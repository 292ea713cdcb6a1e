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

Perception faults (:mod:`hsslam.robot.faults`, off by default) draw from streams of their own,
never from this generator, so a run without faults makes exactly these draws. The robot then
drives the world it perceives (:class:`~hsslam.robot.perceived.PerceivedWorld`): the GVG
with its spurious nodes and the false branches it has driven. What it senses goes into the
traversal record; what really happened (the meet nodes driven through, the stop's offset, the
misread branch, the cluttered beams, the phantom reached) into its truth.
"""

from __future__ import annotations

import numpy as np

from hsslam.errors import RobotError
from hsslam.gvg.graph import GVG
from hsslam.robot.covariance import odometry_covariance
from hsslam.robot.faults import (
    MAX_MISSED_CHAIN,
    DegreeError,
    FaultStreams,
    apply_clutter,
    draw_degree_error,
    draw_missed,
    draw_spurious,
    draw_stop_offset,
)
from hsslam.robot.kinematics import encoder_readings, integrate, wheels_along_polyline, wrap_angle
from hsslam.robot.params import RobotParams
from hsslam.robot.perceived import PerceivedWorld
from hsslam.robot.records import Observation, Scan, Traversal, TraversalTruth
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
        Seed of the run's random generator (an int, or a ``SeedSequence``); the faults'
        streams derive from it (:func:`hsslam.robot.faults.fault_seed`).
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
        self.fault_streams = FaultStreams(seed)
        self.perceived = PerceivedWorld(gvg, self._spurious())
        self._caster = RayCaster(world)
        self._node = int(node)
        xy = gvg.node(self._node).xy
        self._pose = np.array([xy[0], xy[1], 0.0])
        self._step = 0
        self._false_angle: float | None = None
        self._observation, self._order, _ = self._observe(None)

    def _spurious(self) -> list[tuple[int, float]]:
        """The spurious nodes' edges and places (drawn once, only when the fault is on)."""
        p = self.params.faults.spurious_nodes
        if p <= 0.0:
            return []
        lengths = np.array([e.length for e in self.gvg.edges])
        return draw_spurious(lengths, p, self.fault_streams["spurious_nodes"])

    # --- state -----------------------------------------------------------------------------
    @property
    def node(self) -> int:
        """The place the robot is at (ground truth): a GVG node id, or a phantom's negative
        id (:class:`~hsslam.robot.perceived.PerceivedWorld`)."""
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
        """The way behind index ``slot`` of the current observation: the GVG slot index at a
        GVG node (a false branch seen there: the index it gets when driven, one past the
        place's ways)."""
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
        """Take the edge at index ``slot`` of the current observation to the next place the
        robot stops at."""
        p = self.params
        from_slot = self.gvg_slot(slot)
        if from_slot == len(self.perceived.ways(self._node)):  # the false branch seen here
            assert self._false_angle is not None
            self.perceived.add_false_branch(self._node, self._false_angle)
        polyline, to_node, to_slot, passed = self._path(from_slot)
        start = self._pose
        offset = np.zeros(2)
        if p.faults.stop_jitter > 0.0:
            offset = draw_stop_offset(p.faults.stop_jitter, self.fault_streams["stop_jitter"])
            polyline = np.vstack([polyline[:-1], polyline[-1] + offset])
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
        from_node = self._node
        self._node, self._pose = to_node, end
        self._observation, self._order, error = self._observe(to_slot)
        truth = TraversalTruth(
            from_node=from_node,
            to_node=to_node,
            from_slot=from_slot,
            to_slot=to_slot,
            delta=relative_pose(start, end),
            start_pose=start.copy(),
            end_pose=end,
            wheels=np.stack([ds_r, ds_l], axis=1),
            passed=tuple(passed),
            stop_offset=(float(offset[0]), float(offset[1])),
            degree_error=error.change,
            clutter_beams=self._clutter_beams,
            phantom=self.perceived.phantoms.get(to_node),
        )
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

    def _path(self, way: int) -> tuple[np.ndarray, int, int, list[int]]:
        """The polyline (world metres) from the current place through ``way`` to where the
        robot stops, that place and its way of arrival, and the meet nodes driven through
        undetected on the way (``missed_nodes``)."""
        w = self.perceived.ways(self._node)[way]
        polyline, place, entry = w.polyline, w.to_place, w.to_way
        passed: list[int] = []
        p = self.params.faults.missed_nodes
        while (
            p > 0.0
            and len(passed) < MAX_MISSED_CHAIN
            and self.perceived.is_meet_node(place)
            and draw_missed(p, self.fault_streams["missed_nodes"])
        ):
            passed.append(place)
            tail = polyline[-1] - polyline[-2]
            heading = float(np.arctan2(tail[1], tail[0]))
            on = self.perceived.ways(place)[self.perceived.straightest(place, entry, heading)]
            polyline = np.vstack([polyline, on.polyline[1:]])
            place, entry = on.to_place, on.to_way
        return polyline, int(place), int(entry), passed

    def _observe(self, arrival_slot: int | None) -> tuple[Observation, np.ndarray, DegreeError]:
        """The observation at the current place (entered through way ``arrival_slot``; the
        start: ``None``, fault free), the way behind each of its edges, and the degree error
        made. Draws the edge-angle and range noise from the run's generator as a fault-free
        robot does, then the faults from their own streams."""
        p = self.params
        # A GVG node's ways leave at its slots' angles: the array GVGNode.edge_angles is.
        world_angles = np.array([w.angle for w in self.perceived.ways(self._node)])
        angles, order = observe_edges(world_angles, self._pose[2], p.angle_sigma, self.rng)
        scan = take_scan(self._caster, self._pose, p.n_beams, p.max_range, p.range_sigma, self.rng)
        error = DegreeError()
        self._clutter_beams = 0
        if arrival_slot is not None:
            error = self._degree_error(world_angles, arrival_slot)
            angles, order = self._misread(angles, order, error, len(world_angles))
            scan = self._clutter(scan)
        index = None if arrival_slot is None else int(np.flatnonzero(order == arrival_slot)[0])
        obs = Observation(
            degree=len(angles),
            node_type=self.perceived.node_type(self._node),
            edge_angles=angles,
            arrival_index=index,
            scan=scan,
        )
        return obs, order, error

    def _degree_error(self, world_angles: np.ndarray, arrival_slot: int) -> DegreeError:
        p = self.params.faults.degree_errors
        if p <= 0.0:
            return DegreeError()
        return draw_degree_error(world_angles, arrival_slot, p, self.fault_streams["degree_errors"])

    def _misread(
        self, angles: np.ndarray, order: np.ndarray, error: DegreeError, n_ways: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The observed edges with ``error`` applied: a hidden way removed, or a false branch
        (way index ``n_ways``, driven as a new way) inserted in counter-clockwise order."""
        self._false_angle = error.false_angle
        if error.hidden is not None:
            keep = order != error.hidden
            angles, order = angles[keep], order[keep]
        if error.false_angle is not None:
            rel = float(wrap_angle(error.false_angle - self._pose[2]))
            angles = np.append(angles, rel)
            order = np.append(order, n_ways)
            sort = np.argsort(angles, kind="stable")
            angles, order = angles[sort], order[sort]
        angles = np.asarray(angles, dtype=float)
        angles.setflags(write=False)
        return angles, order

    def _clutter(self, scan: Scan) -> Scan:
        p = self.params.faults.clutter
        if p <= 0.0:
            return scan
        ranges, self._clutter_beams = apply_clutter(
            scan.ranges, scan.max_range, p, self.fault_streams["clutter"]
        )
        return Scan(ranges, scan.angle_min, scan.angle_increment, scan.max_range)


def odometry_path(traversal: Traversal, wheelbase: float) -> np.ndarray:
    """The odometry path ``(N + 1, 3)`` of a traversal in its departure frame (metres,
    radians), re-integrated from its encoders with ``wheelbase``."""
    return integrate(traversal.encoders[:, 0], traversal.encoders[:, 1], wheelbase)
