"""Runs and replays: the I/O around :class:`hsslam.slam.HSSLAM` (kept out of the algorithm).

:func:`run` reads as its steps: build the world and its GVG, make the robot and the
simulator, drive the SLAM live while logging every record, evaluate against ground truth,
write the outputs. :func:`replay` feeds the SLAM from a run log instead of the simulator.
Both return a frozen :class:`hsslam.eval.report.RunReport`, from which the outputs are
written (``summary.json`` is its :meth:`~hsslam.eval.report.RunReport.to_summary`).

Outputs in ``out``: ``summary.json``, ``associations.csv``, ``config.yaml``, ``run.mcap``
(live runs), ``graph.g2o``, ``trajectory.tum``, ``trajectory_gt.tum`` and ``map.png``;
``out`` is checked before the work starts and replaced as a whole when the new result is
complete (:mod:`hsslam.outdir`). A live run's ``run.mcap`` is stamped with simulated time
and, with the ``foxglove`` extra, holds a Foxglove scene of the run (:mod:`hsslam.scene`).

The two TUM files hold one row per pose of the robot at a node, the start first and then
every arrival in order, at the same time stamps: simulated seconds, the distance the robot
has truly driven since the start over ``RobotParams.speed_m_s``. ``trajectory.tum`` is the
estimate (the map node's pose composed with the robot's heading there, in the map frame);
``trajectory_gt.tum`` the truth (the true GVG node's position and the robot's true heading,
world frame). ``evo_ape tum trajectory_gt.tum trajectory.tum --align`` gives the summary's
``node_ate_m`` (see :mod:`hsslam.eval.metrics`).

A log without ground truth (no ``/hsslam/truth`` record before some traversal: a real
robot's) replays all the same: the map, ``graph.g2o``, ``trajectory.tum`` (stamped with the
*odometric* distance over the speed) and a summary with ``"ground_truth": false``, the reason
in ``ground_truth_note`` and every ground-truth figure (associations, success, map
correctness, true travel, the ATEs) ``null``; no ``trajectory_gt.tum``.
"""

from __future__ import annotations

import contextlib
import csv
import logging
import math
import os
import platform
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hsslam import __version__
from hsslam.config import SLAMConfig
from hsslam.errors import HSSLAMError, LogError, RobotError
from hsslam.eval.metrics import Arrival, PlaceTruth, RunMetrics, evaluate_run, place_xy
from hsslam.eval.report import RunReport, RunSetup
from hsslam.gvg import extract_gvg
from hsslam.gvg.graph import GVG
from hsslam.gvg.pieces import Piece, select_piece
from hsslam.logs import RunLogWriter, file_sha256, read_run_log
from hsslam.logs.topics import check_observation, check_traversal
from hsslam.logs.writer import check_compression
from hsslam.odometry import OdometryModel
from hsslam.outdir import staged
from hsslam.robot import RobotParams, Simulator
from hsslam.robot.faults import NO_FAULTS, PerceptionFaults
from hsslam.robot.kinematics import SystematicError
from hsslam.robot.params import check_seed, check_systematic, check_uncertainty
from hsslam.robot.records import Traversal, TraversalTruth
from hsslam.scene import SimClock, open_scene
from hsslam.slam import HSSLAM, SLAMError, SLAMReport
from hsslam.world import OccupancyGrid, hse, load_map

logger = logging.getLogger(__name__)


def map_reference(path: Path, relative_to: Path | None = None) -> dict[str, Any]:
    """A run log's reference to a map: its path and the SHA-256 of the yaml and of the image
    (two maps can share a yaml text and differ in the image). ``relative_to``: the directory
    the log is written in; the path is then written relative to it, which is what a replay
    resolves it against (see :meth:`WorldSpec.from_reference`)."""
    from hsslam.world.mapio import map_image_path

    image = map_image_path(path)
    shown = str(path) if relative_to is None else os.path.relpath(path, relative_to)
    return {
        "kind": "map",
        "path": shown,
        "sha256": file_sha256(path),
        "image_sha256": file_sha256(image),
    }


