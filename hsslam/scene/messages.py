"""hsslam's objects as Foxglove messages (the ``foxglove-sdk`` package's own schemas).

Each function builds one message of :mod:`foxglove.messages` from hsslam values; the
:mod:`hsslam.scene.writer` encodes them (protobuf) into the run log. Poses are planar
``(x, y, theta)`` (metres, radians) lifted to 3-D: ``z = 0`` and a rotation about +z. Scene
primitives sit a little above the grid (``z`` offsets below) so that they draw over it.

Importing this module needs ``foxglove-sdk`` (the ``foxglove`` extra).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from foxglove.messages import (
    Color,
    CylinderPrimitive,
    FrameTransform,
    Grid,
    KeyValuePair,
    LaserScan,
    LinePrimitive,
    LinePrimitiveLineType,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector2,
    Vector3,
)
from skimage.measure import approximate_polygon

from hsslam.gvg.graph import GVG
from hsslam.robot.records import Scan
from hsslam.world.grid import OccupancyGrid

#: A planar pose ``(x, y, theta)``, metres and radians.
XYT = Sequence[float] | np.ndarray

#: Colours (r, g, b), as in ``map.png`` (:mod:`hsslam.plot.run`).
TRUE_RGB = (0.62, 0.79, 0.88)
MAP_RGB = (0.1, 0.1, 0.1)
ELLIPSE_RGB = (0.58, 0.40, 0.74)

GVG_Z = 0.5  # metres above the grid
GRAPH_Z = 1.0
ELLIPSE_Z = 0.75
ELLIPSE_THICKNESS = 0.2  # metres: the ellipse is a flat cylinder


def timestamp(ns: int) -> Timestamp:
    """A Foxglove time stamp from integer nanoseconds."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def pose(xyt: XYT, z: float = 0.0) -> Pose:
    """A planar pose ``(x, y, theta)`` at height ``z``."""
    x, y, theta = (float(v) for v in xyt[:3])
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=_yaw(theta))


