"""Occupancy grids, ROS map I/O and the analytic worlds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from PIL import Image

from hsslam.errors import MapError, WorldError
from hsslam.world import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyGrid,
    load_map,
    plus_world,
    ring_world,
    room_world,
    save_map,
    t_world,
)
from hsslam.world.mapio import DEFAULT_MAX_CELLS

from .helpers import MAP_FILES, shared_map

cells_strategy = arrays(
    np.int8,
    st.tuples(st.integers(1, 30), st.integers(1, 30)),
    elements=st.sampled_from([FREE, OCCUPIED, UNKNOWN]),
)
finite = st.floats(-1e4, 1e4, allow_nan=False)
origins = st.tuples(finite, finite, st.floats(-3.0, 3.0))
resolutions = st.floats(0.01, 10.0)


# --- transforms -------------------------------------------------------------------------------
@given(origin=origins, resolution=resolutions, rc=st.tuples(st.integers(0, 50), st.integers(0, 50)))
def test_cell_world_round_trip(origin, resolution, rc):
    grid = OccupancyGrid(np.zeros((51, 51), np.int8), resolution, origin)
    world = grid.index_to_world(np.array(rc))
    assert np.array_equal(grid.world_to_index(world), np.array(rc))
    frac = grid.world_to_cell(world)
    assert np.allclose(frac, np.array(rc) + 0.5, atol=1e-6)


def test_origin_is_lower_left_corner_of_cell_zero():
    grid = OccupancyGrid(np.zeros((4, 5), np.int8), 0.5, (10.0, -2.0, 0.0))
    assert np.allclose(grid.cell_to_world(np.array([0.0, 0.0])), [10.0, -2.0])
    assert np.allclose(grid.index_to_world(np.array([1, 2])), [10.0 + 1.25, -2.0 + 0.75])
    assert grid.size_m == (2.5, 2.0)


def test_unknown_is_never_free_and_outside_is_not_free():
    cells = np.array([[FREE, UNKNOWN], [OCCUPIED, FREE]], np.int8)
    grid = OccupancyGrid(cells, 1.0)
    assert grid.free.tolist() == [[True, False], [False, True]]
    assert grid.is_free(np.array([[0.5, 0.5], [1.5, 0.5], [5.0, 5.0], [-1.0, 0.5]])).tolist() == [
        True,
        False,
        False,
        False,
    ]


def test_grid_rejects_bad_cells_and_resolution():
    with pytest.raises(MapError, match="'cells' holds value 7"):
        OccupancyGrid(np.full((2, 2), 7, np.int8), 1.0)
    with pytest.raises(MapError, match="'resolution'"):
        OccupancyGrid(np.zeros((2, 2), np.int8), -1.0)
    with pytest.raises(MapError, match="'resolution'"):
        OccupancyGrid(np.zeros((2, 2), np.int8), float("nan"))


# --- map I/O ----------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(cells=cells_strategy, resolution=resolutions, origin=origins)
def test_map_round_trip_is_identical(tmp_path_factory, cells, resolution, origin):
    cells[0, 0] = FREE  # a map needs a free cell
    grid = OccupancyGrid(cells, resolution, origin)
    path = save_map(grid, tmp_path_factory.mktemp("m") / "map.yaml")
    back = load_map(path)
    assert back == grid
    assert np.array_equal(back.cells, grid.cells)


@pytest.mark.parametrize("name", sorted(MAP_FILES))
def test_shared_maps_read_write_read_same_cells(name, tmp_path):
    grid = load_map(shared_map(name))
    back = load_map(save_map(grid, tmp_path / "map.yaml"))
    assert np.array_equal(back.cells, grid.cells)
    assert back.resolution == grid.resolution and back.origin == grid.origin


def test_shared_maps_known_content():
    wh = load_map(shared_map("warehouse032"))
    assert wh.shape == (600, 600)
    assert wh.resolution == pytest.approx(0.066667)
    assert wh.origin == (-20.0, -20.0, 0.0)
    tb3 = load_map(shared_map("tb3_world"))
    # The grey (205) outside of the arena is unknown, and there is a lot of it.
    assert tb3.unknown.mean() > 0.8
    assert not (tb3.free & tb3.unknown).any()
    depot = load_map(shared_map("depot"))
    assert depot.shape == (307, 604)


def test_image_row_zero_is_the_top(tmp_path):
    pix = np.full((3, 2), 254, np.uint8)
    pix[0, 0] = 0  # top-left pixel occupied
    Image.fromarray(pix, mode="L").save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text(
        "image: m.pgm\nresolution: 1.0\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    grid = load_map(tmp_path / "m.yaml")
    assert grid.cells[2, 0] == OCCUPIED  # top row of the image = highest row index
    assert grid.is_free(np.array([0.5, 2.5])) == np.False_


def _write(tmp_path, text, image=True, pixels=None):
    if image:
        pix = np.full((4, 4), 254, np.uint8) if pixels is None else pixels
        Image.fromarray(pix, mode="L").save(tmp_path / "m.pgm")
    path = tmp_path / "map.yaml"
    path.write_text(text)
    return path


GOOD = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (GOOD.replace("resolution: 0.05\n", ""), "missing field 'resolution'"),
        (GOOD.replace("0.05", "-0.05"), r"field 'resolution': -0.05: must be in \[0.0001, 10000\]"),
        (GOOD.replace("0.05", ".nan"), "field 'resolution' must be finite"),
        (GOOD.replace("0.05", "abc"), "field 'resolution' must be a number, got 'abc'"),
        (GOOD.replace("[0, 0, 0]", "[0, 0]"), "field 'origin'"),
        (GOOD.replace("negate: 0", "negate: 3"), "field 'negate'"),
        (GOOD.replace("free_thresh: 0.196", "free_thresh: 0.9"), "'free_thresh'"),
        (GOOD + "mode: fancy\n", "field 'mode'"),
        (
            GOOD.replace("image: m.pgm", "image: none.pgm"),
            "field 'image': file 'none.pgm' not found",
        ),
        (": : :\n", "not valid YAML"),
        ("- a list\n", "expected a mapping"),
    ],
)
def test_bad_yaml_gives_clear_error(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(MapError, match=match) as info:
        load_map(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_image_that_is_not_an_image(tmp_path):
    path = _write(tmp_path, GOOD, image=False)
    (tmp_path / "m.pgm").write_bytes(b"this is not a picture")
    with pytest.raises(MapError, match=r"m\.pgm: not a readable image"):
        load_map(path)


def test_map_without_free_cells(tmp_path):
    path = _write(tmp_path, GOOD, pixels=np.zeros((4, 4), np.uint8))
    with pytest.raises(MapError, match="no free cells"):
        load_map(path)


def test_map_over_cell_limit(tmp_path):
    path = _write(tmp_path, GOOD, pixels=np.full((20, 30), 254, np.uint8))
    with pytest.raises(MapError, match="600 cells exceeds the limit of 500 cells"):
        load_map(path, max_cells=500)
    assert load_map(path, max_cells=DEFAULT_MAX_CELLS).shape == (20, 30)


@pytest.mark.parametrize(
    ("mode", "negate", "expected"),
    [
        ("trinary", 0, [FREE, UNKNOWN, OCCUPIED]),
        ("trinary", 1, [OCCUPIED, UNKNOWN, FREE]),
        ("scale", 0, [FREE, UNKNOWN, OCCUPIED]),
    ],
)
def test_modes_and_negate(tmp_path, mode, negate, expected):
    pixels = np.array([[254, 128, 0]], np.uint8)
    text = GOOD.replace("negate: 0", f"negate: {negate}") + f"mode: {mode}\n"
    grid = load_map(_write(tmp_path, text, pixels=pixels))
    assert grid.cells[0].tolist() == expected


def test_raw_mode(tmp_path):
    pixels = np.array([[0, 50, 100, 255]], np.uint8)
    grid = load_map(_write(tmp_path, GOOD + "mode: raw\n", pixels=pixels))
    assert grid.cells[0].tolist() == [FREE, UNKNOWN, OCCUPIED, UNKNOWN]


def test_png_image(tmp_path):
    pix = np.full((5, 6), 254, np.uint8)
    pix[:, 0] = 0
    Image.fromarray(pix, mode="L").save(tmp_path / "m.png")
    path = tmp_path / "map.yaml"
    path.write_text(GOOD.replace("m.pgm", "m.png"))
    grid = load_map(path)
    assert grid.occupied[:, 0].all() and grid.free[:, 1:].all()


# --- analytic worlds --------------------------------------------------------------------------
def test_analytic_worlds_geometry():
    plus = plus_world(width=4.0, length=30.0, resolution=0.1)
    # The centre is free, the arms reach 15 m, and a point off the corridors is rock.
    assert plus.is_free(np.array([[0.0, 0.0], [14.9, 0.0], [0.0, -14.9]])).all()
    assert not plus.is_free(np.array([[5.0, 5.0], [15.1, 0.0]])).any()
    assert plus.free.sum() * 0.01 == pytest.approx(2 * 30 * 4 - 16, rel=0.01)
    tee = t_world()
    assert tee.is_free(np.array([[0.0, 14.0], [-14.0, 0.0]])).all()
    assert not tee.is_free(np.array([[0.0, -5.0]])).any()
    ring = ring_world(width=4.0, length=30.0)
    assert ring.is_free(np.array([[15.0, 0.0], [0.0, -15.0]])).all()
    assert not ring.is_free(np.array([[0.0, 0.0]])).any()
    room = room_world(width=8.0, length=12.0)
    assert room.free.sum() * 0.01 == pytest.approx(96.0, rel=0.01)


def test_analytic_world_bad_options():
    with pytest.raises(WorldError, match="'width'"):
        plus_world(width=-1.0)
    with pytest.raises(WorldError, match="must be below"):
        t_world(width=10.0, length=5.0)
