"""Tests of GVG extraction (hsslam.gvg.extract), its JSON I/O and its plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from hsslam.errors import GVGError
from hsslam.gvg import GVG, NodeType, extract_gvg, load_gvg_json, save_gvg_json
from hsslam.world import OccupancyGrid, load_map, plus_world, ring_world, room_world, t_world
from hsslam.world.grid import OCCUPIED, UNKNOWN

MAPS = Path(__file__).resolve().parents[1] / ".." / "shared" / "maps"
needs_maps = pytest.mark.skipif(not MAPS.is_dir(), reason=f"shared maps not found at {MAPS}")


def _angles_deg(gvg: GVG, node: int) -> np.ndarray:
    return np.degrees(gvg.node(node).edge_angles)


def _angle_error_deg(got: np.ndarray, want: np.ndarray) -> float:
    diff = (np.asarray(got) - np.asarray(want) + 180.0) % 360.0 - 180.0
    return float(np.abs(diff).max())


def _xy(gvg: GVG, ids: list[int] | None = None) -> np.ndarray:
    return np.array([gvg.node(i).xy for i in (gvg.node_ids if ids is None else ids)])


# --- analytic worlds ----------------------------------------------------------------------


def test_plus_has_one_degree4_centre_node_with_axis_directions() -> None:
    grid = plus_world(width=4.0, length=30.0, resolution=0.1)
    gvg = extract_gvg(grid)
    assert gvg.degree_counts() == {1: 4, 4: 1}
    (centre,) = gvg.meet_nodes
    assert np.linalg.norm(gvg.node(centre).xy) <= grid.resolution
    assert _angle_error_deg(_angles_deg(gvg, centre), [-180.0, -90.0, 0.0, 90.0]) <= 2.0
    # the arms end half a corridor width before the end walls (the dead-end fork)
    ends = _xy(gvg, gvg.boundary_nodes)
    assert np.allclose(np.sort(np.abs(ends).max(axis=1)), 13.0, atol=2 * grid.resolution)
    assert gvg.is_connected()


def test_t_has_one_degree3_node_at_the_three_obstacle_meet_point() -> None:
    width = 4.0
    gvg = extract_gvg(t_world(width=width, length=30.0, resolution=0.1))
    assert gvg.degree_counts() == {1: 3, 3: 1}
    (meet,) = gvg.meet_nodes
    node = gvg.node(meet)
    assert node.type is NodeType.MEET
    # Equidistant to the bottom wall and the two corners: (0, w/8) with clearance 5w/8; the
    # thinned skeleton passes within a few cells of it.
    assert abs(node.xy[0]) <= 0.1
    assert -0.1 <= node.xy[1] <= width / 8 + 0.1
    assert _angle_error_deg(_angles_deg(gvg, meet), [-180.0, 0.0, 90.0]) <= 3.0


def test_ring_is_one_cycle_held_by_one_degree2_node() -> None:
    side = 30.0
    gvg = extract_gvg(ring_world(width=4.0, length=side, resolution=0.1))
    assert gvg.degree_counts() == {2: 1}
    (edge,) = gvg.edges
    assert edge.u == edge.v
    assert gvg.node(edge.u).type is NodeType.MEET
    # the centre line is a square of side 30 m; the corners are cut by less than 4 %
    assert 0.96 * 4 * side <= edge.length <= 4 * side
    assert np.allclose(edge.polyline[0], edge.polyline[-1])


def test_room_is_one_axis_edge_between_two_boundary_nodes() -> None:
    gvg = extract_gvg(room_world(width=8.0, length=12.0, resolution=0.1))
    assert gvg.degree_counts() == {1: 2}
    ends = _xy(gvg, gvg.boundary_nodes)
    # the axis runs between the points half the width (4 m) from the end walls: x = +-2
    assert np.allclose(np.sort(ends[:, 0]), [-2.0, 2.0], atol=0.15)
    assert np.allclose(ends[:, 1], 0.0, atol=0.1)
    assert gvg.edges[0].length == pytest.approx(4.0, abs=0.3)


def test_unknown_cells_are_obstacles() -> None:
    grid = plus_world(width=4.0, length=30.0, resolution=0.1)
    cells = grid.cells.copy()
    cells[cells == OCCUPIED] = UNKNOWN
    gvg = extract_gvg(OccupancyGrid(cells, grid.resolution, grid.origin))
    assert gvg.degree_counts() == {1: 4, 4: 1}


def test_no_free_space_raises() -> None:
    grid = OccupancyGrid(np.full((20, 20), OCCUPIED, dtype=np.int8), 0.1)
    with pytest.raises(GVGError, match="no GVG edge"):
        extract_gvg(grid)


def test_bad_parameter_raises_naming_it() -> None:
    with pytest.raises(GVGError, match="min_angle"):
        extract_gvg(plus_world(), min_angle=4.0)


@settings(max_examples=25, deadline=None)
@given(
    width=st.floats(2.0, 6.0),
    resolution=st.floats(0.08, 0.25),
)
def test_plus_property_centre_and_four_directions(width: float, resolution: float) -> None:
    # corridors at least 12 cells wide, so that the skeleton resolves the crossing
    width = max(width, 12 * resolution)
    grid = plus_world(width=width, length=8 * width, resolution=resolution)
    gvg = extract_gvg(grid)
    assert gvg.degree_counts() == {1: 4, 4: 1}
    (centre,) = gvg.meet_nodes
    assert np.linalg.norm(gvg.node(centre).xy) <= 1.5 * resolution
    assert _angle_error_deg(_angles_deg(gvg, centre), [-180.0, -90.0, 0.0, 90.0]) <= 2.0


def _rotated_plus(theta: float, width: float, resolution: float) -> OccupancyGrid:
    """Two corridors ``width`` m wide crossing at the origin, turned by ``theta`` radians."""
    half = 4.0 * width + 1.0
    n = int(np.ceil(2 * half / resolution))
    n += n % 2
    c = (np.arange(n) + 0.5) * resolution - n * resolution / 2
    x, y = np.meshgrid(c, c)
    u = np.cos(theta) * x + np.sin(theta) * y
    v = -np.sin(theta) * x + np.cos(theta) * y
    arm = 4.0 * width
    free = ((np.abs(v) < width / 2) & (np.abs(u) < arm)) | (
        (np.abs(u) < width / 2) & (np.abs(v) < arm)
    )
    start = -n * resolution / 2
    return OccupancyGrid.from_free_mask(free, resolution, (start, start, 0.0))


@settings(max_examples=20, deadline=None)
@given(theta=st.floats(0.0, np.pi / 2), width=st.floats(2.5, 5.0))
# corner bisectors at an arm's end that the distinctness test keeps (staircase walls)
@example(theta=1.046759561861823, width=2.7890625)
# a 2.6-degree direction error: the staircase of a 25-cell street bends the first metres
@example(theta=0.75, width=2.5625)
def test_oblique_plus_property_centre_and_four_directions(theta: float, width: float) -> None:
    # staircase walls at any angle: still one crossing at the origin, arms along theta + k pi/2
    gvg = extract_gvg(_rotated_plus(theta, width, 0.1))
    assert gvg.degree_counts() == {1: 4, 4: 1}
    (centre,) = gvg.meet_nodes
    assert np.linalg.norm(gvg.node(centre).xy) <= 0.15
    want = np.degrees(theta) + np.array([0.0, 90.0, 180.0, 270.0])
    diff = (_angles_deg(gvg, centre)[:, None] - want[None, :] + 180.0) % 360.0 - 180.0
    # within 3 degrees: a direction read off staircase walls 2.5-5 m apart (25-50 cells)
    assert np.abs(diff).min(axis=1).max() <= 3.0


@settings(max_examples=25, deadline=None)
@given(
    dx=st.floats(-1000.0, 1000.0),
    dy=st.floats(-1000.0, 1000.0),
)
def test_translating_the_origin_translates_the_graph(dx: float, dy: float) -> None:
    base = t_world(width=3.0, length=20.0, resolution=0.1)
    moved = OccupancyGrid(
        base.cells, base.resolution, (base.origin[0] + dx, base.origin[1] + dy, 0.0)
    )
    a, b = extract_gvg(base), extract_gvg(moved)
    assert a.degree_counts() == b.degree_counts()
    assert np.allclose(_xy(b), _xy(a) + np.array([dx, dy]), atol=1e-6)
    for ea, eb in zip(
        sorted(a.edges, key=lambda e: (e.u, e.v)),
        sorted(b.edges, key=lambda e: (e.u, e.v)),
        strict=True,
    ):
        assert np.allclose(eb.polyline, ea.polyline + np.array([dx, dy]), atol=1e-6)
    for i in a.node_ids:
        # the same directions up to rounding (an angle at -pi may come back as +pi)
        diff = a.node(i).edge_angles[:, None] - b.node(i).edge_angles[None, :]
        wrapped = np.abs((diff + np.pi) % (2 * np.pi) - np.pi)
        assert wrapped.min(axis=1).max() <= 1e-6


def _rough_corridor(seed: int) -> OccupancyGrid:
    """A corridor 6 m wide (y in [3, 9] m) and 38 m long at 0.1 m whose walls have a dent
    every 2 m on each side, 0.3-1.5 m deep and 0.4-1.1 m wide (each would grow a spur of the
    plain skeleton), except near the two ends (where a slot next to the end wall makes a
    true GVG edge from the dead end's fork to the slot's rim)."""
    rng = np.random.default_rng(seed)
    free = np.zeros((120, 400), dtype=bool)
    free[30:90, 10:390] = True
    for c0 in range(60, 340, 20):
        for side in ("bottom", "top"):
            depth = int(rng.integers(3, 16))
            width = int(rng.integers(4, 12))
            c = c0 + int(rng.integers(0, 8))
            if side == "bottom":
                free[30 - depth : 30, c : c + width] = True
            else:
                free[90 : 90 + depth, c : c + width] = True
    return OccupancyGrid.from_free_mask(free, 0.1)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_rough_wall_ripples_make_no_branches(seed: int) -> None:
    gvg = extract_gvg(_rough_corridor(seed))
    assert gvg.degree_counts() == {1: 2}
    (edge,) = gvg.edges
    assert np.abs(edge.polyline[:, 1] - 6.0).max() <= 0.8
    assert edge.length == pytest.approx(38.0 - 6.0, abs=1.5)


def test_square_room_has_no_gvg() -> None:
    # all four corner bisectors meet in the centre: no point sees two distinct walls
    with pytest.raises(GVGError, match="no GVG edge"):
        extract_gvg(room_world(width=8.0, length=8.0001, resolution=0.1))


def test_min_clearance_closes_narrow_passages() -> None:
    # two rooms joined by a 0.6 m door: a GVG edge through it until min_clearance > 0.3 m
    free = np.zeros((100, 200), dtype=bool)
    free[10:90, 10:95] = True
    free[10:90, 105:190] = True
    free[47:53, 95:105] = True
    grid = OccupancyGrid.from_free_mask(free, 0.1)
    through = extract_gvg(grid)
    assert through.is_connected()
    xs = np.concatenate([e.polyline[:, 0] for e in through.edges])
    assert xs.min() < 9.0 and xs.max() > 11.0
    left_only = extract_gvg(grid, min_clearance=0.35)
    xs = np.concatenate([e.polyline[:, 0] for e in left_only.edges])
    assert (xs < 9.6).all() or (xs > 10.4).all()


def test_map_yaw_rotates_the_graph() -> None:
    base = t_world(width=3.0, length=20.0, resolution=0.1)
    x0, y0, _ = base.origin
    yaw = np.pi / 2
    rotated = OccupancyGrid(base.cells, base.resolution, (-y0, x0, yaw))
    a, b = extract_gvg(base), extract_gvg(rotated)
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    assert a.degree_counts() == b.degree_counts()
    got = np.sort(_xy(b), axis=0)
    want = np.sort(_xy(a) @ rot.T, axis=0)
    assert np.allclose(got, want, atol=1e-6)


@needs_maps
def test_largest_only_false_keeps_the_free_pockets() -> None:
    grid = load_map(MAPS / "depot" / "depot.yaml")
    every = extract_gvg(grid, largest_only=False)
    main = extract_gvg(grid)
    assert not every.is_connected()
    assert len(every) > len(main)
    import networkx as nx

    # the kept component is the one of largest total length, with the same counts
    best = max(
        nx.connected_components(every.graph),
        key=lambda c: sum(
            d["polyline"].shape[0] for *_, d in every.graph.subgraph(c).edges(data=True)
        ),
    )
    sub = every.graph.subgraph(best)
    assert sorted(d for _, d in sub.degree()) == sorted(main.node(i).degree for i in main.node_ids)


# --- real maps ----------------------------------------------------------------------------


def _node_spacing_ok(gvg: GVG) -> float:
    """Smallest node distance over the smaller of the two clearances (>= 1: no node lies in
    another's clearance disc, i.e. no cluster of nodes in one junction)."""
    xy = _xy(gvg)
    c = np.array([gvg.node(i).clearance for i in gvg.node_ids])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return float((d / np.minimum.outer(c, c)).min())


@needs_maps
def test_warehouse032_rack_lattice() -> None:
    grid = load_map(MAPS / "warehouse032" / "map.yaml")
    gvg = extract_gvg(grid)
    # 44 crossings, 40 T junctions, 32 dead ends at the map border (all 4 sides, 8 each);
    # a plain skeleton splits two of the crossings into pairs of forks (42 / 44 / 32).
    assert gvg.degree_counts() == {1: 32, 3: 40, 4: 44}
    assert gvg.is_connected()
    ends = _xy(gvg, gvg.boundary_nodes)
    half = 20.0  # the map spans [-20, 20] m in x and y
    assert np.all(np.abs(ends).max(axis=1) >= half - 1.0)
    # corridors are 16 cells (1.07 m) wide; no two nodes are closer than that
    assert pdist(_xy(gvg)).min() >= 16 * grid.resolution
    assert _node_spacing_ok(gvg) >= 1.0


@needs_maps
def test_tb3_world_pillar_lattice_and_nothing_outside() -> None:
    grid = load_map(MAPS / "tb3_world" / "map.yaml")
    gvg = extract_gvg(grid)
    # 3 x 3 pillars: 4 meet points between four pillars, 8 between two pillars and the wall
    assert gvg.degree_counts() == {3: 8, 4: 4}
    assert gvg.is_connected()
    inner = [i for i in gvg.node_ids if gvg.node(i).degree == 4]
    assert np.abs(_xy(gvg, inner)).max() <= 0.8
    # every polyline point stays in the free arena, never in the unknown space outside
    points = np.concatenate([e.polyline for e in gvg.edges])
    assert grid.is_free(points).all()
    assert np.abs(points).max() <= 2.5
    assert pdist(_xy(gvg)).min() >= 1.0
    assert _node_spacing_ok(gvg) >= 1.0


@needs_maps
def test_depot_connected_without_wall_spurs() -> None:
    grid = load_map(MAPS / "depot" / "depot.yaml")
    gvg = extract_gvg(grid)
    assert gvg.is_connected()
    assert gvg.boundary_nodes == []  # the rough scanned walls grow no dead ends
    assert 30 <= len(gvg.meet_nodes) <= 45
    assert _node_spacing_ok(gvg) >= 1.0
    points = np.concatenate([e.polyline for e in gvg.edges])
    assert grid.is_free(points).all()


@needs_maps
def test_extraction_is_deterministic() -> None:
    grid = load_map(MAPS / "depot" / "depot.yaml")
    _assert_same(extract_gvg(grid), extract_gvg(grid))


# --- the default hyper-symmetric world -----------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_hse_meet_count_connected_and_spaced(seed: int) -> None:
    from hsslam.world.hse import hse, hse_layout

    layout = hse_layout(seed=seed)
    gvg = extract_gvg(hse(seed=seed))
    requested = 240
    assert abs(len(gvg.meet_nodes) - requested) <= 0.1 * requested
    assert len(gvg.meet_nodes) == layout.expected_meet_nodes
    assert len(gvg.boundary_nodes) == layout.expected_boundary_nodes
    assert gvg.is_connected()
    assert pdist(_xy(gvg)).min() >= layout.street_width
    assert set(gvg.degree_counts()) <= {1, 3, 4}


# --- JSON round trip ----------------------------------------------------------------------


def _assert_same(a: GVG, b: GVG) -> None:
    assert a.node_ids == b.node_ids
    for i in a.node_ids:
        na, nb = a.node(i), b.node(i)
        assert np.array_equal(na.xy, nb.xy)
        assert na.type is nb.type and na.clearance == nb.clearance
        assert np.array_equal(na.edge_angles, nb.edge_angles)
        assert [s.edge for s in na.slots] == [s.edge for s in nb.slots]
    ea = {(e.u, e.v, e.key): e for e in a.edges}
    eb = {(e.u, e.v, e.key): e for e in b.edges}
    assert ea.keys() == eb.keys()
    for k, e in ea.items():
        assert np.array_equal(e.polyline, eb[k].polyline)
        assert np.array_equal(e.clearance, eb[k].clearance)
        assert e.length == eb[k].length


@pytest.mark.parametrize("world", [plus_world, ring_world, t_world])
def test_json_round_trip_is_equal(world, tmp_path: Path) -> None:
    gvg = extract_gvg(world())
    path = save_gvg_json(gvg, tmp_path / "gvg.json")
    data = json.loads(path.read_text())
    assert {"id", "x", "y", "type", "degree", "clearance", "edge_angles"} <= set(data["nodes"][0])
    assert {"u", "v", "length", "polyline"} <= set(data["edges"][0])
    _assert_same(gvg, load_gvg_json(path))


_coord = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


@st.composite
def _random_gvg(draw: st.DrawFn) -> GVG:
    import networkx as nx

    n = draw(st.integers(1, 5))
    graph = nx.MultiGraph()
    for i in range(n):
        graph.add_node(
            i,
            xy=np.array([draw(_coord), draw(_coord)]),
            type=draw(st.sampled_from([NodeType.MEET, NodeType.BOUNDARY])),
            clearance=draw(st.floats(0.0, 50.0)),
        )
    for _ in range(draw(st.integers(1, 6))):
        u, v = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        k = draw(st.integers(2, 6))
        poly = np.array([[draw(_coord), draw(_coord)] for _ in range(k)])
        clear = np.array([draw(st.floats(0.0, 50.0)) for _ in range(k)])
        graph.add_edge(u, v, polyline=poly, clearance=clear, start=u)
    return GVG(graph, tangent_scale=draw(st.floats(0.1, 5.0)))


@settings(max_examples=50, deadline=None)
@given(gvg=_random_gvg())
def test_json_round_trip_property(gvg: GVG, tmp_path_factory: pytest.TempPathFactory) -> None:
    path = tmp_path_factory.mktemp("gvg") / "gvg.json"
    back = load_gvg_json(save_gvg_json(gvg, path))
    _assert_same(gvg, back)
    assert back.tangent_scale == gvg.tangent_scale


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.pop("nodes"), "'nodes'"),
        (lambda d: d["nodes"][0].__setitem__("x", "east"), "nodes[0].x"),
        (lambda d: d["nodes"][1].__setitem__("type", "junction"), "nodes[1].type"),
        (lambda d: d["edges"][0].__setitem__("u", 99), "edges[0].u"),
        (lambda d: d["edges"][0].__setitem__("polyline", [[0.0, 0.0]]), "edges[0].polyline"),
        (lambda d: d["edges"][0]["polyline"][1].__setitem__(0, None), "edges[0].polyline[1][0]"),
        (lambda d: d["nodes"][0].__setitem__("degree", 7), "nodes[0].degree"),
        (lambda d: d["edges"][0].__setitem__("length", 1e6), "'length'"),
    ],
)
def test_malformed_json_names_file_and_field(mutate, field: str, tmp_path: Path) -> None:
    path = save_gvg_json(extract_gvg(plus_world()), tmp_path / "gvg.json")
    data = json.loads(path.read_text())
    mutate(data)
    path.write_text(json.dumps(data))
    with pytest.raises(GVGError) as info:
        load_gvg_json(path)
    assert str(path) in str(info.value)
    assert field in str(info.value)