_MAP_HASHES = ("sha256", "image_sha256")


def check_map_reference(
    ref: dict[str, Any], path: Path, source: str, *, required: bool = False
) -> None:
    """Refuse to replay a log against a map other than the one it was recorded in.

    The yaml's hash is compared before the yaml is parsed, so a log cannot have any file the
    user can read parsed (and fragments of it echoed in an error) by naming it: only the file
    it pinned. ``required``: a reference without both hashes is refused too (a log's own map;
    an explicit ``--map`` is the user's choice and checked only against the hashes given)."""
    from hsslam.world.mapio import map_image_path

    for key in _MAP_HASHES:
        want = ref.get(key)
        if required and not isinstance(want, str):
            raise LogError(
                f"{source}: header field 'world.{key}': {str(want)[:20]}: a log's map must be "
                "pinned by its hash; pass --map to replay in a map of your choice"
            )
        if want is None:
            continue
        target = path if key == "sha256" else map_image_path(path)
        got = file_sha256(target)
        if want != got:
            raise LogError(
                f"{source}: map '{str(path)[:80]}' differs from the run log's map ({key} "
                f"{got[:12]}... against {str(want)[:12]}...): a log of another world"
            )


def start_of_reference(ref: dict[str, Any], source: str) -> tuple[float, float] | None:
    """The ``start`` of a world reference (``None`` when absent)."""
    start = ref.get("start")
    if start is None:
        return None
    try:
        x, y = (float(v) for v in start)
    except (TypeError, ValueError):
        raise LogError(
            f"{source}: header field 'world.start' must be [x, y] in metres, got {start!r}"
        ) from None
    return x, y


@dataclass(frozen=True)
class WorldSpec:
    """Which world: a ROS map file, or the generator's options (world seed ``seed``;
    ``blocks`` ``"varied"`` or ``"identical"``, ``layout`` ``"grid"`` or ``"sparse"``, see
    :mod:`hsslam.world.hse`); and where the robot starts: ``start`` ``(x, y)`` in world
    metres puts it on the GVG node nearest that point and has it explore that node's piece
    of the GVG, ``None`` on the lowest node id of the largest piece (see
    :mod:`hsslam.gvg.pieces`)."""

    map: Path | None = None
    size_m: float = 3700.0
    nodes: int = 240
    seed: int = 0
    resolution: float | None = None
    blocks: str = "varied"
    layout: str = "grid"
    start: tuple[float, float] | None = None

    def reference(self, relative_to: Path | None = None) -> dict[str, Any]:
        """The JSON reference written into a run log's header (``start`` only when set, so
        references of default starts read as before it existed); a map's path relative to
        ``relative_to`` (the log's directory) when given."""
        ref = self._world_reference(relative_to)
        if self.start is not None:
            ref["start"] = [float(self.start[0]), float(self.start[1])]
        return ref

    def _world_reference(self, relative_to: Path | None) -> dict[str, Any]:
        if self.map is not None:
            return map_reference(self.map, relative_to)
        ref: dict[str, Any] = {
            "kind": "hse",
            "size_m": self.size_m,
            "nodes": self.nodes,
            "seed": self.seed,
            "blocks": self.blocks,
            "layout": self.layout,
        }
        if self.resolution is not None:
            ref["resolution"] = self.resolution
        return ref

    @classmethod
    def from_reference(
        cls, ref: dict[str, Any], source: str, base: Path | None = None
    ) -> WorldSpec:
        """Inverse of :meth:`reference`; a generated world's ``blocks`` and ``layout``
        default to ``"varied"`` and ``"grid"`` (logs written before they existed).

        A map's relative path is resolved against ``base`` (the log's directory; the current
        directory when ``None``), and the map must have both hashes the reference gives, which
        it must give (:func:`check_map_reference` with ``required``): a log decides which
        file is read only by pinning it."""
        from hsslam.world.hse import BLOCKS, LAYOUTS

        kind = ref.get("kind")
        start = start_of_reference(ref, source)
        if kind == "hse":
            try:
                spec = cls(
                    None,
                    float(ref["size_m"]),
                    int(ref["nodes"]),
                    int(ref["seed"]),
                    None if ref.get("resolution") is None else float(ref["resolution"]),
                    str(ref.get("blocks", "varied")),
                    str(ref.get("layout", "grid")),
                    start,
                )
            except (KeyError, TypeError, ValueError) as exc:
                raise LogError(f"{source}: header field 'world' is malformed ({exc})") from None
            for name, allowed in (("blocks", BLOCKS), ("layout", LAYOUTS)):
                if getattr(spec, name) not in allowed:
                    raise LogError(
                        f"{source}: header field 'world.{name}' must be one of "
                        f"{', '.join(allowed)}, got {getattr(spec, name)!r}"
                    )
            return spec
        if kind == "map":
            path = Path(str(ref.get("path", "")))
            if base is not None and not path.is_absolute():
                path = base / path
            if not path.is_file():
                raise LogError(
                    f"{source}: header field 'world.path': '{str(path)[:80]}': map file not "
                    "found (resolved against the log's directory); pass --map"
                )
            check_map_reference(ref, path, source, required=True)
            return cls(map=path, start=start)
        raise LogError(f"{source}: header field 'world' has unknown kind {kind!r}")


