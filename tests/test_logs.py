"""Run logs: round trips, truncation at any byte, a SIGKILLed writer, corrupt and newer logs."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
from functools import cache
from pathlib import Path
from typing import Any, Literal

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from mcap.reader import make_reader
from mcap.writer import Writer

import hsslam.logs.reader as reader_mod
import hsslam.logs.topics as topics_mod
from hsslam.errors import LogError, LogTruncatedError
from hsslam.logs import (
    SCHEMA_VERSION,
    RunHeader,
    RunLogWriter,
    Truncation,
    check_map_reference,
    file_sha256,
    iter_run_log,
    map_reference,
    read_run_log,
)
from hsslam.logs.codec import from_json, json_schema, to_json
from hsslam.robot.records import Observation, Phantom, Scan, Traversal, TraversalTruth

ROOT = Path(__file__).resolve().parents[1]
HEADER = {"world": {"kind": "hse", "size_m": 3700.0, "nodes": 240, "seed": 0}, "robot": {}}


# -- records: random and deterministic ---------------------------------------------------


def random_observation(rng: np.random.Generator, beams: int, arrival: int | None) -> Observation:
    """An observation with every kind of float a scan can hold (inf beams, a NaN)."""
    degree = int(rng.integers(1, 5))
    ranges = rng.uniform(0.1, 30.0, beams)
    ranges[rng.random(beams) < 0.2] = np.inf
    return Observation(
        degree=degree,
        node_type=str(rng.choice(["meet", "boundary"])),
        edge_angles=np.sort(rng.uniform(-np.pi, np.pi, degree)),
        arrival_index=arrival,
        scan=Scan(ranges, -np.pi, 2 * np.pi / max(beams, 1), 30.0),
    )


def random_traversal(rng: np.random.Generator, step: int, steps: int, beams: int) -> Traversal:
    """A traversal of realistic shape: ``steps`` encoder rows, a ``beams``-beam scan."""
    return Traversal(
        step=step,
        slot=int(rng.integers(0, 4)),
        odometry=rng.normal(size=3),
        covariance=np.diag(rng.uniform(0.01, 1.0, 3)),
        encoders=rng.normal(0.01, 0.001, size=(steps, 2)),
        length=float(rng.uniform(1, 100)),
        arrival=random_observation(rng, beams, int(rng.integers(0, 3))),
        truth=TraversalTruth(
            from_node=step,
            to_node=step + 1,
            from_slot=0,
            to_slot=1,
            delta=rng.normal(size=3),
            start_pose=rng.normal(size=3),
            end_pose=rng.normal(size=3),
            wheels=rng.normal(0.01, 0.001, size=(steps, 2)),
        ),
    )


def run_records(seed: int, n: int, steps: int = 40, beams: int = 36):
    """The start observation and ``n`` traversals of a deterministic synthetic run."""
    rng = np.random.default_rng(seed)
    start = random_observation(rng, beams, None)
    return start, [random_traversal(rng, k, steps, beams) for k in range(n)]


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


def float_arrays(shape) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, shape, elements=any_float)


@st.composite
def observations(draw, arrival=True) -> Observation:
    degree = draw(st.integers(0, 6))
    return Observation(
        degree=degree,
        node_type=draw(st.sampled_from(["meet", "boundary"])),
        edge_angles=draw(float_arrays(degree)),
        arrival_index=draw(st.none() | st.integers(0, 5)) if arrival else None,
        scan=Scan(
            ranges=draw(float_arrays(st.integers(0, 40))),
            angle_min=draw(any_float),
            angle_increment=draw(finite),
            max_range=draw(any_float),
        ),
    )


@st.composite
def traversals(draw, step: int) -> Traversal:
    n = draw(st.integers(0, 30))
    return Traversal(
        step=step,
        slot=draw(st.integers(0, 2**40)),
        odometry=draw(float_arrays(3)),
        covariance=draw(float_arrays((3, 3))),
        encoders=draw(float_arrays((n, 2))),
        length=draw(any_float),
        arrival=draw(observations()),
        truth=draw(
            st.none()
            | st.builds(
                TraversalTruth,
                from_node=st.integers(-(2**62), 2**62),
                to_node=st.integers(0, 10**6),
                from_slot=st.integers(0, 9),
                to_slot=st.integers(0, 9),
                delta=float_arrays(3),
                start_pose=float_arrays(3),
                end_pose=float_arrays(3),
                wheels=float_arrays((n, 2)),
                passed=st.tuples(*[st.integers(0, 10**6)] * draw(st.integers(0, 3))),
                stop_offset=st.tuples(finite, finite),
                degree_error=st.integers(-1, 1),
                clutter_beams=st.integers(0, 360),
                phantom=st.none() | phantoms(),
            )
        ),
    )


def phantoms() -> st.SearchStrategy[Phantom]:
    return st.builds(
        Phantom,
        place=st.integers(-(10**6), -1),
        kind=st.sampled_from(["pass", "dead_end"]),
        xy=st.tuples(finite, finite),
        anchor=st.tuples(st.integers(0, 99)) | st.tuples(*[st.integers(0, 99)] * 3),
        offset=finite,
    )


# -- comparison ---------------------------------------------------------------------------


def assert_same(a: Any, b: Any, where: str = "record") -> None:
    """Field by field equality; arrays must match in dtype, shape, values, NaN and sign."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert (a.dtype, a.shape) == (b.dtype, b.shape), where
        assert np.array_equal(a, b, equal_nan=True), where
        if a.dtype.kind == "f":
            # -0.0 stays -0.0; a NaN's sign and payload are not kept (it is "nan").
            keep = ~np.isnan(a)
            assert np.array_equal(np.signbit(a[keep]), np.signbit(b[keep])), where
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float):
        assert type(b) is float, where
        assert (a == b and np.signbit(a) == np.signbit(b)) or (np.isnan(a) and np.isnan(b)), where
    else:
        assert type(a) is type(b) and a == b, where


