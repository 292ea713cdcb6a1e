"""Hostile and bad input (issue 13): every command refuses it in one line and exit 1, and an
earlier result stays as it was.

Each case builds its input in a fresh directory beside an earlier result of the command it
calls (at ``--out``, or the directory the command would write into), runs the command in
this process (an uncaught exception fails the case: no traceback can reach a user), and
checks the exit code (1), the message (``hsslam: error: FILE: ...``, one line, at most 300
characters, naming what is wrong) and that every file that existed before is byte for byte
as it was, with nothing added to the earlier result's directory. Library cases check the
same of the :class:`~hsslam.errors.HSSLAMError` they raise.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import stat
import struct
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from hsslam.cli import main
from hsslam.errors import HSSLAMError

from .helpers import ROOT

SMALL_MAP = ROOT / "data" / "small_world"
SMALL_RUN = ROOT / "data" / "small_run"
MAX_MESSAGE = 300


# -- the earlier results and the inputs a case builds ----------------------------------------


class Ctx:
    """A case's directory: ``inp`` for its inputs, ``out`` holding an earlier result of the
    command (``kind``), and a copy of the small world (``map``) and its run log (``log``)."""

    def __init__(self, root: Path, kind: str, sweep_dir: Path) -> None:
        self.root = root
        self.inp = root / "in"
        self.inp.mkdir()
        self.world = self.inp / "world"
        shutil.copytree(SMALL_MAP, self.world)
        self.map = self.world / "map.yaml"
        self.run_dir = self.inp / "run"
        self.run_dir.mkdir()
        self.log = self.run_dir / "run.mcap"
        self._log_with(lambda h: {**h.world, "path": "../world/map.yaml"}, self.log)
        self.out = root / "out"
        _earlier_result(self.out, kind, sweep_dir)
        self.sweep_map = sweep_dir.parent / "map.yaml"

    def file(self, name: str, data: str | bytes) -> Path:
        path = self.inp / name
        if isinstance(data, str):
            path.write_text(data)
        else:
            path.write_bytes(data)
        return path

    def fifo(self, name: str) -> Path:
        path = self.inp / name
        os.mkfifo(path)
        return path

    def map_yaml(self, name: str = "m.yaml", **fields: str) -> Path:
        """A map.yaml beside the small world's image with some fields' text replaced."""
        base = {
            "image": "world/map.pgm",
            "mode": "trinary",
            "resolution": "2.0",
            "origin": "[0.0, 0.0, 0.0]",
            "negate": "0",
            "occupied_thresh": "0.65",
            "free_thresh": "0.196",
        }
        base.update(fields)
        text = "".join(f"{k}: {v}\n" for k, v in base.items() if v is not None)
        return self.file(name, text)

    def _log_with(self, world: Callable, dst: Path, traversals=None, robot=None) -> Path:
        from hsslam.logs import RunLogWriter, read_run_log

        log = read_run_log(SMALL_RUN / "run.mcap")
        assert log.header is not None and log.start is not None
        header = dataclasses.replace(
            log.header,
            world=world(log.header),
            robot=log.header.robot if robot is None else robot(dict(log.header.robot)),
        )
        with RunLogWriter(dst, header, compression="none") as out:
            out.write_start(log.start)
            for t in log.traversals if traversals is None else traversals(log.traversals):
                out.write_traversal(t)
        return dst

    def log_with(self, name: str, *, world=None, traversals=None, robot=None) -> Path:
        """The small run's log beside its map (``in/run``), with the header's world, robot or
        the traversals changed."""
        world = world or (lambda h: {**h.world, "path": "../world/map.yaml"})
        return self._log_with(world, self.run_dir / name, traversals, robot)


def _earlier_result(out: Path, kind: str, sweep_dir: Path) -> None:
    """An earlier result of ``kind`` at ``out`` (what a refused command must leave alone)."""
    if kind == "sweep":
        shutil.copytree(sweep_dir, out)
        return
    out.mkdir()
    files = {
        "run": {"summary.json": "{}\n", "associations.csv": "step\n", "config.yaml": "{}\n"},
        "gvg": {"gvg.json": '{"nodes": []}\n'},
        "world": {"map.yaml": "image: map.pgm\n", "map.pgm": "P5\n1 1\n255\n\x00"},
    }[kind]
    for name, text in files.items():
        (out / name).write_text(text)


def _snapshot(root: Path) -> dict[str, bytes | str]:
    """Every entry under ``root``: a regular file's bytes, anything else its kind."""
    shot: dict[str, bytes | str] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            path = Path(dirpath) / name
            mode = path.lstat().st_mode
            rel = str(path.relative_to(root))
            shot[rel] = path.read_bytes() if stat.S_ISREG(mode) else stat.filemode(mode)
    return shot


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    """A finished one-run sweep of the small world (the earlier result of sweep cases)."""
    root = tmp_path_factory.mktemp("sweep")
    shutil.copytree(SMALL_MAP, root / "world")
    out = root / "world" / "sweep"
    args = ["sweep", "--map", str(root / "world" / "map.yaml"), "--seeds", "1"]
    args += ["--uncertainty", "0", "--strategy", "rnna", "--no-progress", "--no-figures"]
    assert main([*args, "--out", str(out)]) == 0
    assert (out / "sweep.csv").is_file() and (out / "sweep.json").is_file()
    return out


