"""The grid of a Monte Carlo sweep: :class:`SweepSpec` expands into small frozen :class:`RunSpec`\\ s.

Seeds
-----
Every seed of a sweep derives from one root seed with :class:`numpy.random.SeedSequence`,
keyed by the *seed index* alone (never by the position in the grid's iteration order, the
worker or the time)::

    child_i             = SeedSequence(root_seed).spawn(seeds)[i]    # spawn_key (i,)
    world_ss, sim_ss    = child_i.spawn(2)                           # spawn keys (i, 0), (i, 1)
    world_seed, sim_seed = world_ss.generate_state(1)[0], sim_ss.generate_state(1)[0]

so seed index ``i`` means the same generated world *and* the same simulator seed for every
strategy, uncertainty, systematic error and config override: the paper's Fig. 10 compares
strategies over the same worlds (common random numbers). ``world_seed`` fixes one world for
every seed index instead (then only the simulator seed varies). Child ``i`` does not depend on
how many seeds are spawned, so a sweep extended from 10 to 20 seeds keeps its first 10 runs.
With a map file the world seed is recorded but unused.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hsslam.config import SLAMConfig, Strategy
from hsslam.errors import ConfigError
from hsslam.robot.faults import NO_FAULTS, PerceptionFaults
from hsslam.robot.params import check_systematic, check_uncertainty
from hsslam.world.hse import BLOCKS, LAYOUTS


def _canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything a worker needs, small and picklable.

    Attributes
    ----------
    map
        A ROS ``map.yaml`` path (as given; it must exist on the worker) or ``None`` for the
        generated HSE of ``size_m`` (metres) and ``nodes``.
    strategy
        Exploration strategy name (see :class:`hsslam.config.Strategy`).
    uncertainty
        Odometry uncertainty ``u`` (1-sigma end error over the median edge length).
    systematic
        True (E_d, E_b) of the robot, unknown to the SLAM.
    seed_index
        Index of the seed in the sweep (0 ... seeds - 1).
    world_seed, sim_seed
        The generator's and the simulator's seeds (see the module docstring).
    config_json
        The base :class:`SLAMConfig` as canonical JSON.
    overrides_json
        Config overrides of this grid point as canonical JSON (``"{}"`` for none).
    blocks, layout
        The generated world's kinds (see :mod:`hsslam.world.hse`; unused with a map).
    faults
        The robot's perception faults (the same for every run of a sweep).
    """

    map: str | None
    size_m: float
    nodes: int
    resolution: float | None
    strategy: str
    uncertainty: float
    systematic: tuple[float, float]
    seed_index: int
    world_seed: int
    sim_seed: int
    config_json: str
    overrides_json: str = "{}"
    blocks: str = "varied"
    layout: str = "grid"
    faults: PerceptionFaults = NO_FAULTS

    @property
    def key(self) -> str:
        """Identifies the run inside its sweep directory (the world and base config are fixed
        per directory, see :mod:`hsslam.eval.sweep`)."""
        return run_key(
            self.strategy, self.overrides_json, self.uncertainty, self.systematic, self.seed_index
        )

    def config(self) -> SLAMConfig:
        """The config of this run: the base with the strategy and the overrides applied."""
        base = SLAMConfig.from_dict(json.loads(self.config_json), source="sweep base config")
        overrides = json.loads(self.overrides_json)
        return base.with_overrides(**{**overrides, "strategy": self.strategy})


def run_key(
    strategy: str,
    overrides_json: str,
    uncertainty: float,
    systematic: tuple[float, float],
    seed_index: int,
) -> str:
    """The key of a run (:attr:`RunSpec.key`) from its grid coordinates; a table row's key
    must be this of its own columns."""
    ed, eb = systematic
    return f"{strategy}|{overrides_json}|u={uncertainty!r}|sys={ed!r},{eb!r}|seed={seed_index}"


def sort_key(
    strategy: str,
    overrides_json: str,
    uncertainty: float,
    systematic: tuple[float, float],
    seed: int,
) -> tuple:
    """The canonical order of a sweep table's rows."""
    return (strategy, overrides_json, uncertainty, systematic[0], systematic[1], seed)


def run_sort_key(spec: RunSpec) -> tuple:
    """:func:`sort_key` of a :class:`RunSpec`."""
    return sort_key(
        spec.strategy, spec.overrides_json, spec.uncertainty, spec.systematic, spec.seed_index
    )