#: The name :func:`run` and :func:`replay`'s result had before it was a frozen report.
RunResult = RunReport


def build_world(spec: WorldSpec) -> tuple[OccupancyGrid, GVG]:
    """The grid and the piece of its GVG that a run explores (see :func:`world_piece`)."""
    grid, piece = world_piece(spec)
    return grid, piece.gvg


def world_piece(spec: WorldSpec) -> tuple[OccupancyGrid, Piece]:
    """The grid and the piece of its GVG holding the start (``spec.start``, by default the
    largest piece), with the start node.

    The GVG is extracted with every component kept; lone segments (no meet node, a closed
    pocket of a scanned building) and the other pieces are left out. A GVG with no meet
    node is refused, and so is a start outside the map or far from every GVG node.
    """
    if spec.map is not None:
        grid = load_map(spec.map)
        name = str(spec.map)
    else:
        kwargs = {} if spec.resolution is None else {"resolution": spec.resolution}
        grid = hse(
            size_m=spec.size_m,
            nodes=spec.nodes,
            seed=spec.seed,
            blocks=spec.blocks,
            layout=spec.layout,
            **kwargs,
        )
        name = (
            f"hse(size_m={spec.size_m:g}, nodes={spec.nodes}, seed={spec.seed}, "
            f"blocks={spec.blocks}, layout={spec.layout})"
        )
    gvg = extract_gvg(grid, largest_only=False)
    return grid, select_piece(grid, gvg, spec.start, name=name)


def slam_for(
    params: RobotParams, config: SLAMConfig, map_resolution: float = 0.0, seed: int = 0
) -> HSSLAM:
    """The SLAM as the robot's owner would set it up: nominal wheelbase, no systematic error
    believed (it is estimated by the PC-method when present), the random-error coefficients
    of the odometry preset known (the paper's assumption), the factor floor
    (``backend.floor_cells``, ``backend.floor_heading``) and the scan test's cell term
    (``association.scan_cells``) on this map's resolution. The perception faults are not
    told (the SLAM copes or not); ``seed``, the run's, draws the injected false closures'
    schedule (``injection``)."""
    floor = (
        max(params.cov_floor[0], config.backend.floor_cells * map_resolution),
        max(params.cov_floor[1], config.backend.floor_heading),
    )
    model = OdometryModel(
        wheelbase=params.wheelbase,
        systematic=SystematicError(),
        k_r=params.k_r,
        k_l=params.k_l,
        floor=floor,
        stop_sigma=config.association.stop_sigma,
    )
    scan_sigma = math.hypot(params.range_sigma, config.association.scan_cells * map_resolution)
    return HSSLAM(config, model, angle_sigma=params.angle_sigma, range_sigma=scan_sigma, seed=seed)


