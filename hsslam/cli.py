"""The ``hsslam`` command: thin wrappers that parse options, call the library, and turn every
:class:`~hsslam.errors.HSSLAMError` into one line on stderr and a non-zero exit status."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hsslam.errors import HSSLAMError

if TYPE_CHECKING:
    from hsslam.eval.report import RunReport

app = typer.Typer(
    name="hsslam",
    help="Topological SLAM in hyper-symmetric environments (GVG, RNNA, PC-method, MLDA).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
world_app = typer.Typer(help="Generate worlds.", no_args_is_help=True)
app.add_typer(world_app, name="world")


def _print_version(value: bool) -> None:
    if value:
        from hsslam import __version__

        typer.echo(f"hsslam {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    verbose: Annotated[
        int,
        typer.Option(
            "--verbose",
            "-v",
            count=True,
            help="Log what the run does on stderr: -v the milestones, -vv every arrival.",
        ),
    ] = 0,
    quiet: Annotated[
        bool,
        typer.Option("--quiet", "-q", help="Log errors only, and draw no progress bar."),
    ] = False,
) -> None:
    _configure_logging(logging.ERROR if quiet else _LEVELS[min(verbose, 2)])


_LEVELS = (logging.WARNING, logging.INFO, logging.DEBUG)


class _CLIHandler(logging.StreamHandler):
    """The handler the command installs on the ``hsslam`` logger (one, replaced per call)."""


def _configure_logging(level: int) -> None:
    """Log records of ``level`` and above from the library to stderr, one line each."""
    _reset_logging()
    log = logging.getLogger("hsslam")
    handler = _CLIHandler(sys.stderr)
    fmt = "hsslam: %(levelname)s: %(message)s"
    if level <= logging.DEBUG:
        fmt = "hsslam: %(levelname)s: %(name)s: %(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    log.addHandler(handler)
    log.setLevel(level)


def _reset_logging() -> None:
    """Undo :func:`_configure_logging` (a command run in-process leaves no handler behind)."""
    log = logging.getLogger("hsslam")
    for old in [h for h in log.handlers if isinstance(h, _CLIHandler)]:
        log.removeHandler(old)
    log.setLevel(logging.NOTSET)


OutDir = Annotated[Path, typer.Option("--out", help="Output directory (created if missing).")]
Blocks = Annotated[
    str,
    typer.Option(
        help="Generated world's blocks: varied (each its own rough walls) or identical "
        "(copies of one block: crossings of a kind give the same scan)."
    ),
]
Layout = Annotated[
    str,
    typer.Option(
        help="Generated world's streets: grid (a lattice with merged blocks and alleys) or "
        "sparse (a spanning tree of the lattice plus a few loops)."
    ),
]


Associator = Annotated[
    str | None,
    typer.Option(
        help="mlda, or robust: every deterministic candidate as a robust closure (default: "
        "config's association.associator)."
    ),
]
RobustKernelOption = Annotated[
    str | None,
    typer.Option(help="With --associator robust: dcs, gnc, switchable or pcm (default: config's)."),
]


MissedNodes = Annotated[
    float,
    typer.Option(
        help="Fault: probability that the robot drives through a meet node undetected (the "
        "SLAM sees one longer edge)."
    ),
]
SpuriousNodes = Annotated[
    float,
    typer.Option(help="Fault: probability that an edge holds a spurious degree-2 node."),
]
DegreeErrors = Annotated[
    float,
    typer.Option(
        help="Fault: probability that an arrival misses a branch or sees a false one (a short "
        "dead end when driven)."
    ),
]
StopJitter = Annotated[
    float,
    typer.Option(
        "--stop-jitter",
        metavar="SIGMA_M",
        help="Fault: standard deviation (m, per axis) of where the robot stops around a meet "
        "point.",
    ),
]
Clutter = Annotated[
    float,
    typer.Option(help="Fault: share of scan beams that hit a moving obstacle (a short range)."),
]
InjectFalseClosures = Annotated[
    int | None,
    typer.Option(
        metavar="N",
        help="Force N wrong matches at seeded arrivals after the first closure (config's "
        "injection.false_closures; default: the config's).",
    ),
]


def _faults(
    missed_nodes: float,
    spurious_nodes: float,
    degree_errors: float,
    stop_jitter: float,
    clutter: float,
):
    """The robot's perception faults from the command line, each checked under its option's
    name before any work is done."""
    from hsslam.robot.faults import PerceptionFaults, check_probability, check_sigma

    return PerceptionFaults(
        missed_nodes=check_probability(missed_nodes, "option '--missed-nodes'"),
        spurious_nodes=check_probability(spurious_nodes, "option '--spurious-nodes'"),
        degree_errors=check_probability(degree_errors, "option '--degree-errors'"),
        stop_jitter=check_sigma(stop_jitter, "option '--stop-jitter'"),
        clutter=check_probability(clutter, "option '--clutter'"),
    )


def _check_injection(n: int | None) -> None:
    from hsslam.errors import ConfigError

    if n is not None and not 0 <= n <= 1000:
        raise ConfigError(f"option '--inject-false-closures': {n}: must be an integer in [0, 1000]")


def _check_kinds(blocks: str, layout: str) -> None:
    """Refuse an unknown ``--blocks`` or ``--layout`` before any work is done."""
    from hsslam.errors import ConfigError
    from hsslam.world.hse import BLOCKS, LAYOUTS

    for name, value, allowed in (("blocks", blocks, BLOCKS), ("layout", layout, LAYOUTS)):
        if value not in allowed:
            raise ConfigError(f"option '--{name}': must be {' or '.join(allowed)}, got {value!r}")


@world_app.command("hse")
def world_hse(
    out: OutDir,
    size_m: Annotated[float, typer.Option(help="World edge length in metres.")] = 3700.0,
    nodes: Annotated[int, typer.Option(help="Requested number of GVG meet nodes.")] = 240,
    seed: Annotated[int, typer.Option(help="World seed.")] = 0,
    resolution: Annotated[
        float | None, typer.Option(help="Metres per cell (default: the generator's).")
    ] = None,
    blocks: Blocks = "varied",
    layout: Layout = "grid",
) -> None:
    """Generate a hyper-symmetric world and write OUT/map.yaml + OUT/map.pgm."""
    from hsslam.outdir import staged
    from hsslam.world import hse, save_map

    _check_kinds(blocks, layout)
    kwargs = {} if resolution is None else {"resolution": resolution}
    with staged(out, "world") as stage:
        grid = hse(size_m=size_m, nodes=nodes, seed=seed, blocks=blocks, layout=layout, **kwargs)
        save_map(grid, stage / "map.yaml")
    path = out / "map.yaml"
    rows, cols = grid.shape
    typer.echo(f"wrote {path} ({cols} x {rows} cells at {grid.resolution:g} m)")


@app.command("gvg")
def gvg_command(
    map_yaml: Annotated[Path, typer.Argument(help="A ROS map_server map.yaml.")],
    out: OutDir,
) -> None:
    """Extract the GVG of a map: OUT/gvg.json and OUT/gvg.png, and print node counts by degree."""
    from hsslam.gvg import extract_gvg, save_gvg_json
    from hsslam.outdir import staged
    from hsslam.plot import plot_gvg
    from hsslam.world import load_map

    with staged(out, "gvg") as stage:
        grid = load_map(map_yaml)
        gvg = extract_gvg(grid)
        save_gvg_json(gvg, stage / "gvg.json")
        plot_gvg(grid, gvg, stage / "gvg.png", title=str(map_yaml.name))
    counts = ", ".join(f"degree {d}: {n}" for d, n in gvg.degree_counts().items())
    typer.echo(
        f"{len(gvg)} nodes ({len(gvg.meet_nodes)} meet, {len(gvg.boundary_nodes)} boundary), "
        f"{len(gvg.edges)} edges; {counts}"
    )
    typer.echo(f"wrote {out / 'gvg.json'} and {out / 'gvg.png'}")


def _parse_systematic(text: str) -> tuple[float, float]:
    from hsslam.errors import ConfigError

    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or not all(v > 0 and v == v and v != float("inf") for v in values):
        raise ConfigError(
            f"option '--systematic': expected ED,EB (two positive numbers), got {text!r}"
        )
    return values[0], values[1]


def _parse_start(text: str | None) -> tuple[float, float] | None:
    from hsslam.errors import ConfigError

    if text is None:
        return None
    try:
        values = tuple(float(p) for p in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 2 or not all(v == v and abs(v) != float("inf") for v in values):
        raise ConfigError(
            f"option '--start': expected X,Y (two finite numbers, world metres), got {text!r}"
        )
    return values[0], values[1]


def _load_config(path: Path | None, **overrides: object):
    from hsslam.config import SLAMConfig

    base = SLAMConfig.from_yaml(path) if path is not None else SLAMConfig()
    return base.with_overrides(**overrides)


def _report(report: RunReport, out: Path) -> None:
    """The run's lines on the terminal, from its report's typed fields."""
    piece = report.setup.piece
    if piece.pieces > 1:
        typer.echo(
            f"mapped GVG piece {piece.rank + 1} of {piece.pieces} by size "
            f"({len(piece.gvg)} nodes, from node {piece.start_node}); "
            f"{piece.left_out} GVG nodes outside it left out"
        )
    s = report.slam_report
    m, travel = report.metrics, report.travel_length_m
    if m is not None and travel is not None:
        a = m.associations
        truth = (
            f"associations: {a.correct} correct, {a.false_match} false, "
            f"{a.missed_match} missed, {a.ambiguous} ambiguous; "
            f"success {100 * m.success_rate:.1f} %; "
            f"map {'correct' if m.map_correct else 'WRONG'}; "
            f"travel {travel / 1000:.1f} km; "
        )
        ate = f"node ATE {m.node_ate_m:.1f} m; "
    else:
        truth = f"no ground truth ({report.ground_truth_note}); "
        truth += f"odometric travel {s.odometric_travel_m / 1000:.1f} km; "
        ate = ""
    typer.echo(
        f"{s.mapped_nodes} nodes mapped of {report.gvg_nodes} GVG nodes, "
        f"{report.arrivals} arrivals; {truth}max open nodes {s.max_open_nodes}; "
        f"hypotheses alive at most {s.hypotheses.max_alive}; "
        f"{ate}{report.wall_time_s:.1f} s"
    )
    if m is not None and m.first_error is not None:
        typer.echo(
            f"first wrong association: number {m.first_error + 1} "
            f"({100 * m.clean_fraction:.1f} % of the world's edges mapped before it)"
        )
    inj = report.slam_report.injection
    if inj is not None:
        typer.echo(
            f"injected false closures: {inj.injected}, detected {inj.detected}, undone "
            f"{inj.undone}; arrivals to detect: "
            + (", ".join("-" if n is None else str(n) for n in inj.arrivals_to_detect) or "-")
        )
    if report.status != "complete":
        typer.echo(f"note: {report.status}", err=True)
    gt = ", trajectory_gt.tum" if report.ground_truth else ""
    typer.echo(
        f"wrote {out}/summary.json, associations.csv, map.png, graph.g2o, trajectory.tum{gt}"
    )


@app.command("run")
def run_command(
    out: OutDir,
    map_yaml: Annotated[
        Path | None, typer.Option("--map", help="A ROS map.yaml (default: generate an HSE).")
    ] = None,
    uncertainty: Annotated[
        float,
        typer.Option(help="Odometry uncertainty u: 1-sigma end error / length of a median edge."),
    ] = 0.2,
    strategy: Annotated[
        str | None,
        typer.Option(
            help="rnna, rnna_paper, rnna_compact, dfs or dfs_nearest (default: config's)."
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the world and of the simulation.")] = 0,
    systematic: Annotated[
        str, typer.Option(help="True E_d,E_b of the robot, unknown to the SLAM.")
    ] = "1,1",
    no_calibration: Annotated[
        bool, typer.Option("--no-calibration", help="Turn the PC-method off.")
    ] = False,
    config: Annotated[Path | None, typer.Option(help="SLAM config YAML.")] = None,
    size_m: Annotated[float, typer.Option(help="Generated world's edge (m).")] = 3700.0,
    nodes: Annotated[int, typer.Option(help="Generated world's meet nodes.")] = 240,
    blocks: Blocks = "identical",
    layout: Layout = "grid",
    start: Annotated[
        str | None,
        typer.Option(
            help="X,Y in world metres: start at the GVG node nearest this point and map its "
            "piece of the GVG (default: the largest piece)."
        ),
    ] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    log_compression: Annotated[
        str, typer.Option(help="run.mcap chunk compression: zstd, lz4 or none.")
    ] = "zstd",
    associator: Associator = None,
    robust_kernel: RobustKernelOption = None,
    missed_nodes: MissedNodes = 0.0,
    spurious_nodes: SpuriousNodes = 0.0,
    degree_errors: DegreeErrors = 0.0,
    stop_jitter: StopJitter = 0.0,
    clutter: Clutter = 0.0,
    inject_false_closures: InjectFalseClosures = None,
) -> None:
    """Simulate a robot mapping a world with HS-SLAM; write OUT/summary.json, run.mcap, map.png,
    graph.g2o, trajectory.tum, associations.csv and config.yaml."""
    from hsslam.errors import ConfigError
    from hsslam.logs.writer import check_compression
    from hsslam.pipeline import WorldSpec, run
    from hsslam.robot.params import check_seed, check_systematic, check_uncertainty

    if not (uncertainty >= 0 and uncertainty == uncertainty and uncertainty != float("inf")):
        raise ConfigError(
            f"option '--uncertainty': must be a finite number >= 0, got {uncertainty}"
        )
    check_uncertainty(uncertainty, "option '--uncertainty'")
    check_seed(seed, "option '--seed'")
    check_compression(log_compression, "option '--log-compression'")
    check_systematic(_parse_systematic(systematic), "option '--systematic'")
    _check_kinds(blocks, layout)
    faults = _faults(missed_nodes, spurious_nodes, degree_errors, stop_jitter, clutter)
    _check_injection(inject_false_closures)
    cfg = _load_config(
        config,
        strategy=strategy,
        calibration=False if no_calibration else None,
        associator=associator,
        robust_kernel=robust_kernel,
        inject_false_closures=inject_false_closures,
    )
    world = WorldSpec(
        map=map_yaml,
        size_m=size_m,
        nodes=nodes,
        seed=seed,
        blocks=blocks,
        layout=layout,
        start=_parse_start(start),
    )
    result = run(
        world,
        uncertainty=uncertainty,
        seed=seed,
        systematic=_parse_systematic(systematic),
        config=cfg,
        out=out,
        progress=progress,
        log_compression=log_compression,
        faults=faults,
    )
    _report(result, out)


@app.command("replay")
def replay_command(
    log: Annotated[Path, typer.Argument(help="A run.mcap written by 'hsslam run'.")],
    out: OutDir,
    config: Annotated[
        Path | None, typer.Option(help="SLAM config YAML (default: the one the log was run with).")
    ] = None,
    map_yaml: Annotated[
        Path | None, typer.Option("--map", help="The map the log was recorded in, if moved.")
    ] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    associator: Associator = None,
    robust_kernel: RobustKernelOption = None,
) -> None:
    """Run the SLAM again on a recorded run, with its own or another config."""
    from hsslam.config import SLAMConfig
    from hsslam.pipeline import replay

    cfg = SLAMConfig.from_yaml(config) if config is not None else None
    overrides = {"associator": associator, "robust_kernel": robust_kernel}
    result = replay(
        log, config=cfg, out=out, map_path=map_yaml, progress=progress, overrides=overrides
    )
    _report(result, out)


@app.command("sweep")
def sweep_command(
    out: OutDir,
    uncertainty: Annotated[
        str, typer.Option(help="Comma list of odometry uncertainties u (>= 0).")
    ] = "0,0.05,0.1,0.15,0.2",
    strategy: Annotated[
        str,
        typer.Option(
            help="Comma list of strategies (rnna, rnna_paper, rnna_compact, dfs, dfs_nearest)."
        ),
    ] = "rnna,dfs",
    seeds: Annotated[int, typer.Option(help="Seeds per grid point (one world each).")] = 10,
    systematic: Annotated[
        str, typer.Option(help="True E_d,E_b of the robot; several as ED,EB;ED,EB.")
    ] = "1,1",
    no_calibration: Annotated[
        bool, typer.Option("--no-calibration", help="Turn the PC-method off.")
    ] = False,
    workers: Annotated[
        int, typer.Option(help="Worker processes (local processes, or a Dask LocalCluster).")
    ] = 1,
    scheduler: Annotated[
        str | None, typer.Option(help="Address of a running Dask scheduler (tcp://HOST:PORT).")
    ] = None,
    executor: Annotated[
        str | None,
        typer.Option(
            help="serial, processes or dask (default: serial, processes with --workers > 1, "
            "dask with --scheduler)."
        ),
    ] = None,
    timeout: Annotated[
        float, typer.Option(help="Seconds to wait for the Dask scheduler to answer.")
    ] = 10.0,
    map_yaml: Annotated[
        Path | None, typer.Option("--map", help="A ROS map.yaml (default: generate HSEs).")
    ] = None,
    size_m: Annotated[float, typer.Option(help="Generated world's edge (m).")] = 3700.0,
    nodes: Annotated[int, typer.Option(help="Generated world's meet nodes.")] = 240,
    blocks: Blocks = "varied",
    layout: Layout = "grid",
    world_seed: Annotated[
        int | None,
        typer.Option(help="One generated world for all runs (default: one per seed index)."),
    ] = None,
    root_seed: Annotated[int, typer.Option(help="Root of every run's seeds.")] = 0,
    config: Annotated[Path | None, typer.Option(help="Base SLAM config YAML.")] = None,
    figures: Annotated[bool, typer.Option(help="Write the sweep figures.")] = True,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    associator: Annotated[
        str | None,
        typer.Option(help="Comma list of associators, mlda and robust (default: config's)."),
    ] = None,
    robust_kernel: Annotated[
        str | None,
        typer.Option(
            help="Comma list of kernels for robust: dcs, gnc, switchable, pcm (default: config's)."
        ),
    ] = None,
    missed_nodes: MissedNodes = 0.0,
    spurious_nodes: SpuriousNodes = 0.0,
    degree_errors: DegreeErrors = 0.0,
    stop_jitter: StopJitter = 0.0,
    clutter: Clutter = 0.0,
    inject_false_closures: InjectFalseClosures = None,
) -> None:
    """Monte Carlo sweep over strategies, uncertainties, systematic errors and seeds; write
    OUT/sweep.csv (resumable: a sweep started again skips its finished runs), OUT/sweep.json,
    OUT/config.yaml, OUT/summary.csv and the figures (success, open_nodes, travel; PNG + SVG)."""
    from hsslam.errors import ConfigError
    from hsslam.eval.sweep import run_sweep
    from hsslam.eval.sweep_spec import (
        SweepSpec,
        parse_associators,
        parse_float_list,
        parse_strategies,
        parse_systematics,
    )
    from hsslam.eval.sweep_stats import aggregate, format_groups, write_groups
    from hsslam.outdir import check_out

    _check_kinds(blocks, layout)
    check_out(out, "sweep")
    if executor is None:
        executor = "dask" if scheduler else ("processes" if workers > 1 else "serial")
    if executor not in ("serial", "processes", "dask"):
        raise ConfigError(f"option '--executor': unknown executor {executor!r}")
    if workers < 1:
        raise ConfigError(f"option '--workers': must be >= 1, got {workers}")
    if not timeout > 0:
        raise ConfigError(f"option '--timeout': must be > 0 seconds, got {timeout}")
    faults = _faults(missed_nodes, spurious_nodes, degree_errors, stop_jitter, clutter)
    _check_injection(inject_false_closures)
    cfg = _load_config(
        config,
        calibration=False if no_calibration else None,
        inject_false_closures=inject_false_closures,
    )
    spec = SweepSpec(
        strategies=parse_strategies(strategy),
        uncertainties=parse_float_list(uncertainty, "--uncertainty"),
        systematics=parse_systematics(systematic),
        seeds=seeds,
        map=map_yaml,
        size_m=size_m,
        nodes=nodes,
        blocks=blocks,
        layout=layout,
        root_seed=root_seed,
        world_seed=world_seed,
        config=cfg,
        overrides=parse_associators(associator, robust_kernel),
        faults=faults,
    )
    result = run_sweep(
        spec,
        out,
        executor=executor,  # type: ignore[arg-type]
        workers=workers,
        scheduler=scheduler,
        connect_timeout_s=timeout,
        progress=progress,
    )
    groups = aggregate(result.records)
    write_groups(out / "summary.csv", groups)
    if map_yaml is None:
        typer.echo(f"world: generated hse, blocks {blocks}, layout {layout}")
    if faults.any:
        rates = ", ".join(f"{k} {v:g}" for k, v in faults.to_dict().items() if v)
        typer.echo(f"perception faults: {rates}")
    typer.echo(format_groups(groups))
    written = ["sweep.csv", "sweep.json", "config.yaml", "summary.csv"]
    if figures:
        from hsslam.plot import plot_sweep

        written += [p.name for p in plot_sweep(result.records, out)]
    typer.echo(
        f"{len(result.records)} runs ({result.ran} run now, {result.reused} already in the "
        f"table) in {result.wall_time_s:.1f} s; wrote {out}/" + ", ".join(written)
    )


def _click_exceptions():
    try:
        import typer._click.exceptions as exceptions
    except ImportError:  # older typer on the real click
        import click.exceptions as exceptions
    return exceptions


#: The longest error line the command prints (characters, ``hsslam: error: `` included).
MAX_ERROR_LINE = 300


def one_line(message: str, limit: int = MAX_ERROR_LINE - len("hsslam: error: ")) -> str:
    """``message`` on one line (runs of whitespace, newlines too, made one space) and at most
    ``limit`` characters, its middle elided: a value echoed from a hostile file stays short."""
    text = " ".join(message.split())
    if len(text) <= limit:
        return text
    half = (limit - 5) // 2
    return f"{text[:half]} ... {text[len(text) - (limit - 5 - half) :]}"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status.

    Every error is one line on stderr: bad input (an :class:`HSSLAMError`) exits 1, a bad
    command line (unknown option, value of the wrong type) exits 2."""
    # typer >= 0.20 vendors click; its exception classes live in typer's namespace.
    click = _click_exceptions()
    try:
        result = app(args=argv, standalone_mode=False, prog_name="hsslam")
    except HSSLAMError as exc:
        typer.echo(f"hsslam: error: {one_line(str(exc))}", err=True)
        return 1
    except click.NoArgsIsHelpError as exc:
        typer.echo(exc.ctx.get_help() if exc.ctx else str(exc))
        return 0
    except click.UsageError as exc:
        hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx else ""
        typer.echo(f"hsslam: error: {exc.format_message()}{hint}", err=True)
        return 2
    except click.ClickException as exc:
        typer.echo(f"hsslam: error: {exc.format_message()}", err=True)
        return exc.exit_code
    except (typer.Abort, KeyboardInterrupt):
        typer.echo("hsslam: interrupted", err=True)
        return 130
    finally:
        _reset_logging()
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())