# -- the cases --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """``args(ctx)``: the command line; ``kind``: the command whose earlier result sits at
    ``ctx.out``; ``expect``: the parts of the message that say what is wrong."""

    id: str
    kind: str
    args: Callable[[Ctx], list]
    expect: tuple[str, ...]


def _gvg(build):
    return lambda c: ["gvg", build(c), "--out", c.out]


def _run(*extra, config=None):
    def args(c):
        conf = [] if config is None else ["--config", config(c)]
        return ["run", "--map", c.map, *conf, *extra, "--out", c.out, "--no-progress"]

    return args


def _replay(build, *extra):
    return lambda c: ["replay", build(c), *extra, "--out", c.out, "--no-progress"]


def _sweep(*extra, tamper=None):
    def args(c):
        if tamper is not None:
            tamper(c)
        base = ["sweep", "--map", c.sweep_map, "--seeds", "1", "--uncertainty", "0"]
        base += ["--strategy", "rnna", "--no-progress", "--no-figures"]
        return [*base, *extra, "--out", c.out]

    return args


def _pgm_header(c, width, height):
    c.file("big.pgm", f"P5\n{width} {height}\n255\n".encode())
    return c.map_yaml(image="big.pgm")


def _alias_bomb(levels=9, prefix=""):
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return prefix + "\n".join(lines) + f"\nresolution: *a{levels - 1}\n"


def _traversal_change(**fields):
    def change(traversals):
        first = dataclasses.replace(traversals[0], **fields)
        return [first, *traversals[1:]]

    return change


def _scan_change(**fields):
    def change(traversals):
        t = traversals[0]
        scan = dataclasses.replace(t.arrival.scan, **fields)
        arrival = dataclasses.replace(t.arrival, scan=scan)
        return [dataclasses.replace(t, arrival=arrival), *traversals[1:]]

    return change


def _raw_log(c, name, header_json: bytes) -> Path:
    """An MCAP file whose header message is ``header_json`` (any bytes)."""
    from mcap.writer import Writer

    path = c.run_dir / name
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("hsslam.RunHeader", "jsonschema", b"{}")
        ch = w.register_channel("/hsslam/header", "json", schema)
        w.add_message(ch, log_time=0, data=header_json, publish_time=0)
        w.finish()
    return path


def _chunk_bomb(c) -> Path:
    """The small run's log with zstd chunks, its first chunk claiming 1 TiB uncompressed."""
    from mcap.writer import CompressionType, Writer

    path = c.run_dir / "bomb.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        schema = w.register_schema("hsslam.RunHeader", "jsonschema", b"{}")
        ch = w.register_channel("/hsslam/header", "json", schema)
        w.add_message(ch, log_time=0, data=b'{"schema_version": 1}', publish_time=0)
        w.finish()
    data = bytearray(path.read_bytes())
    offset = 8
    while offset < len(data):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        if opcode == 0x06:  # Chunk: start time, end time, then uncompressed_size
            struct.pack_into("<Q", data, offset + 9 + 16, 1 << 40)
            break
        offset += 9 + length
    path.write_bytes(bytes(data))
    return path


def _edit_table(c, edit):
    table = c.out / "sweep.csv"
    table.write_bytes(edit(table.read_bytes()))


def _edit_key(data: bytes) -> bytes:
    lines = data.split(b"\n")
    lines[1] = lines[1].replace(b"seed=0", b"seed=7", 1)
    return b"\n".join(lines)


def _edit_value(data: bytes) -> bytes:
    import csv
    import io

    rows = list(csv.reader(io.StringIO(data.decode())))
    rows[1][rows[0].index("uncertainty")] = "abc"
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue().encode()


def _symlinked_out(c):
    target = c.inp / "elsewhere"
    target.mkdir()
    link = c.root / "link"
    link.symlink_to(target)
    return ["run", "--map", c.map, "--out", link, "--no-progress"]


def _run_dir_as_sweep_out(c):
    (c.out / "sweep.json").unlink()
    (c.out / "summary.json").write_text("{}\n")
    return _sweep()(c)