def _progress(total: int | None, enabled: bool, desc: str):
    """A live run's bar counts arrivals with no total (RNNA drives as many edges as it needs,
    and the step limit is far off); a replay's counts its log's traversals."""
    from hsslam.progress import progress_bar

    return progress_bar(total, enabled, desc, "arrival")


class _Narrator:
    """A SLAM observer that logs a run as it goes: every arrival at DEBUG, re-calibrations,
    forks and commits of map hypotheses at INFO (read from the SLAM's own counters)."""

    def __init__(self, slam: HSSLAM) -> None:
        self.slam = slam
        self.calibrations = 0
        self.alive = 1
        self.commits = 0

    def __call__(self, t: Traversal, arrival: Arrival, decision: Any) -> None:
        logger.debug(
            "step %d: %s at map node %d, candidates %s",
            t.step,
            arrival.outcome,
            arrival.map_node,
            arrival.candidates or "-",
        )
        calibrations = self.slam.calibration.calibrations
        for c in calibrations[self.calibrations :]:
            logger.info(
                "step %d: PC-method calibration from %d round trips: E_d %.5f, E_b %.5f, "
                "k_r %.3g m, k_l %.3g m",
                c.step,
                c.round_trips,
                c.E_d,
                c.E_b,
                c.k_r,
                c.k_l,
            )
        self.calibrations = len(calibrations)
        stats = self.slam.hypotheses.stats()
        alive = len(self.slam.hypotheses.alive)
        if alive > 1 and alive != self.alive:
            logger.info("step %d: %d map hypotheses alive", t.step, alive)
        if stats.commits > self.commits:
            logger.info("step %d: committed to one map hypothesis", t.step)
        self.alive, self.commits = alive, stats.commits


def run(
    world: WorldSpec,
    *,
    uncertainty: float = 0.2,
    seed: int = 0,
    systematic: tuple[float, float] = (1.0, 1.0),
    config: SLAMConfig | None = None,
    out: Path | None,
    progress: bool = True,
    log_compression: str = "zstd",
    faults: PerceptionFaults = NO_FAULTS,
) -> RunReport:
    """A live run: simulate, map, log, evaluate, write outputs (see the module docstring).

    ``faults``: the robot's perception faults (:mod:`hsslam.robot.faults`, none by default),
    recorded in the log's header with the rest of the robot.

    With ``out=None`` nothing is written (no log, no files): what a sweep wants. The run log
    is zstd-compressed one chunk per record by default: as crash-safe as an unchunked log
    (each record is flushed as it is written), 2-3 times smaller, and indexed so that
    Foxglove can seek (``"none"`` or ``"lz4"`` also work).

    ``out`` is checked before the work starts and written atomically (see
    :mod:`hsslam.outdir`): a run that fails leaves an earlier result there untouched and its
    partial log in ``OUT.failed``."""
    config = config or SLAMConfig()
    check_uncertainty(uncertainty, "run: uncertainty")
    check_seed(seed, "run: seed")
    check_compression(log_compression, "run: log_compression")
    check_systematic(systematic, "run: systematic")
    if not isinstance(faults, PerceptionFaults):
        raise RobotError(f"run: faults: must be PerceptionFaults, got {type(faults).__name__}")
    settings = (uncertainty, seed, systematic, config, progress, log_compression, faults)
    if out is None:
        return _run_live(world, *settings, None)
    with staged(out, "run") as stage:
        result = _run_live(world, *settings, stage)
    return replace(result, out=out)