def _assert_node_link_graph_is(gvg: GVG, path: Path) -> None:
    import networkx as nx

    g = nx.node_link_graph(json.loads(path.read_text()), edges="edges")
    assert isinstance(g, nx.MultiGraph) and not g.is_directed()
    assert sorted(g.nodes) == sorted(gvg.node_ids)
    for i in gvg.node_ids:
        n, attrs = gvg.node(i), g.nodes[i]
        assert (attrs["x"], attrs["y"]) == (n.xy[0], n.xy[1])
        assert attrs["type"] == n.type.value and attrs["degree"] == n.degree
    want = {(e.u, e.v, e.key): e for e in gvg.edges}
    got = {(u, v, k): d for u, v, k, d in g.edges(keys=True, data=True)}
    assert len(got) == len(want) == g.number_of_edges()
    for (u, v, k), e in want.items():
        d = got[(u, v, k)] if (u, v, k) in got else got[(v, u, k)]
        assert np.array_equal(np.array(d["polyline"]), e.polyline) and d["length"] == e.length
    assert g.graph["tangent_scale"] == gvg.tangent_scale


@pytest.mark.parametrize("world", [plus_world, ring_world, t_world])
def test_json_is_networkx_node_link_data(world, tmp_path: Path) -> None:
    gvg = extract_gvg(world())
    _assert_node_link_graph_is(gvg, save_gvg_json(gvg, tmp_path / "gvg.json"))