def write_log(path: Path, start, travs, **kw) -> list[int]:
    """Write a log; return the file size after each record (the record boundaries)."""
    sizes = []
    with RunLogWriter(path, HEADER, **kw) as log:
        sizes.append(path.stat().st_size)
        log.write_start(start)
        sizes.append(path.stat().st_size)
        for t in travs:
            log.write_traversal(t)
            sizes.append(path.stat().st_size)
    return sizes


# -- round trip ---------------------------------------------------------------------------


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start=observations(arrival=False),
    travs=st.lists(st.integers(0, 5), max_size=4).flatmap(
        lambda gaps: st.tuples(
            *[traversals(step=s) for s in np.cumsum(np.array(gaps, dtype=int) + 1).tolist()]
        )
    ),
    compression=st.sampled_from(["none", "zstd", "lz4"]),
    seed=st.none() | st.integers(0, 2**63),
)
def test_round_trip_equal_records(start, travs, compression, seed):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        header = {**HEADER, "seed": seed, "robot": {"wheelbase": 0.5, "k": [1e-4, 2e-4]}}
        with RunLogWriter(path, header, compression=compression) as log:
            log.write_start(start)
            for t in travs:
                log.write_traversal(t)
                log.write_event("decision", {"step": t.step, "outcome": "new"})
        got = read_run_log(path)
        items = list(iter_run_log(path))
    assert not got.truncated and got.message == ""
    assert got.header.seed == seed and got.header.robot == header["robot"]
    assert got.header.world == HEADER["world"] and got.header.schema_version == SCHEMA_VERSION
    assert_same(start, got.start, "start")
    assert len(got.traversals) == len(travs)
    for want, have in zip(travs, got.traversals, strict=True):
        assert_same(want, have, f"traversal {want.step}")
    assert [(e.after_step, e.data) for e in got.events] == [
        (t.step, {"step": t.step, "outcome": "new"}) for t in travs
    ]
    # The iterator yields the same records in the order written.
    assert isinstance(items[0], RunHeader) and isinstance(items[1], Observation)
    assert [type(i).__name__ for i in items[2:]] == ["Traversal", "LogEvent"] * len(travs)