def _run_live(
    world: WorldSpec,
    uncertainty: float,
    seed: int,
    systematic: tuple[float, float],
    config: SLAMConfig,
    progress: bool,
    log_compression: str,
    faults: PerceptionFaults,
    out: Path | None,
) -> RunReport:
    """:func:`run`'s steps, writing into ``out`` (the staging directory) when given."""
    began = time.perf_counter()
    grid, piece = world_piece(world)
    gvg = piece.gvg
    params = RobotParams.from_uncertainty(uncertainty, gvg, systematic=systematic, faults=faults)
    sim = Simulator(grid, gvg, params, seed=seed, start_node=piece.start_node)
    slam = slam_for(params, config, grid.resolution, seed)
    slam.observers.append(_Narrator(slam))
    _log_setup("run", gvg, params, uncertainty)
    reference = world.reference(relative_to=out)  # the log's (and the summary's) directory
    header = {
        "world": reference,
        "robot": params.to_dict(),
        "seed": seed,
        "extra": {"config": config.model_dump(mode="json"), "uncertainty": uncertainty},
    }
    start_node = sim.node
    traversals: list[Traversal] = []
    status = "complete"
    limit = config.limits.traversals_per_edge * len(gvg.edges)
    growth = config.limits.map_growth
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    clock = SimClock(params.speed_m_s)  # log times: simulated seconds (hsslam.scene.clock)
    log = (
        RunLogWriter(out / "run.mcap", header, compression=log_compression, clock=clock)
        if out is not None
        else None
    )
    scene = None if log is None else open_scene(log, clock, grid, gvg, slam)
    with _closing(log), _progress(None, progress, "mapping") as bar:
        first = sim.observe()
        if log is not None:
            log.write_start(first)
        slam.start(first)
        if scene is not None:
            scene.start(first, sim.pose)
            slam.observers.append(scene)
        while True:
            move = slam.next_move()
            if move is None:
                break
            if len(traversals) >= limit:
                status = "step_limit"
                break
            if len(slam.belief) > growth * len(gvg):
                status = f"diverged: the map grew past {growth:g} x the world's nodes"
                break
            t = sim.traverse(move)
            clock.advance(_true_length(t))
            if log is not None:
                log.write_traversal(t)
            traversals.append(t)
            try:
                slam.process(t)
            except SLAMError as exc:
                status = f"diverged: {exc}"
                break
            bar.update(1)
            bar.set_postfix(
                nodes=len(slam.belief), open=slam.belief.n_open(), km=f"{slam.travel_m / 1e3:.1f}"
            )
        if scene is not None:
            scene.finish()
    setup = RunSetup(uncertainty, seed, systematic, reference, piece, params)
    ended = _Ending(status, truncated_log=False)
    return _finish(slam, traversals, start_node, grid, config, out, began, setup, ended)


@contextlib.contextmanager
def _closing(log: RunLogWriter | None) -> Iterator[None]:
    try:
        yield
    finally:
        if log is not None:
            log.close()


def replay(
    log_path: Path,
    *,
    config: SLAMConfig | None = None,
    out: Path,
    map_path: Path | None = None,
    progress: bool = True,
    overrides: Mapping[str, Any] | None = None,
) -> RunReport:
    """Feed the SLAM from a run log (the robot's recorded moves), with the log's config or
    ``config`` (then ``overrides``, :meth:`SLAMConfig.with_overrides`, on top); a log cut
    short replays up to its last complete record and says so.

    ``out`` is checked before the work starts (it may not be the log's own directory) and
    written atomically (see :mod:`hsslam.outdir`)."""
    with staged(out, "run", not_in=Path(log_path).parent) as stage:
        result = _replay(log_path, config, stage, map_path, progress, overrides or {})
    return replace(result, out=out)


