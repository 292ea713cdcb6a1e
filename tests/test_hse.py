"""Tests of the hyper-symmetric world generator (hsslam.world.hse)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage
from scipy.spatial.distance import pdist

from hsslam.errors import WorldError
from hsslam.world import FREE, OCCUPIED, HSELayout, OccupancyGrid, hse, hse_layout, render_hse
from hsslam.world.hse import BLOCKS, LAYOUTS

SMALL = {"size_m": 800.0, "nodes": 30}


@pytest.fixture(scope="module")
def default_world() -> tuple[HSELayout, OccupancyGrid]:
    return hse_layout(), hse()


def _cell(layout: HSELayout, x: float, y: float) -> tuple[int, int]:
    """(row, col) of the cell holding world point (x, y) (origin 0, row 0 = lowest y)."""
    return int(y // layout.resolution), int(x // layout.resolution)


def _centre_line_clearance(layout: HSELayout, grid: OccupancyGrid) -> np.ndarray:
    """Distance (metres) to the nearest occupied cell at cells on the centre lines of all
    open street segments and of all alleys, but for the street width around every bend
    (degree-2 intersection: where the centre lines cut the rounded corner)."""
    edt = ndimage.distance_transform_edt(grid.free) * layout.resolution
    res, sw = layout.resolution, layout.street_width
    bend = layout.degree == 2  # the grid's ring corners, the sparse layout's L bends too
    values = []
    for j, i in zip(*np.nonzero(layout.h_present), strict=True):
        x0 = layout.xs[i] + (sw if bend[j, i] else 0.0)
        x1 = layout.xs[i + 1] - (sw if bend[j, i + 1] else 0.0)
        cols = np.arange(int(x0 // res), int(x1 // res) + 1)
        values.append(edt[int(layout.ys[j] // res), cols])
    for i, j in zip(*np.nonzero(layout.v_present), strict=True):
        y0 = layout.ys[j] + (sw if bend[j, i] else 0.0)
        y1 = layout.ys[j + 1] - (sw if bend[j + 1, i] else 0.0)
        rows = np.arange(int(y0 // res), int(y1 // res) + 1)
        values.append(edt[rows, int(layout.xs[i] // res)])
    for a in layout.alleys:
        street = layout.xs[a.street] if a.vertical else layout.ys[a.street]
        lo, hi = sorted((street, a.end))
        cross = np.arange(int(lo // res), int(hi // res) + 1)
        along = int(a.along // res)
        values.append(edt[along, cross] if a.vertical else edt[cross, along])
    return np.concatenate(values)


def _blocks(layout: HSELayout, grid: OccupancyGrid) -> tuple[np.ndarray, int]:
    """Labels of the occupied regions other than the outer wall, and their number."""
    labels, count = ndimage.label(grid.occupied)
    outer = labels[0, 0]
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    keep = np.ones(count + 1, dtype=bool)
    keep[[0, outer]] = False
    return sizes[keep], int(keep.sum())


# --- determinism ------------------------------------------------------------------------


def test_same_seed_gives_identical_grid(default_world: tuple[HSELayout, OccupancyGrid]) -> None:
    _, grid = default_world
    again = hse()
    assert again.cells.dtype == np.int8
    assert np.array_equal(again.cells, grid.cells)
    assert again == grid
    small = [hse(**SMALL, seed=7).cells for _ in range(2)]
    assert np.array_equal(small[0], small[1])


def test_different_seeds_differ() -> None:
    a, b = (hse(**SMALL, seed=s) for s in (0, 1))
    differ = int((a.cells != b.cells).sum())
    # at least the roughness of many walls differs, i.e. thousands of cells at 2 m
    assert differ > 1000
    la, lb = (hse_layout(**SMALL, seed=s) for s in (0, 1))
    assert not (
        np.array_equal(la.h_present, lb.h_present)
        and np.array_equal(la.v_present, lb.v_present)
        and la.alleys == lb.alleys
    )


def test_layout_matches_render() -> None:
    layout = hse_layout(**SMALL, seed=3)
    assert render_hse(layout) == hse(**SMALL, seed=3)


# --- option validation ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"size_m": 0.0}, r"'size_m' must be > 0, got 0\.0"),
        ({"size_m": -5.0}, r"'size_m' must be > 0, got -5\.0"),
        ({"size_m": float("nan")}, r"'size_m' must be finite, got nan"),
        ({"size_m": float("inf")}, r"'size_m' must be finite, got inf"),
        ({"size_m": "big"}, r"'size_m' must be a number, got 'big'"),
        ({"nodes": 3}, r"'nodes' must be >= 4, got 3"),
        ({"nodes": 2.5}, r"'nodes' must be an integer, got 2\.5"),
        ({"nodes": True}, r"'nodes' must be an integer, got True"),
        ({"seed": -1}, r"'seed' must be >= 0, got -1"),
        ({"resolution": 0.0}, r"'resolution' must be > 0, got 0\.0"),
        ({"resolution": float("nan")}, r"'resolution' must be finite, got nan"),
        ({"resolution": 5.0}, r"'resolution'=5\.0 gives streets 4\.8 cells wide"),
        ({"street_width": float("nan")}, r"'street_width' must be finite, got nan"),
        ({"roughness": -1.0}, r"'roughness' must be in \[0, street_width=24\.0\], got -1\.0"),
        ({"roughness": 30.0}, r"'roughness' must be in \[0, street_width=24\.0\], got 30\.0"),
        ({"roughness_scale": 0.0}, r"'roughness_scale' must be > 0, got 0\.0"),
        ({"merge_fraction": 0.7}, r"'merge_fraction' must be in \[0, 0\.5\], got 0\.7"),
        ({"merge2x2_fraction": -0.1}, r"'merge2x2_fraction' must be in \[0, 0\.25\]"),
        ({"dead_end_fraction": float("nan")}, r"'dead_end_fraction' must be finite, got nan"),
        ({"pitch_m": 0.0}, r"'pitch_m' must be > 0, got 0\.0"),
        ({"size_m": 300.0}, r"'size_m'=300\.0 is too small for a 15 x 15 street lattice"),
        (
            {"size_m": 1e6},
            r"'size_m'=1e\+06 at resolution 2 gives 5e\+05 cells a side; at most 7745",
        ),
    ],
)
def test_bad_options_raise_one_line_world_error(kwargs: dict, match: str) -> None:
    with pytest.raises(WorldError, match=match) as info:
        hse(**kwargs)
    assert "\n" not in str(info.value)
    assert str(info.value).startswith("hse: option '")
    with pytest.raises(WorldError, match=match):
        hse_layout(**kwargs)


# --- the default world -------------------------------------------------------------------


def test_default_layout_numbers(default_world: tuple[HSELayout, OccupancyGrid]) -> None:
    layout, grid = default_world
    assert grid.shape == layout.shape == (1850, 1850)
    assert grid.resolution == 2.0
    assert grid.origin == (0.0, 0.0, 0.0)
    assert abs(layout.expected_meet_nodes - 240) <= 24
    assert layout.expected_meet_nodes == len(layout.meet_xy)
    assert layout.expected_boundary_nodes == len(layout.boundary_xy) >= 5
    kx, ky = layout.lattice
    assert abs(kx - ky) <= 1
    span = 3700.0 - 2 * layout.wall - 24.0
    # centre lines sit on cell centres: each within half a cell of the even spacing
    assert layout.pitch[0] == pytest.approx(span / (kx - 1), abs=layout.resolution / (kx - 1))
    assert layout.pitch[1] == pytest.approx(span / (ky - 1), abs=layout.resolution / (ky - 1))
    even = layout.wall + 12.0 + np.linspace(0.0, span, kx)
    assert np.abs(layout.xs - even).max() <= layout.resolution / 2
    assert np.allclose((layout.xs / layout.resolution) % 1.0, 0.5)
    assert min(layout.block) > 4 * layout.street_width
    # merged blocks: fewer faces than blocks, and some 2x2 merges
    assert layout.expected_faces < (kx - 1) * (ky - 1)
    assert layout.removed_intersections >= 1
    assert layout.merged_segments > 4 * layout.removed_intersections


def test_free_space_is_one_region_inside_a_solid_wall(
    default_world: tuple[HSELayout, OccupancyGrid],
) -> None:
    layout, grid = default_world
    _, count = ndimage.label(grid.free)
    assert count == 1
    # the outer wall: at least wall - roughness metres of solid rock on every side
    solid = int((layout.wall - layout.roughness) // layout.resolution)
    assert solid >= 4
    for edge in (grid.cells[:solid], grid.cells[-solid:], grid.cells[:, :solid]):
        assert np.all(edge == OCCUPIED)
    assert np.all(grid.cells[:, -solid:] == OCCUPIED)
    assert set(np.unique(grid.cells).tolist()) == {FREE, OCCUPIED}
    # streets are a minority of a city grid
    assert 0.1 < grid.free.mean() < 0.35


def test_expected_nodes_lie_in_free_space(default_world: tuple[HSELayout, OccupancyGrid]) -> None:
    layout, grid = default_world
    for xy in np.concatenate([layout.meet_xy, layout.boundary_xy]):
        assert grid.free[_cell(layout, *xy)]
    # removed intersections are rock
    j, i = np.nonzero(layout.degree == 0)
    for x, y in zip(layout.xs[i], layout.ys[j], strict=True):
        assert not grid.free[_cell(layout, x, y)]


def test_dead_ends_are_closed(default_world: tuple[HSELayout, OccupancyGrid]) -> None:
    layout, grid = default_world
    hw = layout.street_width / 2
    for a in layout.alleys:
        street = layout.xs[a.street] if a.vertical else layout.ys[a.street]
        sign = math.copysign(1.0, a.end - street)
        inside = a.end + sign * (hw - 2 * layout.resolution)
        beyond = a.end + sign * (hw + 2 * layout.resolution)
        for cross, free in ((a.end, True), (inside, True), (beyond, False)):
            xy = (cross, a.along) if a.vertical else (a.along, cross)
            assert bool(grid.free[_cell(layout, *xy)]) is free


def test_merged_blocks_make_faces_of_several_sizes(
    default_world: tuple[HSELayout, OccupancyGrid],
) -> None:
    layout, grid = default_world
    sizes, count = _blocks(layout, grid)
    assert count == layout.expected_faces
    bx, by = layout.block
    one_block = bx * by / layout.resolution**2
    ratio = sizes / one_block
    assert np.sum(ratio > 1.7) >= 3  # merged pairs and 2x2 merges
    assert np.sum((ratio > 0.9) & (ratio < 1.2)) > 100  # most blocks are single


def test_walls_are_rough_but_streets_keep_their_width(
    default_world: tuple[HSELayout, OccupancyGrid],
) -> None:
    layout, grid = default_world
    clearance = _centre_line_clearance(layout, grid)
    hw, res = layout.street_width / 2, layout.resolution
    # a sampled cell centre lies up to half a cell off the true line (and the nearest rock
    # cell centre half a cell behind the wall): one cell of slack
    assert clearance.min() >= hw - res
    assert np.median(clearance) <= hw + layout.roughness
    spread = _wall_spread(layout, grid)
    # walls recede by up to 'roughness' (3 cells): block edges are not straight
    assert np.mean(spread >= 1) > 0.95
    assert np.mean(spread >= 2) > 0.3
    assert spread.max() <= math.ceil(layout.roughness / res) + 1


def _wall_spread(layout: HSELayout, grid: OccupancyGrid) -> np.ndarray:
    """Per open horizontal segment without an alley, the range (cells) of the upper wall's
    row along the middle half of the segment."""
    res = layout.resolution
    with_alley = {(a.street, a.segment) for a in layout.alleys if not a.vertical}
    spreads = []
    for j, i in zip(*np.nonzero(layout.h_present), strict=True):
        if (j, i) in with_alley:
            continue
        x0, x1 = layout.xs[i], layout.xs[i + 1]
        cols = np.arange(int((0.75 * x0 + 0.25 * x1) // res), int((0.25 * x0 + 0.75 * x1) // res))
        r0 = int(layout.ys[j] // res)
        column = grid.free[r0 : r0 + int(layout.street_width / res) + 4, cols]
        wall_row = np.argmin(column, axis=0)  # first occupied cell above the centre line
        spreads.append(np.ptp(wall_row))
    return np.array(spreads)


def test_zero_roughness_gives_straight_walls() -> None:
    layout = hse_layout(**SMALL, roughness=0.0)
    grid = render_hse(layout)
    assert np.all(_wall_spread(layout, grid) == 0)
    assert _centre_line_clearance(layout, grid).min() >= layout.street_width / 2 - 1.0


def test_pitch_option_sets_the_lattice() -> None:
    layout = hse_layout(size_m=2000.0, pitch_m=250.0)
    kx, ky = layout.lattice
    assert kx == ky == 9
    assert layout.pitch[0] == pytest.approx(250.0, rel=0.03)


# --- property tests over small worlds ---------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    size_m=st.floats(400.0, 1200.0),
    nodes=st.integers(4, 40),
    seed=st.integers(0, 2**32 - 1),
    resolution=st.sampled_from([1.0, 2.0, 4.0]),
)
def test_small_worlds_stay_connected_with_full_width_streets(
    size_m: float, nodes: int, seed: int, resolution: float
) -> None:
    try:
        layout = hse_layout(size_m, nodes, seed, resolution)
    except WorldError as exc:
        # only a lattice too dense for the world may be refused
        assert "too small" in str(exc)
        assert size_m / math.sqrt(nodes) < 150
        return
    grid = render_hse(layout)
    _, count = ndimage.label(grid.free)
    assert count == 1
    assert not grid.free[[0, -1], :].any() and not grid.free[:, [0, -1]].any()
    assert _centre_line_clearance(layout, grid).min() >= layout.street_width / 2 - resolution
    points = np.concatenate([layout.meet_xy, layout.boundary_xy])
    if len(points) > 1:
        assert pdist(points).min() >= layout.street_width
    assert np.all(layout.degree[layout.degree > 0] >= 2)
    assert _blocks(layout, grid)[1] == layout.expected_faces


@settings(max_examples=200, deadline=None)
@given(nodes=st.integers(4, 600), seed=st.integers(0, 1000))
def test_layout_meet_count_tracks_request(nodes: int, seed: int) -> None:
    layout = hse_layout(size_m=8000.0, nodes=nodes, seed=seed)
    assert abs(layout.expected_meet_nodes - nodes) <= max(3, 0.1 * nodes)
    # every kept intersection but the four ring bends is a meet node
    deg = layout.degree
    assert int((deg == 2).sum()) == 4
    assert int((deg == 1).sum()) == 0


# --- with the GVG extractor ---------------------------------------------------------------


def _check_gvg_against_layout(
    layout: HSELayout, grid: OccupancyGrid, loops_below_blocks: bool = True
) -> None:
    from hsslam.gvg import extract_gvg

    gvg = extract_gvg(grid)
    meet, boundary = gvg.meet_nodes, gvg.boundary_nodes
    assert len(meet) == layout.expected_meet_nodes
    assert len(boundary) == layout.expected_boundary_nodes
    assert len(gvg.edges) == layout.expected_edges
    assert gvg.is_connected()
    # cycle rank = bounded faces: one per block or merged block
    faces = gvg.graph.number_of_edges() - len(gvg) + 1
    kx, ky = layout.lattice
    assert faces == layout.expected_faces
    assert faces < (kx - 1) * (ky - 1) or not loops_below_blocks
    xy = np.array([gvg.node(i).xy for i in gvg.node_ids])
    assert pdist(xy).min() >= layout.street_width
    # each node sits at its planned place (one to one, within a quarter street width)
    for ids, planned in ((meet, layout.meet_xy), (boundary, layout.boundary_xy)):
        got = np.array([gvg.node(i).xy for i in ids]).reshape(-1, 2)
        if len(planned) == 0:
            assert len(got) == 0
            continue
        dist = np.linalg.norm(got[:, None, :] - planned[None, :, :], axis=2)
        assert np.all(dist.min(axis=1) <= layout.street_width / 4)
        assert len(set(dist.argmin(axis=1).tolist())) == len(planned)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_world_gvg_has_the_planned_nodes(seed: int) -> None:
    layout = hse_layout(seed=seed)
    assert abs(layout.expected_meet_nodes - 240) <= 24
    assert layout.expected_boundary_nodes >= 5
    _check_gvg_against_layout(layout, render_hse(layout))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_small_world_gvg_has_the_planned_nodes(seed: int) -> None:
    layout = hse_layout(**SMALL, seed=seed)
    assert abs(layout.expected_meet_nodes - 30) <= 3
    assert layout.expected_boundary_nodes >= 1
    _check_gvg_against_layout(layout, render_hse(layout))


# --- identical blocks ----------------------------------------------------------------------


def _plus_crossings(layout: HSELayout) -> list[tuple[int, int]]:
    """``(j, i)`` of the interior intersections with all four segments open and no alley on
    them (what a sensor of range < pitch / 2 sees there is the crossing and its walls)."""
    kx, ky = layout.lattice
    with_alley = {(a.vertical, a.street, a.segment) for a in layout.alleys}
    out = []
    for j in range(1, ky - 1):
        for i in range(1, kx - 1):
            segs = [(False, j, i - 1), (False, j, i), (True, i, j - 1), (True, i, j)]
            present = [(layout.v_present if v else layout.h_present)[a, b] for v, a, b in segs]
            if all(present) and not with_alley.intersection(segs):
                out.append((j, i))
    return out


def _windows(layout: HSELayout, grid: OccupancyGrid, half_m: float) -> np.ndarray:
    """``(n, 2h + 1, 2h + 1)`` free masks centred on the cells of the + crossings."""
    h = int(half_m // layout.resolution)
    wins = []
    for j, i in _plus_crossings(layout):
        r, c = _cell(layout, layout.xs[i], layout.ys[j])
        wins.append(grid.free[r - h : r + h + 1, c - h : c + h + 1])
    return np.array(wins)


@pytest.fixture(scope="module")
def identical_world() -> tuple[HSELayout, OccupancyGrid]:
    layout = hse_layout(blocks="identical")
    return layout, render_hse(layout)


def test_identical_blocks_repeat_cell_for_cell(
    identical_world: tuple[HSELayout, OccupancyGrid],
    default_world: tuple[HSELayout, OccupancyGrid],
) -> None:
    layout, grid = identical_world
    res = layout.resolution
    # one pitch of whole cells, the same for every segment
    for lines in (layout.xs, layout.ys):
        steps = np.diff(lines)
        assert np.all(steps == steps[0]) and (steps[0] / res) % 1.0 == 0.0
    assert np.allclose((layout.xs / res) % 1.0, 0.5)
    # what the 80 m sensor sees around every + crossing of the interior is one pattern ...
    half = 100.0
    assert half < min(layout.pitch) / 2 - layout.street_width
    wins = _windows(layout, grid, half)
    assert len(wins) >= 50
    assert all(np.array_equal(w, wins[0]) for w in wins[1:])
    # ... and its walls are rough (not a plain cross)
    assert 0.25 < wins[0].mean() < 0.5
    assert len({int(w.sum()) for w in wins}) == 1
    # the varied world's windows all differ
    vlayout, vgrid = default_world
    vwins = _windows(vlayout, vgrid, half)
    differ = [(vwins[0] != w).sum() for w in vwins[1:]]
    assert min(differ) > 100


def test_identical_blocks_keep_the_varied_layout() -> None:
    for seed in (0, 1):
        varied, identical = (hse_layout(**SMALL, seed=seed, blocks=b) for b in BLOCKS)
        assert np.array_equal(varied.h_present, identical.h_present)
        assert np.array_equal(varied.v_present, identical.v_present)
        assert [(a.vertical, a.street, a.segment) for a in varied.alleys] == [
            (a.vertical, a.street, a.segment) for a in identical.alleys
        ]
        assert identical.blocks == "identical" and varied.blocks == "varied"


def test_identical_alleys_are_one_pattern(
    identical_world: tuple[HSELayout, OccupancyGrid],
) -> None:
    layout, grid = identical_world
    assert len(layout.alleys) >= 5
    offsets, depths, shapes = set(), set(), set()
    res = layout.resolution
    for a in layout.alleys:
        along_c, cross_c = (layout.ys, layout.xs) if a.vertical else (layout.xs, layout.ys)
        offsets.add(a.along - along_c[a.segment])
        depths.add(abs(a.end - cross_c[a.street]))
        # the alley's raster from its mouth to its end, in the alley's own frame
        sign = 1 if a.end > cross_c[a.street] else -1
        free = grid.free.T if a.vertical else grid.free
        r0 = int(cross_c[a.street] // res)
        rows = r0 + sign * np.arange(
            int(layout.street_width // res), int(abs(a.end - cross_c[a.street]) // res) + 8
        )
        c = int(a.along // res)
        shapes.add(free[rows, c - 10 : c + 11].tobytes())
    assert len(offsets) == 1 and len(depths) == 1
    assert offsets.pop() == pytest.approx(layout.pitch[0] / 2, abs=res)
    assert len(shapes) <= 2  # one pattern, or its mirror image across the street


def _crossing_scan_p(layout: HSELayout, grid: OccupancyGrid, pairs: int) -> list[float]:
    """Scan-test p-values of simulated scans at pairs of + crossings (the second robot
    up to a cell off the meet point), as the SLAM runs it (range sigma with a quarter cell)."""
    from hsslam.associate.scan import scan_probability
    from hsslam.robot import RobotParams
    from hsslam.robot.sensor import RayCaster, take_scan

    params = RobotParams()
    caster = RayCaster(grid)
    rng = np.random.default_rng(5)
    sigma = math.hypot(params.range_sigma, 0.25 * layout.resolution)
    crossings = _plus_crossings(layout)
    p = []
    for _ in range(pairs):
        (j0, i0), (j1, i1) = (crossings[n] for n in rng.choice(len(crossings), 2, replace=False))
        scans = []
        for j, i, jitter in ((j0, i0, 0.0), (j1, i1, layout.resolution / 2)):
            pose = np.array([layout.xs[i], layout.ys[j], 0.0])
            pose[:2] += rng.uniform(-jitter, jitter, 2)
            scans.append(take_scan(caster, pose, params.n_beams, params.max_range,
                                   params.range_sigma, rng))  # fmt: skip
        p.append(scan_probability(scans[1], 0.0, scans[0], sigma))
    return p


def test_scans_at_identical_crossings_pass_the_scan_test(
    identical_world: tuple[HSELayout, OccupancyGrid],
    default_world: tuple[HSELayout, OccupancyGrid],
) -> None:
    same = _crossing_scan_p(*identical_world, pairs=6)
    assert min(same) > 1e-3
    varied = _crossing_scan_p(*default_world, pairs=6)
    assert max(varied) < 1e-3


# --- the sparse layout -----------------------------------------------------------------------


def test_sparse_default_fits_the_paper() -> None:
    from hsslam.gvg import extract_gvg

    for seed in (0, 1):
        layout = hse_layout(seed=seed, layout="sparse")
        grid = render_hse(layout)
        _check_gvg_against_layout(layout, grid)
        gvg = extract_gvg(grid)
        assert abs(len(gvg) - 240) <= 0.15 * 240
        kx, ky = layout.lattice
        chords = round(0.02 * (kx * ky - 1))
        # a spanning tree plus its chords: each chord closes one loop
        assert gvg.graph.number_of_edges() - len(gvg) + 1 == chords == layout.expected_faces
        assert 5 <= chords <= 15
        assert len(gvg.boundary_nodes) > 0.3 * len(gvg)  # a tree's many dead ends
        _, count = ndimage.label(grid.free)
        assert count == 1


def test_sparse_and_identical_combine() -> None:
    layout = hse_layout(layout="sparse", blocks="identical")
    grid = render_hse(layout)
    assert (layout.layout, layout.blocks) == ("sparse", "identical")
    plain = hse_layout(layout="sparse")
    assert np.array_equal(layout.h_present, plain.h_present)
    wins = _windows(layout, grid, 60.0)
    assert len(wins) >= 3
    assert all(np.array_equal(w, wins[0]) for w in wins[1:])
    assert grid == hse(layout="sparse", blocks="identical")
    assert grid != render_hse(plain)


def test_sparse_is_deterministic_and_seeded() -> None:
    a, b = (hse(**SMALL, seed=4, layout="sparse") for _ in range(2))
    assert np.array_equal(a.cells, b.cells)
    other = hse_layout(**SMALL, seed=5, layout="sparse")
    mine = hse_layout(**SMALL, seed=4, layout="sparse")
    assert not np.array_equal(other.h_present, mine.h_present)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"blocks": "same"}, r"option 'blocks' must be 'varied' or 'identical', got 'same'"),
        ({"layout": "tree"}, r"option 'layout' must be 'grid' or 'sparse', got 'tree'"),
        ({"layout": None}, r"option 'layout' must be 'grid' or 'sparse', got None"),
        ({"chord_fraction": 2.0}, r"option 'chord_fraction' must be in \[0, 1\.0\], got 2\.0"),
    ],
)
def test_bad_kinds_raise_one_line_world_error(kwargs: dict, match: str) -> None:
    with pytest.raises(WorldError, match=match) as info:
        hse(**SMALL, **kwargs)
    assert "\n" not in str(info.value)


@settings(max_examples=15, deadline=None)
@given(
    size_m=st.floats(500.0, 1000.0),
    nodes=st.integers(6, 30),
    seed=st.integers(0, 2**32 - 1),
    blocks=st.sampled_from(BLOCKS),
    layout=st.sampled_from(LAYOUTS),
    chord_fraction=st.sampled_from([0.0, 0.02, 0.1]),
)
def test_small_kinds_keep_the_generator_invariants(
    size_m: float, nodes: int, seed: int, blocks: str, layout: str, chord_fraction: float
) -> None:
    kwargs = {"blocks": blocks, "layout": layout, "chord_fraction": chord_fraction}
    try:
        plan = hse_layout(size_m, nodes, seed, **kwargs)
    except WorldError as exc:
        assert "too small" in str(exc)
        return
    grid = render_hse(plan)
    assert grid == hse(size_m, nodes, seed, **kwargs)
    _, count = ndimage.label(grid.free)
    assert count == 1
    assert _centre_line_clearance(plan, grid).min() >= plan.street_width / 2 - plan.resolution
    deg = plan.degree
    if layout == "sparse":
        kx, ky = plan.lattice
        assert np.all(deg >= 1)  # a spanning tree reaches every intersection
        assert plan.expected_faces == min(
            round(chord_fraction * (kx * ky - 1)), 2 * kx * ky - kx - ky - (kx * ky - 1)
        )
    _check_gvg_against_layout(plan, grid, loops_below_blocks=False)