CASES = [
    # maps
    Case("map-missing", "gvg", _gvg(lambda c: c.inp / "nothere.yaml"), ("nothere.yaml: map yaml not found",)),
    Case("map-directory", "gvg", _gvg(lambda c: c.world), ("map yaml is a directory",)),
    Case("map-fifo", "gvg", _gvg(lambda c: c.fifo("fifo.yaml")), ("fifo.yaml: map yaml is a FIFO",)),
    Case("map-not-utf8", "gvg", _gvg(lambda c: c.file("m.yaml", b"image: map.pgm\n# \xff\xfe\n")), ("m.yaml: map yaml is not UTF-8", "0xff")),
    Case("map-alias-bomb", "gvg", _gvg(lambda c: c.file("bomb.yaml", _alias_bomb())), ("bomb.yaml: not valid YAML", "aliases are refused")),
    Case("map-one-alias", "gvg", _gvg(lambda c: c.map_yaml(resolution="&r 2.0", free_thresh="*r")), ("m.yaml: not valid YAML", "alias '*r'")),
    Case("map-nested-deep", "gvg", _gvg(lambda c: c.file("deep.yaml", "[" * 50_000 + "]" * 50_000)), ("deep.yaml: not valid YAML (nested too deep)",)),
    Case("map-too-large", "gvg", _gvg(lambda c: c.file("huge.yaml", "#" * (2 << 20))), ("huge.yaml: map yaml of 2097152 bytes exceeds",)),
    Case("map-not-a-mapping", "gvg", _gvg(lambda c: c.file("list.yaml", "- a\n- b\n")), ("list.yaml: expected a mapping",)),
    Case("map-resolution-1e300", "gvg", _gvg(lambda c: c.map_yaml(resolution="1.0e+300")), ("m.yaml: field 'resolution': 1e+300: must be in [0.0001, 10000]",)),
    Case("map-resolution-1e-300", "gvg", _gvg(lambda c: c.map_yaml(resolution="1.0e-300")), ("m.yaml: field 'resolution': 1e-300: must be in",)),
    Case("map-resolution-negative", "gvg", _gvg(lambda c: c.map_yaml(resolution="-2.0")), ("field 'resolution': -2.0",)),
    Case("map-resolution-nan", "gvg", _gvg(lambda c: c.map_yaml(resolution=".nan")), ("field 'resolution' must be finite",)),
    Case("map-resolution-string", "gvg", _gvg(lambda c: c.map_yaml(resolution="two")), ("field 'resolution' must be a number, got 'two'",)),
    Case("map-origin-1e308", "gvg", _gvg(lambda c: c.map_yaml(origin="[1e308, 0, 0]")), ("field 'origin': [1e+308, 0, 0]: x and y must be within 1e+09 m",)),
    Case("map-origin-short", "gvg", _gvg(lambda c: c.map_yaml(origin="[0, 0]")), ("field 'origin' must be [x, y, yaw] numbers",)),
    Case("map-origin-yaw-1e300", "gvg", _gvg(lambda c: c.map_yaml(origin="[0, 0, 1e300]")), ("yaw within 1000 rad",)),
    Case("map-image-missing", "gvg", _gvg(lambda c: c.map_yaml(image="none.pgm")), ("field 'image': file 'none.pgm' not found",)),
    Case("map-image-fifo", "gvg", _gvg(lambda c: (c.fifo("img.pgm"), c.map_yaml(image="img.pgm"))[1]), ("img.pgm: map image is a FIFO",)),
    Case("map-image-bomb-header", "gvg", _gvg(lambda c: _pgm_header(c, 100_000, 100_000)), ("big.pgm: the image header's size exceeds the limit of 60000000 cells",)),
    Case("map-image-over-limit", "gvg", _gvg(lambda c: _pgm_header(c, 10_000, 10_000)), ("big.pgm: 10000 x 10000 = 100000000 cells exceeds",)),
    Case("map-image-not-an-image", "gvg", _gvg(lambda c: (c.file("x.pgm", b"not a picture"), c.map_yaml(image="x.pgm"))[1]), ("x.pgm: not a readable image",)),
    Case("map-image-no-free-cells", "gvg", _gvg(lambda c: (Image.new("L", (8, 8), 0).save(c.inp / "k.png"), c.map_yaml(image="k.png"))[1]), ("m.yaml: map has no free cells",)),
    Case("map-negate-3", "gvg", _gvg(lambda c: c.map_yaml(negate="3")), ("field 'negate' must be 0 or 1",)),
    Case("map-mode-unknown", "gvg", _gvg(lambda c: c.map_yaml(mode="fancy")), ("field 'mode' must be one of",)),
    Case("map-thresholds-crossed", "gvg", _gvg(lambda c: c.map_yaml(free_thresh="0.9")), ("field 'free_thresh' (0.9) must not exceed",)),
    # configs
    Case("config-missing", "run", _run(config=lambda c: c.inp / "none.yaml"), ("none.yaml: config file not found",)),
    Case("config-fifo", "run", _run(config=lambda c: c.fifo("c.yaml")), ("c.yaml: config file is a FIFO",)),
    Case("config-not-utf8", "run", _run(config=lambda c: c.file("c.yaml", b"association:\n  gamma_o: 1e-6 # \xe9\n")), ("c.yaml: config file is not UTF-8", "0xe9")),
    Case("config-alias-bomb", "run", _run(config=lambda c: c.file("c.yaml", _alias_bomb(8))), ("c.yaml: not valid YAML", "aliases are refused")),
    Case("config-bad-yaml", "run", _run(config=lambda c: c.file("c.yaml", ": : :\n")), ("c.yaml: not valid YAML",)),
    Case("config-not-a-mapping", "run", _run(config=lambda c: c.file("c.yaml", "[1, 2]\n")), ("c.yaml: expected a mapping of settings, got list",)),
    Case("config-unknown-key", "run", _run(config=lambda c: c.file("c.yaml", "warp_drive: 9\n")), ("c.yaml: field 'warp_drive'", "extra inputs are not permitted")),
    Case("config-closure-chi2-inf", "run", _run(config=lambda c: c.file("c.yaml", "backend:\n  closure_chi2: .inf\n")), ("c.yaml: field 'backend.closure_chi2': inf: input should be a finite number",)),
    Case("config-defer-ratio-inf", "run", _run(config=lambda c: c.file("c.yaml", "association:\n  defer_ratio: .inf\n")), ("field 'association.defer_ratio': inf",)),
    Case("config-gamma-o-nan", "run", _run(config=lambda c: c.file("c.yaml", "association:\n  gamma_o: .nan\n")), ("field 'association.gamma_o': nan",)),
    Case("config-closure-iterations-1e6", "run", _run(config=lambda c: c.file("c.yaml", "backend:\n  closure_iterations: 1000000\n")), ("field 'backend.closure_iterations': 1000000: input should be less than or equal to 100",)),
    Case("config-far-scan-tests-1e8", "run", _run(config=lambda c: c.file("c.yaml", "association:\n  far_scan_tests: 100000000\n")), ("field 'association.far_scan_tests': 100000000",)),
    Case("config-angle-tolerance-1e-300", "run", _run(config=lambda c: c.file("c.yaml", "association:\n  angle_tolerance: 1.0e-300\n")), ("field 'association.angle_tolerance': 1e-300",)),
    Case("config-strategy-wrong-type", "run", _run(config=lambda c: c.file("c.yaml", "exploration:\n  strategy: 3\n")), ("field 'exploration.strategy': 3",)),
    # run options
    Case("run-seed-negative", "run", _run("--seed", "-1"), ("option '--seed': -1: must be an integer in [0, 2**128)",)),
    Case("run-uncertainty-nan", "run", _run("--uncertainty", "nan"), ("option '--uncertainty'", "finite")),
    Case("run-uncertainty-50", "run", _run("--uncertainty", "50"), ("option '--uncertainty': 50.0: must be in [0, 1)",)),
    Case("run-uncertainty-negative", "run", _run("--uncertainty", "-0.1"), ("option '--uncertainty'",)),
    Case("run-systematic-three", "run", _run("--systematic", "1,1,1"), ("option '--systematic': expected ED,EB",)),
    Case("run-systematic-out-of-bounds", "run", _run("--systematic", "3,1"), ("option '--systematic'", "[0.5, 2]")),
    Case("run-systematic-zero", "run", _run("--systematic", "0,1"), ("option '--systematic'",)),
    Case("run-start-nan", "run", _run("--start", "1,nan"), ("option '--start': expected X,Y",)),
    Case("run-start-off-map", "run", _run("--start", "1e9,1e9"), ("start",)),
    Case("run-strategy-unknown", "run", _run("--strategy", "bfs"), ("field 'exploration.strategy': 'bfs'",)),
    Case("run-blocks-unknown", "run", lambda c: ["run", "--blocks", "same", "--out", c.out], ("option '--blocks': must be varied or identical",)),
    Case("run-log-compression-unknown", "run", _run("--log-compression", "bz2"), ("option '--log-compression': 'bz2': unknown compression",)),
    Case("run-size-negative", "run", lambda c: ["run", "--size-m", "-1", "--out", c.out, "--no-progress"], ("hse: option 'size_m' must be > 0",)),
    Case("run-nodes-two", "run", lambda c: ["run", "--nodes", "2", "--out", c.out, "--no-progress"], ("hse: option 'nodes' must be >= 4",)),
    # world options
    Case("world-size-40000", "world", lambda c: ["world", "hse", "--size-m", "40000", "--out", c.out], ("hse: option 'size_m'=40000 at resolution 2 gives 2e+04 cells a side; at most 7745", "refused before allocating")),
    Case("world-size-1e308", "world", lambda c: ["world", "hse", "--size-m", "1e308", "--out", c.out], ("hse: option 'size_m'=1e+308",)),
    Case("world-resolution-1e-300", "world", lambda c: ["world", "hse", "--resolution", "1e-300", "--out", c.out], ("hse: option 'resolution': 1e-300: must be in [0.0001, 10000]",)),
    Case("world-resolution-1e300", "world", lambda c: ["world", "hse", "--resolution", "1e300", "--out", c.out], ("hse: option 'resolution': 1e+300",)),
    Case("world-seed-negative", "world", lambda c: ["world", "hse", "--seed", "-1", "--out", c.out], ("hse: option 'seed' must be >= 0",)),
    # --out
    Case("out-is-a-file", "run", lambda c: ["run", "--map", c.map, "--out", c.out / "summary.json"], ("summary.json: --out: exists and is not a directory",)),
    Case("out-holds-other-files", "run", lambda c: (c.file("../out/notes.txt", "mine"), ["run", "--map", c.map, "--out", c.out])[1], ("--out: holds 'notes.txt', which 'hsslam run' does not write",)),
    Case("out-of-another-command", "run", lambda c: ["gvg", c.map, "--out", c.out], ("--out: holds 'associations.csv', which 'hsslam gvg' does not write",)),
    Case("out-is-a-symlink", "run", _symlinked_out, ("link: --out: is a symbolic link",)),
    Case("replay-into-its-own-run", "run", lambda c: (shutil.copy(c.log, c.out / "run.mcap"), ["replay", c.out / "run.mcap", "--out", c.out])[1], ("--out: is the directory of the run log being replayed",)),
    # run logs
    Case("log-missing", "run", _replay(lambda c: c.run_dir / "none.mcap"), ("none.mcap: run log not found",)),
    Case("log-fifo", "run", _replay(lambda c: c.fifo("f.mcap")), ("f.mcap: run log is a FIFO, not a regular file",)),
    Case("log-directory", "run", _replay(lambda c: c.run_dir), ("run: run log is a directory",)),
    Case("log-not-mcap", "run", _replay(lambda c: c.file("junk.mcap", b"\x00junk" * 100)), ("junk.mcap: not an MCAP file",)),
    Case("log-empty", "run", _replay(lambda c: c.file("empty.mcap", b"")), ("empty.mcap: truncated at byte 0", "nothing to replay")),
    Case("log-json-nested-100000", "run", _replay(lambda c: _raw_log(c, "deep.mcap", b"[" * 100_000 + b"]" * 100_000)), ("deep.mcap: /hsslam/header message", "nested too deep")),
    Case("log-bad-json", "run", _replay(lambda c: _raw_log(c, "bad.mcap", b"{not json")), ("bad.mcap: /hsslam/header message", "bad JSON")),
    Case("log-newer-schema", "run", _replay(lambda c: _raw_log(c, "new.mcap", b'{"schema_version": 99}')), ("new.mcap: schema version 99 is newer",)),
    Case("log-chunk-bomb", "run", _replay(_chunk_bomb), ("bomb.mcap: Chunk record at byte", "uncompressed_size 1099511627776: exceeds")),
    Case("log-no-traversals", "run", _replay(lambda c: c.log_with("start.mcap", traversals=lambda ts: [])), ("start.mcap: no traversals", "nothing to replay")),
    Case("log-map-without-sha256", "run", _replay(lambda c: c.log_with("nohash.mcap", world=lambda h: {"kind": "map", "path": "../world/map.yaml"})), ("nohash.mcap: header field 'world.sha256': None: a log's map must be pinned",)),
    Case("log-map-of-another-world", "run", _replay(lambda c: c.log_with("other.mcap", world=lambda h: {**h.world, "path": "../m.yaml"}) if c.map_yaml(origin="[5.0, 0.0, 0.0]") else None), ("other.mcap: map", "differs from the run log's map (sha256")),
    Case("log-map-names-a-private-file", "run", _replay(lambda c: (c.file("secret.txt", "resolution: hunter2\n"), c.log_with("peek.mcap", world=lambda h: {**h.world, "path": "../secret.txt"}))[1]), ("peek.mcap: map", "differs from the run log's map")),
    Case("log-map-not-beside-the-log", "run", _replay(lambda c: c.log_with("moved.mcap", world=lambda h: {**h.world, "path": "map.yaml"})), ("moved.mcap: header field 'world.path'", "map file not found (resolved against the log's directory); pass --map")),
    Case("log-world-kind-unknown", "run", _replay(lambda c: c.log_with("kind.mcap", world=lambda h: {"kind": "moon"})), ("kind.mcap: header field 'world' has unknown kind 'moon'",)),
    Case("log-generated-world-with-map", "run", _replay(lambda c: c.log_with("hse.mcap", world=lambda h: {"kind": "hse", "size_m": 300.0, "nodes": 8, "seed": 0}), "--map", str(SMALL_MAP / "map.yaml")), ("hse.mcap: the log was recorded in a generated world",)),
    Case("log-nan-odometry", "run", _replay(lambda c: c.log_with("nan.mcap", traversals=_traversal_change(odometry=np.array([np.nan, 0.0, 0.0])))), ("nan.mcap: traversal 0: field 'odometry'", "field 'odometry': [nan 0. 0.]: must be 3 finite numbers")),
    Case("log-negative-covariance", "run", _replay(lambda c: c.log_with("cov.mcap", traversals=_traversal_change(covariance=-np.eye(3)))), ("cov.mcap: traversal 0: field 'covariance'", "field 'covariance'", "must be positive semi-definite")),
    Case("log-empty-scan", "run", _replay(lambda c: c.log_with("scan.mcap", traversals=_scan_change(ranges=np.zeros(0)))), ("scan.mcap: traversal 0: arrival: field 'scan.ranges'", "field 'scan.ranges': []: must be a non-empty list")),
    Case("log-robot-without-k-r", "run", _replay(lambda c: c.log_with("kr.mcap", robot=lambda r: {k: v for k, v in r.items() if k != "k_r"})), ("kr.mcap: header field 'robot.k_r': missing",)),
    Case("replay-config-alias", "run", _replay(lambda c: c.log, "--config", "ALIAS"), ("not valid YAML", "aliases are refused")),
    # sweeps
    Case("sweep-csv-binary-appended", "sweep", _sweep(tamper=lambda c: _edit_table(c, lambda d: d + b"\xff\xfe\x00binary\n")), ("sweep.csv: sweep table is not UTF-8 text (byte 0xff",)),
    Case("sweep-csv-edited-key", "sweep", _sweep(tamper=lambda c: _edit_table(c, _edit_key)), ("sweep.csv: line 2: column 'key'", "the table was edited")),
    Case("sweep-csv-bad-value", "sweep", _sweep(tamper=lambda c: _edit_table(c, _edit_value)), ("sweep.csv: line 2: column 'uncertainty' has a bad value 'abc'",)),
    Case("sweep-csv-other-header", "sweep", _sweep(tamper=lambda c: _edit_table(c, lambda d: b"key,other\n" + d.split(b"\n", 1)[1])), ("sweep.csv: not a sweep table of this hsslam version",)),
    Case("sweep-json-not-utf8", "sweep", _sweep(tamper=lambda c: (c.out / "sweep.json").write_bytes(b'{"w\xff": 1}')), ("sweep.json: sweep.json is not UTF-8",)),
    Case("sweep-json-nested-deep", "sweep", _sweep(tamper=lambda c: (c.out / "sweep.json").write_text("[" * 100_000 + "]" * 100_000)), ("sweep.json: unreadable (nested too deep)",)),
    Case("sweep-json-a-list", "sweep", _sweep(tamper=lambda c: (c.out / "sweep.json").write_text("[]")), ("sweep.json: not a sweep.json (a list",)),
    Case("sweep-of-another-root-seed", "sweep", _sweep("--root-seed", "5"), ("sweep.json: this directory holds a sweep of another root seed",)),
    Case("sweep-out-is-a-run", "run", lambda c: ["sweep", "--map", c.map, "--seeds", "1", "--out", c.out], ("--out: holds 'associations.csv', which 'hsslam sweep' does not write",)),
    Case("sweep-workers-zero", "sweep", _sweep("--workers", "0"), ("option '--workers': must be >= 1, got 0",)),
    Case("sweep-timeout-zero", "sweep", _sweep("--timeout", "0"), ("option '--timeout': must be > 0 seconds",)),
    Case("sweep-executor-unknown", "sweep", _sweep("--executor", "threads"), ("option '--executor': unknown executor 'threads'",)),
    Case("sweep-scheduler-no-scheme", "sweep", _sweep("--scheduler", "localhost:8786"), ("option '--scheduler': expected an address like tcp://HOST:PORT",)),
    Case("sweep-seeds-zero", "sweep", _sweep("--seeds", "0"), ("sweep: seeds must be >= 1, got 0",)),
    Case("sweep-root-seed-negative", "sweep", _sweep("--root-seed", "-1"), ("sweep: root seed must be >= 0, got -1",)),
    Case("sweep-world-seed-negative", "sweep", _sweep("--world-seed", "-1"), ("option '--world-seed': -1: must be >= 0",)),
    Case("sweep-uncertainty-nan", "sweep", _sweep("--uncertainty", "0,nan"), ("option '--uncertainty': 'nan' in '0,nan'",)),
    Case("sweep-systematic-malformed", "sweep", _sweep("--systematic", "1,1;3"), ("option '--systematic': expected ED,EB",)),
    # perception faults and injected closures (issue 14)
    Case("run-missed-nodes-above-1", "run", _run("--missed-nodes", "1.5"), ("option '--missed-nodes': 1.5: must be a probability in [0, 1]",)),
    Case("run-spurious-nodes-nan", "run", _run("--spurious-nodes", "nan"), ("option '--spurious-nodes': nan: must be a probability in [0, 1]",)),
    Case("run-degree-errors-negative", "run", _run("--degree-errors", "-0.1"), ("option '--degree-errors': -0.1: must be a probability",)),
    Case("run-clutter-inf", "run", _run("--clutter", "inf"), ("option '--clutter': inf: must be a probability",)),
    Case("run-stop-jitter-negative", "run", _run("--stop-jitter", "-2"), ("option '--stop-jitter': -2.0: must be a finite number >= 0 (metres)",)),
    Case("run-stop-jitter-nan", "run", _run("--stop-jitter", "nan"), ("option '--stop-jitter': nan: must be a finite number >= 0",)),
    Case("run-inject-negative", "run", _run("--inject-false-closures", "-1"), ("option '--inject-false-closures': -1: must be an integer in [0, 1000]",)),
    Case("run-inject-with-robust", "run", _run("--inject-false-closures", "2", "--associator", "robust"), ("injection.false_closures needs association.associator mlda",)),
    Case("sweep-degree-errors-2", "sweep", _sweep("--degree-errors", "2"), ("option '--degree-errors': 2.0: must be a probability in [0, 1]",)),
    Case("sweep-stop-jitter-negative", "sweep", _sweep("--stop-jitter", "-0.5"), ("option '--stop-jitter': -0.5: must be a finite number >= 0",)),
    Case("sweep-inject-too-many", "sweep", _sweep("--inject-false-closures", "5000"), ("option '--inject-false-closures': 5000",)),
    Case("sweep-of-other-faults", "sweep", _sweep("--clutter", "0.1"), ("sweep.json: this directory holds a sweep of another set of perception faults",)),
]  # fmt: skip