def _replay(
    log_path: Path,
    config: SLAMConfig | None,
    out: Path,
    map_path: Path | None,
    progress: bool,
    overrides: Mapping[str, Any],
) -> RunReport:
    """:func:`replay`'s steps, writing into ``out`` (the staging directory)."""
    began = time.perf_counter()
    log = read_run_log(log_path)
    if log.header is None or log.start is None:
        # The truncation message names the file itself.
        raise LogError(
            f"{log.message or f'{log_path}: no header or start record'}; nothing to replay"
        )
    if not log.traversals:
        raise LogError(
            f"{log_path}: no traversals (a header and a start only"
            f"{'; ' + log.message if log.truncated else ''}); nothing to replay"
        )
    source = str(log_path)
    check_observation(log.start, f"{source}: start")
    for t in log.traversals:  # all before the work starts
        check_traversal(t, f"{source}: traversal {t.step}")
    ref = dict(log.header.world)
    if map_path is not None:
        if ref.get("kind") != "map":
            raise LogError(
                f"{source}: the log was recorded in a generated world ({ref}), not in map '{map_path}'"
            )
        check_map_reference(ref, map_path, source)
        world = WorldSpec(map=map_path, start=start_of_reference(ref, source))
    else:
        world = WorldSpec.from_reference(ref, source, base=Path(log_path).parent)
    grid, piece = world_piece(world)
    gvg = piece.gvg
    params = _robot_of(dict(log.header.robot), source)
    if config is None:
        stored = log.header.extra.get("config")
        config = (
            SLAMConfig.from_dict(stored, source=f"{source} header config")
            if stored
            else SLAMConfig()
        )
    config = config.with_overrides(**overrides) if overrides else config
    # The seed draws only the injected closures' schedule: a log's is read only for those.
    seed = _seed_of(log.header.seed, source) if config.injection.false_closures else 0
    slam = slam_for(params, config, grid.resolution, seed)
    slam.observers.append(_Narrator(slam))
    _log_setup(f"replay of {log_path}", gvg, params, log.header.extra.get("uncertainty"))
    slam.start(log.start)
    status = "complete"
    no_truth = _missing_truth(log.traversals)
    first_truth = log.traversals[0].truth if log.traversals and no_truth is None else None
    start_node = -1 if first_truth is None else first_truth.from_node
    done: list[Traversal] = []
    with _progress(len(log.traversals), progress, "replay") as bar:
        for t in log.traversals:
            try:
                slam.process(t)
            except SLAMError as exc:
                status = f"diverged: {exc}"
                break
            done.append(t)
            bar.update(1)
    if log.truncated:
        status = f"truncated log: {log.message}"
    setup = RunSetup(
        log.header.extra.get("uncertainty"),
        log.header.seed,
        (params.systematic.E_d, params.systematic.E_b),
        ref,
        piece,
        params,
        replay_of=str(log_path),
    )
    ended = _Ending(status, bool(log.truncated), no_truth)
    if start_node < 0:
        start_node = piece.start_node
    return _finish(slam, done, start_node, grid, config, out, began, setup, ended)


#: Robot fields a log must give: the encoders are integrated with the wheelbase and the
#: odometry's covariance is the wheels' random error; no default describes another robot.
LOG_ROBOT_FIELDS = ("wheelbase", "k_r", "k_l")


def _robot_of(robot: dict[str, Any], source: str) -> RobotParams:
    for name in LOG_ROBOT_FIELDS:
        if name not in robot:
            raise LogError(
                f"{source}: header field 'robot.{name}': missing: a log must give the robot's "
                f"{', '.join(LOG_ROBOT_FIELDS)} (no default describes another robot)"
            )
    return RobotParams.from_dict(robot)


def _seed_of(seed: Any, source: str) -> int:
    """A log header's seed as the SLAM's (it draws the injected closures' schedule): the
    run's, or 0 for a log without one (a real robot's)."""
    if seed is None:
        return 0
    return check_seed(seed, f"{source}: header field 'seed'")


def _log_setup(what: str, gvg: GVG, params: RobotParams, uncertainty: Any) -> None:
    logger.info(
        "%s: GVG of %d nodes and %d edges, median edge %.1f m; u = %s, k = %.3g m, "
        "true E_d %g, E_b %g",
        what,
        len(gvg),
        len(gvg.edges),
        gvg.median_edge_length() if gvg.edges else 0.0,
        uncertainty,
        params.k_r,
        params.systematic.E_d,
        params.systematic.E_b,
    )