def test_inf_is_encoded_as_a_string_and_json_is_strict(tmp_path):
    """Foxglove's JSON.parse rejects Infinity/NaN, so messages must contain none."""
    start, travs = run_records(0, 1)
    path = tmp_path / "run.mcap"
    write_log(path, start, travs)
    with open(path, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages():
            text = msg.data.decode()
            assert "Infinity" not in text and "NaN" not in text
            if channel.topic == "/hsslam/start":
                ranges = json.loads(text)["scan"]["ranges"]["data"]
    assert ranges.count("inf") == int(np.isinf(start.scan.ranges).sum())


# -- fields added later --------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Inner:
    a: float
    b: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Many:
    i: int
    f: float
    s: str
    flag: bool
    opt: int | None
    kind: Literal["meet", "boundary"]
    pair: tuple[float, float]
    many: tuple[int, ...]
    floats: list[float]
    table: dict[str, int]
    inner: Inner
    inners: list[Inner]
    counts: np.ndarray
    mask: np.ndarray
    small: np.ndarray
    free: Any = None
    late: float = 2.5


@given(
    i=st.integers(-(2**63), 2**63 - 1),
    f=any_float,
    s=st.text(),
    opt=st.none() | st.integers(),
    floats=st.lists(any_float, max_size=5),
    table=st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
    counts=hnp.arrays(np.int64, st.integers(0, 5)),
    mask=hnp.arrays(np.bool_, (2, 3)),
    small=hnp.arrays(np.float32, (2, 2), elements=st.floats(width=32)),
)
def test_codec_round_trips_any_supported_field_and_validates_against_its_schema(
    i, f, s, opt, floats, table, counts, mask, small
):
    """A field of any supported type added to a record later is logged and read back."""
    value = Many(
        i,
        f,
        s,
        True,
        opt,
        "meet",
        (f, 1.0),
        (1, 2, 3),
        floats,
        table,
        Inner(f, counts),
        [Inner(0.5, mask)],
        counts,
        mask,
        small,
        free={"x": [1, 2]},
    )
    doc = json.loads(json.dumps(to_json(value, Many), allow_nan=False))
    jsonschema.Draft202012Validator(json_schema(Many)).validate(doc)
    assert_same(value, from_json(doc, Many))
    # A log written before `late` existed reads with its default.
    del doc["late"]
    assert from_json(doc, Many).late == 2.5


def test_a_field_added_to_traversal_is_logged_and_old_logs_read_with_its_default(
    tmp_path, monkeypatch
):
    """Simulate the simulator adding fields to Traversal: the log needs no change."""
    start, travs = run_records(1, 2)
    old = tmp_path / "old.mcap"
    write_log(old, start, travs)
    base = [(f.name, f.type, f) for f in dataclasses.fields(Traversal)]
    Extended = dataclasses.make_dataclass(
        "Traversal",
        [(n, t, f) for n, t, f in base]
        + [
            ("wheel_slip", np.ndarray, dataclasses.field(default_factory=lambda: np.zeros(2))),
            ("model", str, dataclasses.field(default="umbmark")),
        ],
        frozen=True,
        eq=False,
        namespace={"__module__": Traversal.__module__},
    )
    monkeypatch.setattr(topics_mod, "Traversal", Extended)
    monkeypatch.setattr(reader_mod, "Traversal", Extended)
    new_travs = [
        Extended(
            **{f.name: getattr(t, f.name) for f in dataclasses.fields(Traversal)},
            wheel_slip=np.array([0.5, -np.inf]),
            model="chong",
        )
        for t in travs
    ]
    new = tmp_path / "new.mcap"
    write_log(new, start, new_travs)
    for want, have in zip(new_travs, read_run_log(new).traversals, strict=True):
        assert_same(want, have)
    from_old = read_run_log(old).traversals
    assert [t.model for t in from_old] == ["umbmark", "umbmark"]
    assert np.array_equal(from_old[1].wheel_slip, np.zeros(2))
    assert_same(travs[1].encoders, from_old[1].encoders)


# -- compatibility with mcap's own reader and JSON Schema -------------------------------


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_mcap_reader_opens_the_log_and_messages_match_their_schemas(tmp_path, compression):
    start, travs = run_records(2, 3)
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, HEADER, compression=compression) as log:
        log.write_start(start)
        for t in travs:
            log.write_traversal(t)
        log.write_event("config", {"gamma_o": 0.05})
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
    assert summary is not None and summary.statistics.message_count == 1 + 1 + 2 * 3 + 1
    by_topic = {
        c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()
    }
    assert by_topic == {
        "/hsslam/header": 1,
        "/hsslam/start": 1,
        "/hsslam/truth": 3,
        "/hsslam/traversal": 3,
        "/hsslam/event/config": 1,
    }
    assert summary.statistics.chunk_count == (0 if compression == "none" else 6)  # one per record
    validators = {}
    for sid, schema in summary.schemas.items():
        assert schema.encoding == "jsonschema"
        doc = json.loads(schema.data)
        jsonschema.Draft202012Validator.check_schema(doc)
        validators[sid] = jsonschema.Draft202012Validator(doc)
    for schema, channel, msg in messages:
        assert channel.message_encoding == "json"
        validators[schema.id].validate(json.loads(msg.data))
    assert [m.log_time for _, _, m in messages] == sorted(m.log_time for _, _, m in messages)


