"""Small helpers shared by the tests."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_MAPS = ROOT.parent / "shared" / "maps"

MAP_FILES = {
    "warehouse032": SHARED_MAPS / "warehouse032" / "map.yaml",
    "tb3_world": SHARED_MAPS / "tb3_world" / "map.yaml",
    "depot": SHARED_MAPS / "depot" / "depot.yaml",
}


def shared_map(name: str) -> Path:
    """Path of a shared real map; skips (with the reason) where ../shared/maps is absent,
    as in a user's fresh clone. CI has it."""
    path = MAP_FILES[name]
    if not path.is_file():
        pytest.skip(
            f"real map {name} not available: {SHARED_MAPS} is absent outside the team setup"
        )
    return path


def two_piece_grid():
    """A 200 m x 45 m world (0.5 m cells) whose GVG has two separate pieces and solid rock
    east of x = 100 m: west, a 2 x 2 block lattice (5 nodes: a degree-4 centre near (26, 21),
    four degree-3 side nodes, 8 edges); east of a wall, a T (a degree-3 node near (77, 22)
    and three dead ends, 3 edges)."""
    import numpy as np

    from hsslam.world import OccupancyGrid

    free = np.zeros((90, 400), bool)
    for r0 in (10, 40, 70):
        free[r0 : r0 + 6, 10:96] = True
    for c0 in (10, 50, 90):
        free[10:76, c0 : c0 + 6] = True
    free[40:46, 120:190] = True
    free[40:80, 152:158] = True
    return OccupancyGrid.from_free_mask(free, 0.5)


def told_fault_run(association: dict, seed: int = 0, **faults) -> dict:
    """``summary.json`` of a run on the 60-node varied world at u = 0.2 (``seed`` for the
    world and the run) with the perception ``faults`` drawn and the SLAM configured by
    ``association`` (what it is told of them)."""
    from hsslam.config import SLAMConfig
    from hsslam.pipeline import WorldSpec, run
    from hsslam.robot.faults import PerceptionFaults

    return run(
        WorldSpec(size_m=1500, nodes=60, seed=seed, blocks="varied"),
        uncertainty=0.2,
        seed=seed,
        faults=PerceptionFaults(**faults),
        config=SLAMConfig().with_overrides(association=association),
        out=None,
        progress=False,
    ).summary
