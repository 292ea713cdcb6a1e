"""The piece of the GVG a run explores (hsslam.gvg.pieces) and the run's start."""

from __future__ import annotations

import numpy as np
import pytest

from hsslam.errors import GVGError, WorldError
from hsslam.gvg import extract_gvg
from hsslam.gvg.pieces import START_REACH_EDGES, pieces, select_piece
from hsslam.pipeline import WorldSpec, build_world, replay, run
from hsslam.world import OccupancyGrid, save_map

from .helpers import two_piece_grid

LATTICE_XY = (26.0, 21.0)  # the lattice's centre node (west piece)
T_XY = (77.0, 22.0)  # the T's meet node (east piece)


@pytest.fixture(scope="module")
def grid_and_gvg():
    grid = two_piece_grid()
    return grid, extract_gvg(grid, largest_only=False)


def test_pieces_are_ranked_largest_first(grid_and_gvg):
    _, gvg = grid_and_gvg
    found = pieces(gvg)
    assert [len(p) for p in found] == [5, 4]
    lattice, tee = found
    assert sorted(gvg.node(n).degree for n in lattice) == [3, 3, 3, 3, 4]
    assert sorted(gvg.node(n).degree for n in tee) == [1, 1, 1, 3]


def test_default_is_the_largest_piece_from_its_lowest_node(grid_and_gvg):
    grid, gvg = grid_and_gvg
    piece = select_piece(grid, gvg)
    lattice = pieces(gvg)[0]
    assert set(piece.gvg.node_ids) == set(lattice)
    assert len(piece.gvg.edges) == 8
    assert piece.start_node == min(lattice)
    assert (piece.rank, piece.pieces, piece.left_out) == (0, 2, 4)
    assert piece.summary() == {
        "rank": 0,
        "pieces": 2,
        "nodes": 5,
        "edges": 8,
        "left_out_nodes": 4,
        "start_node": min(lattice),
        "start_xy": None,
    }


def test_start_picks_the_nearest_node_and_its_piece(grid_and_gvg):
    grid, gvg = grid_and_gvg
    piece = select_piece(grid, gvg, (80.0, 30.0))
    assert piece.rank == 1 and len(piece.gvg) == 4 and piece.left_out == 5
    assert gvg.node(piece.start_node).degree == 3
    assert np.allclose(gvg.node(piece.start_node).xy, T_XY, atol=1.5)
    centre = select_piece(grid, gvg, LATTICE_XY)
    assert centre.rank == 0 and gvg.node(centre.start_node).degree == 4
    assert centre.summary()["start_xy"] == list(LATTICE_XY)


def test_a_start_far_from_the_gvg_or_off_the_map_is_refused(grid_and_gvg):
    grid, gvg = grid_and_gvg
    # In the rock east of the T: about 86 m from its nearest dead end, > 3 median edges.
    reach = START_REACH_EDGES * float(np.median([e.length for e in gvg.edges]))
    assert reach < 80.0
    with pytest.raises(WorldError, match=r"'start' \(180, 20\) m is .* m from the nearest"):
        select_piece(grid, gvg, (180.0, 20.0), name="two.yaml")
    with pytest.raises(WorldError, match=r"'start' \(500, 20\) m is outside the map \(x 0 to 200"):
        select_piece(grid, gvg, (500.0, 20.0))
    with pytest.raises(WorldError, match="'start' must be finite"):
        select_piece(grid, gvg, (float("nan"), 1.0))


def test_a_gvg_without_a_junction_is_refused(tmp_path):
    corridor = np.zeros((40, 200), bool)
    corridor[15:25, 5:195] = True  # one straight corridor: no junction at all
    grid = OccupancyGrid.from_free_mask(corridor, 0.5)
    with pytest.raises(GVGError, match="empty"):
        build_world(WorldSpec(map=save_map(grid, tmp_path / "c" / "map.yaml")))


@pytest.fixture(scope="module")
def two_map(tmp_path_factory):
    return save_map(two_piece_grid(), tmp_path_factory.mktemp("two") / "map.yaml")


def test_run_maps_the_largest_piece_and_counts_only_it(two_map):
    result = run(WorldSpec(map=two_map), uncertainty=0.05, seed=0, out=None, progress=False)
    s = result.summary
    assert s["status"] == "complete"
    assert s["gvg_nodes"] == 5 and s["gvg_edges"] == 8 and s["mapped_nodes"] == 5
    assert s["map_correct"] is True and s["success_rate"] == 1.0
    assert s["world"]["piece"]["rank"] == 0 and s["world"]["piece"]["left_out_nodes"] == 4
    # Every arrival is at a node of the piece.
    assert set(result.truths) == set(result.gvg.node_ids)


def test_run_from_a_start_maps_that_piece_and_replays_it(two_map, tmp_path):
    world = WorldSpec(map=two_map, start=(80.0, 30.0))
    result = run(world, uncertainty=0.05, seed=1, out=tmp_path / "r", progress=False)
    s = result.summary
    assert s["gvg_nodes"] == 4 and s["mapped_nodes"] == 4 and s["map_correct"] is True
    assert s["world"]["start"] == [80.0, 30.0]
    assert s["world"]["piece"]["rank"] == 1 and s["world"]["piece"]["left_out_nodes"] == 5
    assert result.traversals[0].truth.from_node == s["world"]["piece"]["start_node"]
    again = replay(tmp_path / "r" / "run.mcap", out=tmp_path / "p", progress=False)
    assert again.summary["world"] == s["world"]
    assert again.summary["map_correct"] is True and again.summary["gvg_nodes"] == 4