# -- truncation ------------------------------------------------------------------------------


@cache
def cut_source(compression: str) -> tuple[bytes, tuple[int, ...], tuple]:
    """A real log, the byte where each record becomes complete, and its records."""
    start, travs = run_records(3, 6)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        sizes = write_log(path, start, travs, compression=compression)
        if compression != "none":
            # A record is readable once its chunk is complete, before the message indexes
            # that follow it: take the chunk ends from mcap's own summary.
            with open(path, "rb") as f:
                chunks = make_reader(f).get_summary().chunk_indexes
            sizes = sorted(c.chunk_start_offset + c.chunk_length for c in chunks)
        return path.read_bytes(), tuple(sizes), (start, travs)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """A directory shared by the hypothesis examples (function-scoped tmp_path is not)."""
    return tmp_path_factory.mktemp("logs")


def read_cut(scratch: Path, data: bytes, cut: int):
    """Read the first ``cut`` bytes from memory (file writes cost ~4 ms each here)."""
    f = io.BytesIO(data[:cut])
    f.name = "cut.mcap"
    return read_run_log(f)


def check_cut(scratch: Path, compression: str, cut: int):
    data, sizes, (start, travs) = cut_source(compression)
    got = read_cut(scratch, data, cut)
    assert got.truncated == (cut < len(data))
    # Exactly the records that were on disk when the cut happened, each equal to its original.
    complete = sum(s <= cut for s in sizes)
    assert (got.header is not None) == (complete >= 1)
    assert (got.start is not None) == (complete >= 2)
    assert len(got.traversals) == max(complete - 2, 0)
    if got.start is not None:
        assert_same(start, got.start)
    for want, have in zip(travs, got.traversals, strict=False):
        assert_same(want, have)
    if got.truncated:
        assert f"cut.mcap: truncated at byte {cut} (" in got.message
    return len(got.traversals)