def _yaw(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def _colour(rgb: tuple[float, float, float], alpha: float = 1.0) -> Color:
    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def grid(world: OccupancyGrid, ns: int, frame: str) -> Grid:
    """The occupancy grid, one ``int8`` field ``occupancy`` per cell (0 free, 100 occupied,
    -1 unknown, as a ROS map), row 0 at the lowest y; ``pose`` is the grid's origin (the
    lower-left corner of cell (0, 0)) and the cells are ``resolution`` metres."""
    cols = world.shape[1]
    return Grid(
        timestamp=timestamp(ns),
        frame_id=frame,
        pose=pose(world.origin),
        column_count=cols,
        cell_size=Vector2(x=world.resolution, y=world.resolution),
        row_stride=cols,
        cell_stride=1,
        fields=[
            PackedElementField(name="occupancy", offset=0, type=PackedElementFieldNumericType.Int8)
        ],
        data=np.ascontiguousarray(world.cells, dtype=np.int8).tobytes(),
    )


def frame_transform(ns: int, parent: str, child: str, xyt: XYT) -> FrameTransform:
    """The pose ``xyt`` of frame ``child`` in frame ``parent``."""
    x, y, theta = (float(v) for v in xyt[:3])
    return FrameTransform(
        timestamp=timestamp(ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=x, y=y, z=0.0),
        rotation=_yaw(theta),
    )


def pose_in_frame(ns: int, frame: str, xyt: XYT) -> PoseInFrame:
    """A robot pose ``(x, y, theta)`` in ``frame``."""
    return PoseInFrame(timestamp=timestamp(ns), frame_id=frame, pose=pose(xyt))


def laser_scan(ns: int, frame: str, scan: Scan) -> LaserScan:
    """A range scan in the robot frame ``frame``; a beam with no return keeps its ``inf``."""
    n = len(scan.ranges)
    return LaserScan(
        timestamp=timestamp(ns),
        frame_id=frame,
        pose=pose((0.0, 0.0, 0.0)),
        start_angle=float(scan.angle_min),
        end_angle=float(scan.angle_min + max(n - 1, 0) * scan.angle_increment),
        ranges=[float(r) for r in scan.ranges],
    )


def _point(xy: Iterable[float], z: float) -> Point3:
    x, y = (float(v) for v in xy)
    return Point3(x=x, y=y, z=z)


def _spheres(xy: np.ndarray, diameter: float, z: float, rgb: tuple) -> list[SpherePrimitive]:
    size = Vector3(x=diameter, y=diameter, z=diameter)
    return [
        SpherePrimitive(pose=pose((x, y, 0.0), z), size=size, color=_colour(rgb)) for x, y in xy
    ]


def gvg_entity(gvg: GVG, ns: int, frame: str, tolerance: float, node_m: float) -> SceneEntity:
    """The true GVG: each edge's polyline simplified to within ``tolerance`` metres (a
    display, not the geometry) as a line strip, each node a sphere of ``node_m`` metres."""
    lines = [
        LinePrimitive(
            type=LinePrimitiveLineType.LineStrip,
            thickness=3.0,
            scale_invariant=True,
            points=[_point(p, GVG_Z) for p in approximate_polygon(e.polyline, tolerance)],
            color=_colour(TRUE_RGB),
        )
        for e in gvg.edges
    ]
    xy = np.array([gvg.node(i).xy for i in gvg.node_ids], dtype=float).reshape(-1, 2)
    return SceneEntity(
        timestamp=timestamp(ns),
        frame_id=frame,
        id="gvg",
        metadata=[
            KeyValuePair(key="nodes", value=str(len(gvg))),
            KeyValuePair(key="edges", value=str(len(gvg.edges))),
        ],
        lines=lines,
        spheres=_spheres(xy, node_m, GVG_Z, TRUE_RGB),
    )


def map_graph_entity(
    estimates: dict[int, np.ndarray],
    edges: Sequence[tuple[int, int]],
    ns: int,
    frame: str,
    node_m: float,
    metadata: dict[str, str],
) -> SceneEntity:
    """The SLAM's map graph in its map frame: straight segments between node estimates (one
    line list; a self-loop has none) and a sphere of ``node_m`` metres per node."""
    points = []
    for a, b in edges:
        if a != b and a in estimates and b in estimates:
            points += [_point(estimates[a][:2], GRAPH_Z), _point(estimates[b][:2], GRAPH_Z)]
    xy = np.array([estimates[n][:2] for n in sorted(estimates)], dtype=float).reshape(-1, 2)
    lines = [
        LinePrimitive(
            type=LinePrimitiveLineType.LineList,
            thickness=1.5,
            scale_invariant=True,
            points=points,
            color=_colour(MAP_RGB),
        )
    ]
    return SceneEntity(
        timestamp=timestamp(ns),
        frame_id=frame,
        id="map_graph",
        metadata=[KeyValuePair(key=k, value=v) for k, v in metadata.items()],
        lines=lines if points else [],
        spheres=_spheres(xy, node_m, GRAPH_Z, MAP_RGB),
    )


def ellipse_entity(
    ellipses: Sequence[tuple[np.ndarray, float, float, float]], ns: int, frame: str
) -> SceneEntity:
    """Ellipses ``(centre, width, height, angle in degrees)`` in ``frame`` as flat
    translucent cylinders (a cylinder whose bounding box is ``width x height`` has an
    elliptical section)."""
    cylinders = [
        CylinderPrimitive(
            pose=pose((c[0], c[1], math.radians(a)), ELLIPSE_Z),
            size=Vector3(x=max(w, 1e-3), y=max(h, 1e-3), z=ELLIPSE_THICKNESS),
            bottom_scale=1.0,
            top_scale=1.0,
            color=_colour(ELLIPSE_RGB, 0.35),
        )
        for c, w, h, a in ellipses
    ]
    return SceneEntity(timestamp=timestamp(ns), frame_id=frame, id="ellipses", cylinders=cylinders)


def scene_update(*entities: SceneEntity) -> SceneUpdate:
    """Entities that replace those of the same id (no deletions)."""
    return SceneUpdate(entities=list(entities))
