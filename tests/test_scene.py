"""The Foxglove scene in a live run's run.mcap: every message decoded with the schema stored
in the file, simulated time stamps, the world's grid, and readers that ignore the scene."""

from __future__ import annotations

import logging
import math
import sys

import numpy as np
import pytest

pytest.importorskip("foxglove")  # the foxglove extra (in the test extra)

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader

from hsslam.errors import LogError
from hsslam.logs import RunLogWriter, read_run_log
from hsslam.pipeline import WorldSpec, pose_times, replay, run
from hsslam.plot.run import relative_ellipses
from hsslam.scene import SimClock
from hsslam.scene.writer import GRAPH_EVERY, TOPICS

from .helpers import ROOT

MAP = ROOT / "data" / "small_world" / "map.yaml"

SCHEMAS = {
    "/scene/map": "foxglove.Grid",
    "/scene/gvg": "foxglove.SceneUpdate",
    "/scene/tf/map": "foxglove.FrameTransform",
    "/scene/tf/robot_true": "foxglove.FrameTransform",
    "/scene/tf/robot_est": "foxglove.FrameTransform",
    "/scene/pose/true": "foxglove.PoseInFrame",
    "/scene/pose/estimate": "foxglove.PoseInFrame",
    "/scene/scan": "foxglove.LaserScan",
    "/scene/graph": "foxglove.SceneUpdate",
}


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("run")
    result = run(WorldSpec(map=MAP), uncertainty=0.2, seed=0, out=out, progress=False)
    return result, out, _read(out / "run.mcap")


def _read(path):
    """Every message in file order: ``(schema, channel, message)``."""
    with open(path, "rb") as f:
        return list(make_reader(f).iter_messages(log_time_order=False))