@pytest.mark.parametrize("compression", ["none", "zstd"])
@settings(max_examples=60, deadline=None)
@given(a=st.integers(0, 10**9), b=st.integers(0, 10**9))
def test_a_cut_at_any_offset_reads_every_complete_record_and_no_wrong_one(
    scratch, compression, a, b
):
    size = len(cut_source(compression)[0])
    lo, hi = sorted((a % (size + 1), b % (size + 1)))
    assert check_cut(scratch, compression, lo) <= check_cut(scratch, compression, hi)


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_cuts_at_every_record_boundary_and_one_byte_either_side(scratch, compression):
    data, sizes, _ = cut_source(compression)
    counts = [
        check_cut(scratch, compression, c)
        for s in sizes
        for c in (s - 1, s, s + 1)
        if c <= len(data)
    ]
    assert counts == sorted(counts) and counts[-1] == 6
    assert [check_cut(scratch, compression, c) for c in range(9)] == [0] * 9  # inside the magic
    assert check_cut(scratch, compression, len(data) - 1) == 6  # inside the closing magic


@pytest.mark.slow
def test_every_cut_of_a_small_log(scratch):
    """Dense cuts of a small unchunked log: every byte within 40 of a record boundary,
    every 5th byte elsewhere (random cuts anywhere are covered above)."""
    start, travs = run_records(4, 3, steps=2, beams=4)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        sizes = write_log(path, start, travs)
        data = path.read_bytes()
    previous = 0
    near = {c for s in sizes for c in range(s - 40, s + 41) if 0 <= c <= len(data)}
    for cut in sorted(near | set(range(0, len(data) + 1, 5))):
        got = read_cut(scratch, data, cut)
        complete = sum(s <= cut for s in sizes)
        assert got.truncated == (cut < len(data))
        assert len(got.traversals) == max(complete - 2, 0) >= previous
        previous = len(got.traversals)
        for want, have in zip(travs, got.traversals, strict=False):
            assert_same(want, have)


def test_strict_mode_raises_and_the_iterator_ends_with_a_truncation(tmp_path):
    data, sizes, _ = cut_source("none")
    cut = (sizes[3] + sizes[4]) // 2
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    with pytest.raises(
        LogTruncatedError,
        match=rf"cut\.mcap: truncated at byte {cut} \(the file ends inside a MESSAGE record from byte \d+\); read 1 header, 1 start, 2 traversals, 0 events \(and the truth of the cut traversal\), complete up to byte {sizes[3]}$",
    ):
        read_run_log(path, strict=True)
    items = list(iter_run_log(path))
    assert [type(i) for i in items] == [RunHeader, Observation, Traversal, Traversal, Truncation]
    assert items[-1].offset == sizes[3] and items[-1].records == 4
    assert items[-1].size == cut


# -- a writer killed mid-run ----------------------------------------------------------------

_CHILD = """
import sys
from pathlib import Path
from tests.test_logs import HEADER, run_records
from hsslam.logs import RunLogWriter
start, travs = run_records(int(sys.argv[2]), 400, steps=400, beams=360)
log = RunLogWriter(Path(sys.argv[1]), HEADER)
log.write_start(start)
for t in travs:
    log.write_traversal(t)
    print(t.step, flush=True)
"""


def test_a_sigkilled_writer_leaves_every_complete_record(tmp_path):
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), "7"], stdout=subprocess.PIPE, cwd=ROOT, env=env
    )
    seen = [int(child.stdout.readline()) for _ in range(5)]
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=60)
    child.stdout.close()
    assert seen == [0, 1, 2, 3, 4] and child.returncode == -signal.SIGKILL
    got = read_run_log(path)
    assert got.truncated and "killed.mcap: truncated at byte" in got.message
    start, travs = run_records(7, 400, steps=400, beams=360)
    assert 5 <= len(got.traversals) < 400
    assert_same(start, got.start)
    for want, have in zip(travs, got.traversals, strict=False):
        assert_same(want, have)


# -- bad logs -------------------------------------------------------------------------------


def test_a_newer_schema_version_is_refused(tmp_path):
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, {**HEADER, "schema_version": 7}) as log:
        log.write_start(run_records(0, 0)[0])
    with pytest.raises(
        LogError, match=r"run\.mcap: schema version 7 is newer than this hsslam supports \(1\)$"
    ):
        read_run_log(path)