@dataclass(frozen=True)
class SweepSpec:
    """A grid of runs: strategies x overrides x uncertainties x systematic errors x seeds,
    over one world and one base config.

    Attributes
    ----------
    strategies, uncertainties, systematics, seeds
        The grid's axes; ``seeds`` is the number of seed indices.
    map, size_m, nodes, resolution, blocks, layout
        The world: a map file, or the generator's options (metres, meet nodes, metres/cell,
        ``"varied"``/``"identical"`` blocks, ``"grid"``/``"sparse"`` layout).
    root_seed
        Root of every derived seed.
    world_seed
        ``None``: one generated world per seed index; an int: that world for every run.
    config
        The base SLAM config (its strategy is replaced by each run's).
    overrides
        Config variants, each a mapping of :class:`SLAMConfig` fields (``({},)``: none).
    faults
        The robot's perception faults, the same for every run (a sweep directory holds one
        set: ``sweep.json``'s ``faults``; injected false closures are the base config's
        ``injection``).
    """

    strategies: tuple[str, ...] = ("rnna", "dfs")
    uncertainties: tuple[float, ...] = (0.0, 0.05, 0.1, 0.15, 0.2)
    systematics: tuple[tuple[float, float], ...] = ((1.0, 1.0),)
    seeds: int = 10
    map: Path | None = None
    size_m: float = 3700.0
    nodes: int = 240
    resolution: float | None = None
    blocks: str = "varied"
    layout: str = "grid"
    root_seed: int = 0
    world_seed: int | None = None
    config: SLAMConfig = field(default_factory=SLAMConfig)
    overrides: tuple[Mapping[str, Any], ...] = ({},)
    faults: PerceptionFaults = NO_FAULTS

    def __post_init__(self) -> None:
        self._check_axes()
        if not isinstance(self.faults, PerceptionFaults):
            raise ConfigError(f"sweep: faults must be PerceptionFaults, got {self.faults!r:.60}")
        for name, value, allowed in (
            ("--blocks", self.blocks, BLOCKS),
            ("--layout", self.layout, LAYOUTS),
        ):
            if value not in allowed:
                raise ConfigError(f"option '{name}': must be {' or '.join(allowed)}, got {value!r}")
        if self.seeds < 1:
            raise ConfigError(f"sweep: seeds must be >= 1, got {self.seeds}")
        if self.root_seed < 0:
            raise ConfigError(f"sweep: root seed must be >= 0, got {self.root_seed}")
        if self.world_seed is not None and self.world_seed < 0:
            raise ConfigError(
                f"option '--world-seed': {self.world_seed}: must be >= 0 (a generator seed)"
            )
        for o in self.overrides:
            if "strategy" in o:
                raise ConfigError("sweep: overrides may not set 'strategy' (it is a grid axis)")
            self.config.with_overrides(**o)  # validates the field names and values

    def _check_axes(self) -> None:
        """The grid axes: strategies, uncertainties and systematic errors, none empty."""
        if not self.strategies or not self.uncertainties or not self.systematics:
            raise ConfigError("sweep: the grid is empty (no strategy, uncertainty or systematic)")
        for s in self.strategies:
            parse_strategies(s)
        for u in self.uncertainties:
            if not (math.isfinite(u) and u >= 0):
                raise ConfigError(f"sweep: uncertainty must be a finite number >= 0, got {u!r}")
            check_uncertainty(u, "sweep: uncertainty")
        for ed, eb in self.systematics:
            if not (math.isfinite(ed) and math.isfinite(eb) and ed > 0 and eb > 0):
                raise ConfigError(
                    f"sweep: systematic error must be two positive numbers, got {(ed, eb)}"
                )
            check_systematic((ed, eb), "sweep: systematic")

    def world(self) -> dict[str, Any]:
        """The world of every run, as recorded next to the table."""
        if self.map is not None:
            return {"map": str(self.map)}
        return {
            "size_m": self.size_m,
            "nodes": self.nodes,
            "resolution": self.resolution,
            "world_seed": self.world_seed,
            "blocks": self.blocks,
            "layout": self.layout,
        }

    def seeds_of(self, index: int) -> tuple[int, int]:
        """(world seed, simulator seed) of seed index ``index`` (see the module docstring)."""
        child = np.random.SeedSequence(self.root_seed).spawn(index + 1)[index]
        world_ss, sim_ss = child.spawn(2)
        world = int(world_ss.generate_state(1)[0])
        sim = int(sim_ss.generate_state(1)[0])
        return (world if self.world_seed is None else self.world_seed), sim

    def runs(self) -> list[RunSpec]:
        """Every run of the grid, in canonical order."""
        return sorted(self._iter_runs(), key=run_sort_key)

    def _iter_runs(self) -> Iterator[RunSpec]:
        config_json = _canonical_json(self.config.model_dump(mode="json"))
        seeds = [self.seeds_of(i) for i in range(self.seeds)]
        grid = itertools.product(
            self.strategies, self.overrides, self.uncertainties, self.systematics, range(self.seeds)
        )
        for strategy, over, u, sys_err, i in grid:
            yield RunSpec(
                map=None if self.map is None else str(self.map),
                size_m=float(self.size_m),
                nodes=int(self.nodes),
                resolution=self.resolution,
                strategy=str(strategy),
                uncertainty=float(u),
                systematic=(float(sys_err[0]), float(sys_err[1])),
                seed_index=i,
                world_seed=seeds[i][0],
                sim_seed=seeds[i][1],
                config_json=config_json,
                overrides_json=_canonical_json(dict(over)),
                blocks=self.blocks,
                layout=self.layout,
                faults=self.faults,
            )