def _message_class(schema) -> type[Message]:
    """The protobuf class of a schema record, built from its own file descriptor set."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for file in fds.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def _no_unknown_fields(msg: Message) -> bool:
    if len(UnknownFieldSet(msg)):
        return False
    for field, value in msg.ListFields():
        if field.message_type is None:
            continue
        # protobuf >= 6 has ``is_repeated``; older ones only ``label``.
        repeated = getattr(field, "is_repeated", None)
        if repeated is None:
            repeated = field.label == field.LABEL_REPEATED
        values = value if repeated else [value]
        if not all(_no_unknown_fields(v) for v in values):
            return False
    return True


def _decoded(messages, topic: str | None = None) -> list[tuple[int, Message]]:
    """``(log_time, decoded)`` of the scene messages (of ``topic``)."""
    classes: dict[int, type[Message]] = {}
    out = []
    for schema, channel, m in messages:
        if channel.topic.startswith("/hsslam/") or (topic and channel.topic != topic):
            continue
        cls = classes.setdefault(schema.id, _message_class(schema))
        out.append((m.log_time, cls.FromString(m.data)))
    return out


def _ns(stamp) -> int:
    return stamp.seconds * 1_000_000_000 + stamp.nanos


def test_every_scene_message_decodes_with_the_schema_in_the_file(live):
    _, _, messages = live
    scene = [(s, c, m) for s, c, m in messages if not c.topic.startswith("/hsslam/")]
    assert {c.topic: s.name for s, c, _ in scene} == SCHEMAS
    counts: dict[str, int] = {}
    classes: dict[int, type[Message]] = {}
    for schema, channel, m in scene:
        assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf")
        # The schema is Foxglove's own (the SDK's descriptor set), not one written here.
        assert schema.data == TOPICS[channel.topic].get_schema().data
        cls = classes.setdefault(schema.id, _message_class(schema))
        msg = cls.FromString(m.data)
        # Every byte understood: no unknown field, and the message re-encodes to the bytes.
        assert _no_unknown_fields(msg)
        assert msg.SerializeToString(deterministic=True) == m.data
        stamped = "timestamp" in cls.DESCRIPTOR.fields_by_name  # all but SceneUpdate
        assert not stamped or msg.HasField("timestamp")
        stamps = [msg.timestamp] if stamped else []
        stamps += [e.timestamp for e in getattr(msg, "entities", [])]
        assert stamps and all(_ns(t) == m.log_time for t in stamps)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts["/scene/map"] == counts["/scene/gvg"] == 1
    assert counts["/scene/scan"] == counts["/scene/pose/true"] == counts["/scene/pose/estimate"]


def test_time_stamps_are_simulated_seconds(live):
    result, out, messages = live
    times = [m.log_time for _, _, m in messages]
    assert times[0] == 0 and times == sorted(times)  # the whole log: monotone, from 0
    speed = result.summary["robot"]["speed_m_s"]
    want = pose_times(result.traversals, speed)  # the start, then every arrival (s)
    want_ns = [round(t * 1e9) for t in want]
    for topic in ("/scene/scan", "/scene/pose/true", "/scene/pose/estimate"):
        assert [t for t, _ in _decoded(messages, topic)] == want_ns
    # The traversal records are stamped at their arrival too.
    trav = [m.log_time for _, c, m in messages if c.topic == "/hsslam/traversal"]
    assert trav == want_ns[1:]
    # The same clock as the TUM files (written to the microsecond or better).
    tum = np.loadtxt(out / "trajectory_gt.tum", ndmin=2)[:, 0]
    assert np.allclose(tum, np.array(want_ns) / 1e9, rtol=0, atol=1e-6)
    assert want[-1] == pytest.approx(result.summary["travel_length_m"] / speed, rel=1e-12)


def test_the_grid_is_the_world(live):
    result, _, messages = live
    ((t, g),) = _decoded(messages, "/scene/map")
    grid = result.grid
    rows, cols = grid.shape
    assert t == 0 and g.frame_id == "world"
    assert g.column_count == cols and g.row_stride == cols and g.cell_stride == 1
    assert len(g.data) == rows * cols
    assert g.cell_size.x == g.cell_size.y == grid.resolution
    assert (g.pose.position.x, g.pose.position.y) == grid.origin[:2]
    assert [(f.name, f.offset, f.type) for f in g.fields] == [("occupancy", 0, 2)]  # INT8
    cells = np.frombuffer(g.data, dtype=np.int8).reshape(rows, cols)
    assert np.array_equal(cells, grid.cells)  # row 0 at the lowest y, as in the grid


def test_poses_and_frames(live):
    result, _, messages = live
    start = result.traversals[0].truth.start_pose
    true = [p.pose for _, p in _decoded(messages, "/scene/pose/true")]
    want = [start, *(t.truth.end_pose for t in result.traversals)]
    assert np.allclose([[p.position.x, p.position.y] for p in true], [w[:2] for w in want])
    yaw = [2 * math.atan2(p.orientation.z, p.orientation.w) for p in true]
    assert np.allclose(np.angle(np.exp(1j * (np.array(yaw) - [w[2] for w in want]))), 0.0)
    frames = {"map": ("world", 1), "robot_true": ("world", len(want))}
    frames["robot_est"] = ("map", len(want))
    tfs = {}
    for child, (parent, count) in frames.items():
        tfs[child] = [f for _, f in _decoded(messages, f"/scene/tf/{child}")]
        assert len(tfs[child]) == count  # one frame per topic
        assert {(f.parent_frame_id, f.child_frame_id) for f in tfs[child]} == {(parent, child)}
    (anchor,) = tfs["map"]
    assert (anchor.translation.x, anchor.translation.y) == tuple(start[:2])
    # The last estimate is the SLAM's last trajectory pose, carried into the world frame.
    last_est = tfs["robot_est"][-1]
    traj = result.slam.trajectory()
    assert (last_est.translation.x, last_est.translation.y) == pytest.approx(traj[-1][:2])
    c, s = math.cos(start[2]), math.sin(start[2])
    x, y = traj[-1][:2]
    world = (start[0] + c * x - s * y, start[1] + s * x + c * y)
    est = [p.pose for _, p in _decoded(messages, "/scene/pose/estimate")]
    assert (est[-1].position.x, est[-1].position.y) == pytest.approx(world)
    scans = [s for _, s in _decoded(messages, "/scene/scan")]
    last = result.traversals[-1].arrival.scan
    assert scans[-1].frame_id == "robot_true"
    assert np.array_equal(np.array(scans[-1].ranges), last.ranges)
    assert scans[-1].start_angle == last.angle_min


def test_the_map_graph_and_its_ellipses(live):
    result, _, messages = live
    updates = _decoded(messages, "/scene/graph")
    arrivals = result.summary["arrivals"]
    want = [0, *range(GRAPH_EVERY, arrivals + 1, GRAPH_EVERY)]
    if want[-1] != arrivals:
        want.append(arrivals)  # and at the end
    times = pose_times(result.traversals, result.summary["robot"]["speed_m_s"])
    assert [t for t, _ in updates] == [round(times[a] * 1e9) for a in want]
    graph, ellipses = updates[-1][1].entities
    assert (graph.id, graph.frame_id, ellipses.id, ellipses.frame_id) == (
        "map_graph",
        "map",
        "ellipses",
        "map",
    )
    slam = result.slam
    est = slam.estimates()
    assert len(graph.spheres) == len(est) == result.summary["mapped_nodes"]
    edges = [(a, b) for a, b in slam.map_edges() if a != b]
    assert len(graph.lines[0].points) == 2 * len(edges)
    meta = {kv.key: kv.value for kv in graph.metadata}
    assert meta["nodes"] == str(len(est)) and meta["arrivals"] == str(arrivals)
    want_ellipses = relative_ellipses(slam, est, 2.0)
    assert len(ellipses.cylinders) == len(want_ellipses) == len(est) - 1
    for cyl, (centre, w, h, _) in zip(ellipses.cylinders, want_ellipses, strict=True):
        assert (cyl.pose.position.x, cyl.pose.position.y) == pytest.approx(tuple(centre))
        assert (cyl.size.x, cyl.size.y) == pytest.approx((max(w, 1e-3), max(h, 1e-3)))
    (gvg_update,) = [u for _, u in _decoded(messages, "/scene/gvg")]
    (gvg,) = gvg_update.entities
    assert len(gvg.lines) == len(result.gvg.edges) and len(gvg.spheres) == len(result.gvg)


def test_readers_and_replay_ignore_the_scene(live, tmp_path):
    result, out, _ = live
    log = read_run_log(out / "run.mcap")
    assert not log.truncated and len(log.traversals) == result.summary["arrivals"]
    again = replay(out / "run.mcap", out=tmp_path / "replay", progress=False)
    assert again.summary["arrivals"] == result.summary["arrivals"]
    assert again.summary["node_ate_m"] == result.summary["node_ate_m"]


def test_without_foxglove_the_log_has_the_hsslam_channels_and_says_so_once(
    tmp_path, monkeypatch, caplog
):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove now fails
    monkeypatch.setitem(sys.modules, "foxglove.messages", None)
    with caplog.at_level(logging.WARNING, logger="hsslam"):
        run(WorldSpec(map=MAP), uncertainty=0.2, seed=0, out=tmp_path / "run", progress=False)
    said = [r for r in caplog.records if "foxglove-sdk is not installed" in r.getMessage()]
    assert len(said) == 1
    topics = {c.topic for _, c, _ in _read(tmp_path / "run" / "run.mcap")}
    assert topics == {"/hsslam/header", "/hsslam/start", "/hsslam/truth", "/hsslam/traversal"}


def test_add_channel_keeps_the_hsslam_topics(tmp_path):
    clock = SimClock(2.0)
    with RunLogWriter(tmp_path / "a.mcap", {"world": {}, "robot": {}}, clock=clock) as log:
        with pytest.raises(LogError, match="reserved"):
            log.add_channel("/hsslam/x", "foxglove.Grid", "protobuf", b"", "protobuf")
        with pytest.raises(LogError, match="no channel"):
            log.write_messages([("/scene/x", b"")])


def test_sim_clock_is_distance_over_speed():
    clock = SimClock(2.0)
    assert clock() == 0
    clock.advance(3.0)
    clock.advance(0.5)
    assert clock.seconds == 1.75 and clock() == 1_750_000_000
    with pytest.raises(LogError, match="length"):
        clock.advance(-1.0)
    with pytest.raises(LogError, match="speed"):
        SimClock(0.0)