@pytest.mark.parametrize("content", [b"", b"\x89MCA"])
def test_an_empty_or_magic_prefix_file_is_a_truncated_empty_log(tmp_path, content):
    path = tmp_path / "run.mcap"
    path.write_bytes(content)
    got = read_run_log(path)
    assert got.truncated and got.header is None and got.traversals == []


@given(
    junk=st.binary(min_size=1, max_size=200).filter(
        lambda b: not b"\x89MCAP0\r\n".startswith(b[:8])
    )
)
def test_garbage_is_refused_naming_the_file(junk):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "junk.mcap"
        path.write_bytes(junk)
        with pytest.raises(LogError, match=r"junk\.mcap: not an MCAP file"):
            read_run_log(path)


def test_a_missing_file_is_a_log_error(tmp_path):
    with pytest.raises(LogError, match=r"nothere\.mcap: run log not found"):
        read_run_log(tmp_path / "nothere.mcap")


def raw_log(path: Path, messages: list[tuple[str, bytes]]) -> None:
    """An MCAP file with hsslam topics holding the given raw message bytes."""
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        schema = w.register_schema("x", "jsonschema", b"{}")
        ids = {}
        for topic, data in messages:
            if topic not in ids:
                ids[topic] = w.register_channel(topic, "json", schema)
            w.add_message(ids[topic], log_time=0, data=data, publish_time=0)
        w.finish()


def good_header() -> bytes:
    return topics_mod.encode_header(RunHeader(world={}, robot={}))


@pytest.mark.parametrize(
    ("messages", "pattern"),
    [
        (
            [("/hsslam/header", b"{not json")],
            r"/hsslam/header message 0 at byte \d+: message: bad JSON",
        ),
        ([("/hsslam/header", b"\xff\xfe")], r"bad JSON"),
        ([("/hsslam/start", b"{}")], r"/hsslam/start before the header"),
        (
            [("/hsslam/header", b'{"schema_version": "1"}')],
            r"header\.schema_version: expected a positive integer",
        ),
        (
            [("/hsslam/header", b'{"schema_version": 1, "world": {}}')],
            r"header\.robot: missing field",
        ),
        (
            [("/hsslam/header", b'{"schema_version": 1, "world": [], "robot": {}}')],
            r"header\.world: expected an object",
        ),
        ([], r"not a run log"),
    ],
)
def test_bad_messages_name_the_file_topic_and_field(tmp_path, messages, pattern):
    path = tmp_path / "bad.mcap"
    raw_log(path, messages)
    with pytest.raises(LogError, match=r"bad\.mcap: .*" + pattern):
        read_run_log(path)


def traversal_json(**change) -> bytes:
    _start, travs = run_records(5, 1)
    doc = json.loads(topics_mod.encode_traversal(travs[0]))
    for key, value in change.items():
        node = doc
        *parents, leaf = key.split("__")
        for p in parents:
            node = node[p]
        node[leaf] = value
    return json.dumps(doc).encode()


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"odometry": "fast"}, r"traversal\.odometry: expected an array object"),
        ({"step": 1.5}, r"traversal\.step: expected an integer, got float"),
        ({"length": "infinite"}, r"traversal\.length: expected a number, got str"),
        ({"length": None}, r"traversal\.length: expected a number, got null"),
        (
            {"arrival__scan__ranges__data": [1.0, None]},
            r"traversal\.arrival\.scan\.ranges\.data: expected a list of 36",
        ),
        ({"encoders__dtype": "object"}, r"traversal\.encoders\.dtype: unsupported dtype"),
        (
            {"encoders__shape": [3, -1]},
            r"traversal\.encoders\.shape: expected a list of non-negative",
        ),
        ({"arrival__degree": True}, r"traversal\.arrival\.degree: expected an integer, got bool"),
    ],
)
def test_a_field_of_the_wrong_type_is_named(tmp_path, change, field):
    path = tmp_path / "bad.mcap"
    raw_log(
        path, [("/hsslam/header", good_header()), ("/hsslam/traversal", traversal_json(**change))]
    )
    with pytest.raises(
        LogError, match=r"bad\.mcap: /hsslam/traversal message 0 at byte \d+: " + field
    ):
        read_run_log(path)