def _missing_truth(traversals: list[Traversal]) -> str | None:
    """Why a log's traversals cannot be evaluated, or ``None`` when every one has its truth."""
    missing = [t.step for t in traversals if t.truth is None]
    if not missing:
        return None
    if len(missing) == len(traversals):
        return "the log has no ground truth records (topic /hsslam/truth)"
    return (
        f"{len(missing)} of {len(traversals)} traversals have no ground truth record "
        f"(the first at step {missing[0]})"
    )


@dataclass(frozen=True)
class _Ending:
    """How a run's loop ended: its status, whether its log was cut short, and why it cannot
    be evaluated (``None`` when every traversal has its truth)."""

    status: str
    truncated_log: bool
    no_truth: str | None = None


def _finish(
    slam: HSSLAM,
    traversals: list[Traversal],
    start_node: int,
    grid: OccupancyGrid,
    config: SLAMConfig,
    out: Path | None,
    began: float,
    setup: RunSetup,
    ended: _Ending,
) -> RunReport:
    """Evaluate the run, make its report and write the outputs into ``out`` (if any)."""
    gvg = setup.piece.gvg
    slam_report = slam.report()
    # A traversal the SLAM could not take (a run stopped as diverged) has no arrival.
    traversals = traversals[: len(slam_report.arrivals)]
    truths: list[int] = []
    metrics: RunMetrics | None = None
    travel: float | None = None
    if ended.no_truth is None:
        truths = [_truth_of(t).to_node for t in traversals]
        metrics = _evaluate(slam_report, truths, start_node, gvg, places_of(traversals))
        travel = float(sum(_true_length(t) for t in traversals))
    wall = time.perf_counter() - began
    logger.info(
        "%s after %d arrivals: %d map nodes, %d open, %.1f s",
        ended.status,
        len(traversals),
        slam_report.mapped_nodes,
        slam_report.open_nodes,
        wall,
    )
    if ended.no_truth is not None:
        logger.info("not evaluated: %s", ended.no_truth)
    report = RunReport(
        slam_report,
        metrics,
        travel,
        setup,
        ended.status,
        ended.truncated_log,
        config,
        wall,
        _versions(),
        ended.no_truth,
        slam,
        grid,
        gvg,
        tuple(traversals),
        tuple(truths),
        out,
    )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        _write_outputs(report, out)
        _write_trajectories(
            slam, traversals, start_node, gvg, setup.robot.speed_m_s, out, metrics is not None
        )
    return report


def _evaluate(
    report: SLAMReport, truths: list[int], start_node: int, gvg: GVG, places: PlaceTruth
) -> RunMetrics:
    return evaluate_run(
        list(report.arrivals),
        truths,
        start_node,
        list(report.map_edges),
        report.open_nodes == 0,
        report.estimates,
        gvg,
        places,
    )


def places_of(traversals: list[Traversal]) -> PlaceTruth:
    """The places beyond the GVG's nodes that the traversals' truth names (the phantoms
    reached) and the meet nodes each drove through undetected (see
    :mod:`hsslam.eval.metrics`)."""
    truths = [_truth_of(t) for t in traversals]
    phantoms = {t.phantom.place: t.phantom for t in truths if t.phantom is not None}
    passed = tuple(tuple(t.passed) for t in truths)
    return PlaceTruth(phantoms, passed if any(passed) else ())


def _truth_of(t: Traversal) -> TraversalTruth:
    if t.truth is None:  # callers check a log's truth first (_missing_truth)
        raise LogError(f"traversal {t.step}: no ground truth record")
    return t.truth


def _true_length(t: Traversal) -> float:
    wheels = np.asarray(_truth_of(t).wheels)
    return float(np.abs(wheels.sum(axis=1)).sum() / 2.0)


def _versions() -> dict[str, str]:
    import gtsam
    import networkx
    import scipy

    return {
        "hsslam": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "networkx": networkx.__version__,
        "gtsam": getattr(gtsam, "__version__", "4.3"),
    }


