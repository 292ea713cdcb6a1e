"""The ``hsslam`` command: thin wrappers that parse options, call the library, and turn every
:class:`~hsslam.errors.HSSLAMError` into one line on stderr and a non-zero exit status."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from hsslam.errors import HSSLAMError

app = typer.Typer(
    name="hsslam",
    help="Topological SLAM in hyper-symmetric environments (GVG, RNNA, PC-method, MLDA).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
world_app = typer.Typer(help="Generate worlds.", no_args_is_help=True)
app.add_typer(world_app, name="world")

OutDir = Annotated[Path, typer.Option("--out", help="Output directory (created if missing).")]


@world_app.command("hse")
def world_hse(
    out: OutDir,
    size_m: Annotated[float, typer.Option(help="World edge length in metres.")] = 3700.0,
    nodes: Annotated[int, typer.Option(help="Requested number of GVG meet nodes.")] = 240,
    seed: Annotated[int, typer.Option(help="World seed.")] = 0,
    resolution: Annotated[
        float | None, typer.Option(help="Metres per cell (default: the generator's).")
    ] = None,
) -> None:
    """Generate a hyper-symmetric world and write OUT/map.yaml + OUT/map.pgm."""
    from hsslam.world import hse, save_map

    kwargs = {} if resolution is None else {"resolution": resolution}
    grid = hse(size_m=size_m, nodes=nodes, seed=seed, **kwargs)
    path = save_map(grid, out / "map.yaml")
    rows, cols = grid.shape
    typer.echo(f"wrote {path} ({cols} x {rows} cells at {grid.resolution:g} m)")


@app.command("gvg")
def gvg_command(
    map_yaml: Annotated[Path, typer.Argument(help="A ROS map_server map.yaml.")],
    out: OutDir,
) -> None:
    """Extract the GVG of a map: OUT/gvg.json and OUT/gvg.png, and print node counts by degree."""
    from hsslam.gvg import extract_gvg, save_gvg_json
    from hsslam.plot import plot_gvg
    from hsslam.world import load_map

    grid = load_map(map_yaml)
    gvg = extract_gvg(grid)
    out.mkdir(parents=True, exist_ok=True)
    save_gvg_json(gvg, out / "gvg.json")
    plot_gvg(grid, gvg, out / "gvg.png", title=str(map_yaml.name))
    counts = ", ".join(f"degree {d}: {n}" for d, n in gvg.degree_counts().items())
    typer.echo(
        f"{len(gvg)} nodes ({len(gvg.meet_nodes)} meet, {len(gvg.boundary_nodes)} boundary), "
        f"{len(gvg.edges)} edges; {counts}"
    )
    typer.echo(f"wrote {out / 'gvg.json'} and {out / 'gvg.png'}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    try:
        app(args=argv, standalone_mode=True)
    except HSSLAMError as exc:
        typer.echo(f"hsslam: error: {exc}", err=True)
        return 1
    except SystemExit as exc:
        return int(exc.code or 0) if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        typer.echo("hsslam: interrupted", err=True)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