def _args(case: Case, c: Ctx) -> list[str]:
    args = [str(a) for a in case.args(c)]
    if "ALIAS" in args:
        args[args.index("ALIAS")] = str(c.file("alias.yaml", _alias_bomb(8)))
    return args


def _check_message(text: str, expect: tuple[str, ...]) -> None:
    assert "Traceback" not in text
    lines = text.splitlines()
    assert len(lines) == 1, text[:2000]
    line = lines[0]
    assert line.startswith("hsslam: error: ") and len(line) <= MAX_MESSAGE, line
    for part in expect:
        assert part in line, (part, line)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_input_is_one_line_exit_1_and_changes_nothing(case, tmp_path, capsys, sweep_dir):
    ctx = Ctx(tmp_path, case.kind, sweep_dir)
    args = _args(case, ctx)  # builds the inputs (and any tampering with the earlier result)
    before = _snapshot(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning would be a second line on stderr
        code = main(args)
    out, err = capsys.readouterr()
    assert code == 1, (out, err)
    _check_message(err, case.expect)
    after = _snapshot(tmp_path)
    changed = [k for k, v in before.items() if after.get(k) != v]
    added = [k for k in after if k not in before and k.startswith("out")]
    assert not changed and not added, (changed, added)


# -- the library API --------------------------------------------------------------------------


def _lib_extract_gvg_array():
    from hsslam.gvg import extract_gvg

    extract_gvg(np.zeros((20, 20)))


def _lib_grid(resolution=1.0, origin=(0.0, 0.0, 0.0)):
    from hsslam.world import OccupancyGrid

    OccupancyGrid(np.zeros((4, 4), np.int8), resolution, origin)


def _lib_config_inf():
    from hsslam.config import SLAMConfig

    SLAMConfig.from_dict({"backend": {"closure_chi2": float("inf")}}, source="mine")


def _lib_config_with_inf():
    from hsslam.config import SLAMConfig

    SLAMConfig().with_overrides(defer_ratio=float("inf"))


def _lib_run_seed():
    from hsslam.pipeline import WorldSpec, run

    run(WorldSpec(map=SMALL_MAP / "map.yaml"), seed=-1, out=None, progress=False)


def _lib_run_compression():
    from hsslam.pipeline import WorldSpec, run

    run(WorldSpec(map=SMALL_MAP / "map.yaml"), out=None, log_compression="gzip")


def _lib_hse_size():
    from hsslam.world import hse

    hse(size_m=40_000.0)


def _lib_read_log_fifo(tmp: Path):
    from hsslam.logs import read_run_log

    os.mkfifo(tmp / "f.mcap")
    read_run_log(tmp / "f.mcap")


def _lib_load_map_fifo(tmp: Path):
    from hsslam.world import load_map

    os.mkfifo(tmp / "m.yaml")
    load_map(tmp / "m.yaml")


def _lib_from_yaml_alias(tmp: Path):
    from hsslam.config import SLAMConfig

    (tmp / "c.yaml").write_text(_alias_bomb(9))
    SLAMConfig.from_yaml(tmp / "c.yaml")


def _lib_load_map_max_cells(tmp: Path):
    from hsslam.world import load_map

    load_map(SMALL_MAP / "map.yaml", max_cells=100)


def _lib_uncertainty():
    from hsslam.robot.params import check_uncertainty

    check_uncertainty(float("inf"))


LIBRARY = [
    ("extract-gvg-of-an-array", _lib_extract_gvg_array, "GVGError", "argument 'grid': a numpy.ndarray: must be an hsslam.world.OccupancyGrid"),
    ("grid-resolution-1e300", lambda: _lib_grid(resolution=1e300), "MapError", "grid: field 'resolution': 1e+300"),
    ("grid-resolution-1e-300", lambda: _lib_grid(resolution=1e-300), "MapError", "grid: field 'resolution': 1e-300"),
    ("grid-origin-1e308", lambda: _lib_grid(origin=(1e308, 0.0, 0.0)), "MapError", "grid: field 'origin'"),
    ("config-dict-inf", _lib_config_inf, "ConfigError", "mine: field 'backend.closure_chi2': inf"),
    ("config-override-inf", _lib_config_with_inf, "ConfigError", "field 'association.defer_ratio': inf"),
    ("run-seed-negative", _lib_run_seed, "RobotError", "run: seed: -1"),
    ("run-compression-unknown", _lib_run_compression, "LogError", "run: log_compression: 'gzip'"),
    ("hse-size-40000", _lib_hse_size, "WorldError", "refused before allocating"),
    ("read-run-log-fifo", _lib_read_log_fifo, "LogError", "f.mcap: run log is a FIFO"),
    ("load-map-fifo", _lib_load_map_fifo, "MapError", "m.yaml: map yaml is a FIFO"),
    ("config-from-yaml-alias-bomb", _lib_from_yaml_alias, "ConfigError", "aliases are refused"),
    ("load-map-over-max-cells", _lib_load_map_max_cells, "MapError", "exceeds the limit of 100 cells"),
    ("uncertainty-inf", _lib_uncertainty, "RobotError", "must be a finite number"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "call", "error", "expect"), LIBRARY, ids=[x[0] for x in LIBRARY])
def test_library_refuses_hostile_input_in_one_line(name, call, error, expect, tmp_path):
    before = _snapshot(tmp_path)
    with pytest.raises(HSSLAMError) as info:
        call(tmp_path) if call.__code__.co_argcount else call()
    assert type(info.value).__name__ == error
    _check_message(f"hsslam: error: {info.value}", (expect,))
    after = _snapshot(tmp_path)
    assert all(after.get(k) == v for k, v in before.items())


# -- valid input that was refused -------------------------------------------------------------


def test_yaml_12_numbers_are_numbers(tmp_path):
    from hsslam.world import load_map

    shutil.copy(SMALL_MAP / "map.pgm", tmp_path / "map.pgm")
    text = (SMALL_MAP / "map.yaml").read_text().replace("resolution: 2.0", "resolution: 2e0")
    (tmp_path / "map.yaml").write_text(text.replace("- 0.0\n", "- 1e3\n", 1))
    grid = load_map(tmp_path / "map.yaml")
    assert grid.resolution == 2.0 and grid.origin == (1000.0, 0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_any_float_written_as_yaml_12_reads_back(x):
    import yaml

    from hsslam.safeio import SafeLoader

    for text in (repr(x), f"{x:e}", f"{x:E}"):
        assert yaml.load(f"v: {text}\n", Loader=SafeLoader) == {"v": float(text)}


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=40))
def test_plain_text_is_never_an_alias_or_an_object(text):
    import yaml

    from hsslam.safeio import SafeLoader

    try:
        value = yaml.load(text, Loader=SafeLoader)
    except yaml.YAMLError:
        return
    assert isinstance(value, str | int | float | bool | list | dict | type(None) | bytes) or (
        type(value).__module__ == "datetime"
    )