def test_a_none_in_a_float_array_is_refused(tmp_path):
    doc = json.loads(traversal_json())
    doc["odometry"]["data"][1] = None
    path = tmp_path / "bad.mcap"
    raw_log(
        path, [("/hsslam/header", good_header()), ("/hsslam/traversal", json.dumps(doc).encode())]
    )
    with pytest.raises(
        LogError, match=r"traversal\.odometry\.data\[1\]: expected a number, got null"
    ):
        read_run_log(path)


@settings(max_examples=60, deadline=None)
@given(
    flips=st.lists(st.tuples(st.integers(0, 10**9), st.integers(1, 255)), min_size=1, max_size=4)
)
def test_corrupted_bytes_give_a_log_error_or_a_log_never_another_exception(scratch, flips):
    for compression in ("none", "zstd"):
        data = bytearray(cut_source(compression)[0])
        for pos, xor in flips:
            data[pos % len(data)] ^= xor
        try:
            got = read_cut(scratch, bytes(data), len(data))
        except LogError:
            continue
        assert len(got.traversals) <= 6


def test_writer_refuses_bad_input(tmp_path):
    start, travs = run_records(6, 2)
    with pytest.raises(LogError, match="missing 'robot'"):
        RunLogWriter(tmp_path / "a.mcap", {"world": {}})
    with pytest.raises(LogError, match="'gzip': unknown compression"):
        RunLogWriter(tmp_path / "a.mcap", HEADER, compression="gzip")
    with RunLogWriter(tmp_path / "b.mcap", HEADER) as log:
        log.write_start(start)
        with pytest.raises(LogError, match="write_start must come once"):
            log.write_start(start)
        log.write_traversal(travs[1])
        with pytest.raises(LogError, match="traversal step 0 after step 1"):
            log.write_traversal(travs[0])
        bad = dataclasses.replace(travs[1], step=5, encoders=np.zeros((2, 2), complex))
        with pytest.raises(
            LogError, match=r"traversal 5\.encoders: cannot log an array of dtype complex128"
        ):
            log.write_traversal(bad)
        with pytest.raises(LogError, match="bad event name"):
            log.write_event("a/b", {})
    with pytest.raises(LogError, match="closed"):
        log.write_traversal(travs[1])
    # The refused records left the log readable and complete.
    got = read_run_log(tmp_path / "b.mcap")
    assert not got.truncated and [t.step for t in got.traversals] == [1]


def test_free_form_header_values_become_json(tmp_path):
    @dataclasses.dataclass
    class Params:
        wheelbase: float
        systematic: tuple[float, float]

        def to_dict(self):
            return dataclasses.asdict(self)

    path = tmp_path / "run.mcap"
    robot = Params(np.float64(0.5), (1.02, 1.05))
    with RunLogWriter(path, {"world": {"max_range": np.inf, "n": np.int64(3)}, "robot": robot}):
        pass
    header = read_run_log(path).header
    assert header.robot == {"wheelbase": 0.5, "systematic": [1.02, 1.05]}
    assert header.world == {"max_range": "inf", "n": 3}


def test_map_reference_pins_the_file(tmp_path):
    yaml, pgm = tmp_path / "map.yaml", tmp_path / "map.pgm"
    yaml.write_text("image: map.pgm\n")
    pgm.write_bytes(b"P5 1 1 255 \x00")
    ref = map_reference(yaml, pgm)
    assert ref["sha256"] == hashlib.sha256(yaml.read_bytes()).hexdigest() == file_sha256(yaml)
    assert ref["files"] == {str(pgm): hashlib.sha256(pgm.read_bytes()).hexdigest()}
    check_map_reference(ref, yaml)
    yaml.write_text("image: other.pgm\n")
    with pytest.raises(LogError, match=r"map\.yaml: sha256 .* differs"):
        check_map_reference(ref, yaml)