def _write_outputs(report: RunReport, out: Path) -> None:
    """``summary.json``, ``config.yaml``, ``associations.csv``, ``graph.g2o`` and
    ``map.png``."""
    (out / "summary.json").write_text(report.summary_json())
    report.config.to_yaml(out / "config.yaml")
    arrivals = list(report.slam_report.arrivals[: report.arrivals])
    truths = None if report.metrics is None else report.metrics.true_nodes_of_arrivals
    _write_associations(out / "associations.csv", arrivals, truths)
    report.slam.graph.write_g2o(out / "graph.g2o")
    from hsslam.plot import plot_run

    first = report.traversals[0].truth if report.traversals else None
    # Without truth the map frame is drawn from the world's start node, heading 0 (a guess).
    start_pose = (
        first.start_pose
        if first is not None
        else np.array([*report.gvg.node(report.setup.piece.start_node).xy, 0.0])
    )
    plot_run(
        report.grid,
        report.gvg,
        report.slam,
        np.asarray(start_pose),
        out / "map.png",
        report=report,
        metrics=report.metrics,
        phantoms=None if report.metrics is None else places_of(list(report.traversals)).phantoms,
    )


def _write_trajectories(
    slam: HSSLAM,
    traversals: list[Traversal],
    start_node: int,
    gvg: GVG,
    speed_m_s: float,
    out: Path,
    truth: bool = True,
) -> None:
    """``trajectory.tum`` and, with ``truth``, ``trajectory_gt.tum`` (see the module
    docstring)."""
    from hsslam.backend.tum import write_tum

    traj = slam.trajectory()
    n = min(len(traj), len(traversals) + 1)
    stamps = pose_times(traversals, speed_m_s, truth)[:n]
    write_tum(out / "trajectory.tum", traj[:n], stamps)
    if truth:
        gt = true_node_poses(traversals, start_node, gvg)[:n]
        write_tum(out / "trajectory_gt.tum", gt, stamps)


def pose_times(traversals: list[Traversal], speed_m_s: float, truth: bool = True) -> np.ndarray:
    """Time (seconds) of the robot at the start and at each arrival: the distance driven
    since the start (metres; the true distance, or the odometric one without ``truth``)
    over ``speed_m_s``."""
    lengths = (_true_length(t) if truth else t.length for t in traversals)
    return np.cumsum([0.0, *lengths]) / speed_m_s


def true_node_poses(traversals: list[Traversal], start_node: int, gvg: GVG) -> np.ndarray:
    """``(len(traversals) + 1, 3)`` world poses: the position of the true place the robot
    was at (the start, then each arrival: a GVG node's meet point, or a phantom's position,
    not where a jittered stop put it) and its true heading there (radians)."""
    truths = [_truth_of(t) for t in traversals]
    phantoms = places_of(traversals).phantoms
    headings = [float(truths[0].start_pose[2]) if truths else 0.0]
    headings += [float(truth.end_pose[2]) for truth in truths]
    nodes = [start_node, *(truth.to_node for truth in truths)]
    return np.array(
        [[*place_xy(n, gvg, phantoms), h] for n, h in zip(nodes, headings, strict=True)],
        dtype=float,
    )


def _write_associations(path: Path, arrivals: list[Arrival], truths: list[int] | None) -> None:
    """One row per arrival; ``true_node`` is empty without ground truth."""
    column: list[int | str] = [""] * len(arrivals) if truths is None else list(truths)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "through_unexplored", "outcome", "map_node", "true_node", "candidates"])
        for a, true in zip(arrivals, column, strict=True):
            cands = ";".join(f"{k}={v}" for k, v in a.candidates.items())
            w.writerow(
                [a.step, str(a.through_unexplored).lower(), a.outcome, a.map_node, true, cands]
            )


__all__ = [
    "HSSLAMError",
    "RunReport",
    "RunResult",
    "WorldSpec",
    "build_world",
    "replay",
    "run",
    "slam_for",
    "world_piece",
]