def test_a_1_bit_png_reads_as_the_same_map(tmp_path):
    from hsslam.world import load_map

    pgm = np.asarray(Image.open(SMALL_MAP / "map.pgm"))
    Image.fromarray(pgm > 128).save(tmp_path / "map.png")  # mode "1"
    assert Image.open(tmp_path / "map.png").mode == "1"
    text = (SMALL_MAP / "map.yaml").read_text().replace("map.pgm", "map.png")
    (tmp_path / "map.yaml").write_text(text)
    one_bit, grey = load_map(tmp_path / "map.yaml"), load_map(SMALL_MAP / "map.yaml")
    assert np.array_equal(one_bit.cells, grey.cells)


def test_a_log_replays_from_any_directory_by_its_own_relative_map_path(tmp_path, monkeypatch):
    from hsslam.pipeline import replay

    shutil.copytree(SMALL_MAP, tmp_path / "small_world")
    shutil.copytree(SMALL_RUN, tmp_path / "small_run")
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    report = replay(Path("../small_run/run.mcap"), out=Path("r"), progress=False)
    assert report.status == "complete" and (tmp_path / "cwd" / "r" / "summary.json").is_file()


def test_at_least_sixty_hostile_cases():
    assert len(CASES) + len(LIBRARY) >= 60


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=2000))
def test_any_error_message_prints_as_one_short_line(text):
    from hsslam.cli import MAX_ERROR_LINE, one_line

    line = f"hsslam: error: {one_line(text)}"
    assert "\n" not in line and "\r" not in line and len(line) <= MAX_ERROR_LINE
    if len(" ".join(text.split())) <= MAX_ERROR_LINE - len("hsslam: error: "):
        assert line == f"hsslam: error: {' '.join(text.split())}"