ASSOCIATORS = ("mlda", "robust")
ROBUST_KERNELS = ("dcs", "gnc", "switchable", "pcm")


def parse_associators(associators: str | None, kernels: str | None) -> tuple[dict[str, str], ...]:
    """The config overrides of ``--associator`` and ``--robust-kernel`` (comma lists): one
    per associator, ``robust`` once per kernel; ``({},)`` when neither is given (the base
    config's), and the kernels alone vary the base config's associator."""
    if associators is None and kernels is None:
        return ({},)
    names = _names(associators, "--associator", ASSOCIATORS) if associators else None
    kinds = _names(kernels, "--robust-kernel", ROBUST_KERNELS) if kernels else None
    out: list[dict[str, str]] = []
    for name in names or (None,):
        if name == "mlda":
            out.append({"associator": "mlda"})
            continue
        for kernel in kinds or (None,):
            over = {} if name is None else {"associator": name}
            out.append(over if kernel is None else {**over, "robust_kernel": kernel})
    return tuple(out)


def _names(text: str, option: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    items = tuple(p.strip() for p in text.split(","))
    for item in items:
        if item not in allowed:
            raise ConfigError(
                f"option '{option}': unknown value {item!r} in {text!r} (one of "
                f"{', '.join(allowed)})"
            )
    if len(set(items)) != len(items):
        raise ConfigError(f"option '{option}': a value appears twice in {text!r}")
    return items


def parse_float_list(text: str, option: str, *, minimum: float = 0.0) -> tuple[float, ...]:
    """``"0,0.05,0.1"`` -> ``(0.0, 0.05, 0.1)``; values below ``minimum``, non-finite, empty
    items or duplicates raise :class:`ConfigError` naming ``option`` and the item."""
    items = [p.strip() for p in text.split(",")]
    values: list[float] = []
    for item in items:
        try:
            v = float(item)
        except ValueError:
            raise ConfigError(f"option '{option}': {item!r} in {text!r} is not a number") from None
        if not math.isfinite(v) or v < minimum:
            raise ConfigError(
                f"option '{option}': {item!r} in {text!r} must be a finite number >= {minimum:g}"
            )
        if v in values:
            raise ConfigError(f"option '{option}': {item!r} appears twice in {text!r}")
        values.append(v)
    return tuple(values)


def parse_strategies(text: str) -> tuple[str, ...]:
    """``"rnna,dfs"`` -> ``("rnna", "dfs")``; unknown names raise :class:`ConfigError`."""
    names = [p.strip() for p in text.split(",")]
    known = [s.value for s in Strategy]
    for name in names:
        if name not in known:
            raise ConfigError(
                f"option '--strategy': unknown strategy {name!r} in {text!r} "
                f"(known: {', '.join(known)})"
            )
    if len(set(names)) != len(names):
        raise ConfigError(f"option '--strategy': a strategy appears twice in {text!r}")
    return tuple(names)


def parse_systematics(text: str) -> tuple[tuple[float, float], ...]:
    """``"1,1"`` or ``"1,1;1.01,0.99"`` -> pairs of positive (E_d, E_b)."""
    pairs = []
    for part in text.split(";"):
        try:
            values = tuple(float(p) for p in part.split(","))
        except ValueError:
            values = ()
        if len(values) != 2 or not all(math.isfinite(v) and v > 0 for v in values):
            raise ConfigError(
                f"option '--systematic': expected ED,EB[;ED,EB...] (positive numbers), "
                f"got {part!r} in {text!r}"
            )
        pairs.append((values[0], values[1]))
    return tuple(pairs)