@settings(max_examples=30, deadline=None)
@given(gvg=_random_gvg())
def test_node_link_property(gvg: GVG, tmp_path_factory: pytest.TempPathFactory) -> None:
    path = save_gvg_json(gvg, tmp_path_factory.mktemp("gvg") / "gvg.json")
    _assert_node_link_graph_is(gvg, path)


def test_files_without_node_link_keys_and_node_link_only_edges_load(tmp_path: Path) -> None:
    gvg = extract_gvg(t_world())
    data = json.loads(save_gvg_json(gvg, tmp_path / "gvg.json").read_text())
    old = {k: v for k, v in data.items() if k not in ("directed", "multigraph", "graph")}
    old["edges"] = [
        {k: v for k, v in e.items() if k not in ("source", "target")} for e in old["edges"]
    ]
    (tmp_path / "old.json").write_text(json.dumps(old))
    _assert_same(gvg, load_gvg_json(tmp_path / "old.json"))
    link = dict(data)
    link["edges"] = [{k: v for k, v in e.items() if k not in ("u", "v")} for e in data["edges"]]
    (tmp_path / "link.json").write_text(json.dumps(link))
    _assert_same(gvg, load_gvg_json(tmp_path / "link.json"))


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.__setitem__("directed", True), "field 'directed' must be false"),
        (lambda d: d.__setitem__("multigraph", False), "field 'multigraph' must be true"),
        (lambda d: d["edges"][1].__setitem__("target", 77), "field 'edges[1].target' is 77 but"),
        (lambda d: d["edges"][0].__setitem__("source", "a"), "field 'edges[0].source' is 'a'"),
    ],
)
def test_bad_node_link_fields_name_file_field_and_value(mutate, message, tmp_path: Path) -> None:
    path = save_gvg_json(extract_gvg(plus_world()), tmp_path / "gvg.json")
    data = json.loads(path.read_text())
    mutate(data)
    path.write_text(json.dumps(data))
    with pytest.raises(GVGError) as info:
        load_gvg_json(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


def test_not_json_raises(tmp_path: Path) -> None:
    path = tmp_path / "gvg.json"
    path.write_text("{nodes: ")
    with pytest.raises(GVGError, match="not valid JSON"):
        load_gvg_json(path)


# --- plot ---------------------------------------------------------------------------------


def test_plot_gvg_writes_a_png_of_the_world_extent(tmp_path: Path) -> None:
    from PIL import Image

    from hsslam.plot import plot_gvg

    grid = t_world()
    out = plot_gvg(grid, extract_gvg(grid), tmp_path / "gvg.png", title="T")
    with Image.open(out) as img:
        assert img.format == "PNG"
        assert img.size[0] >= 800 and img.size[1] >= 400


def test_plot_module_does_not_import_pyplot() -> None:
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    code = "import sys, hsslam.plot; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True
    )
    assert out.stdout.strip() == "False"
