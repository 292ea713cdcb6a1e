"""Tests of hsslam.explore: the map belief, RNNA and DFS, and the oracle exploration."""

from __future__ import annotations

import math
from collections import Counter

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.errors import HSSLAMError
from hsslam.explore import (
    DFS,
    RNNA,
    STRATEGIES,
    ExploreError,
    MapBelief,
    RNNAPaper,
    explore_oracle,
    make_strategy,
)
from hsslam.explore.synthetic import gvg_from_graph, lattice_gvg
from hsslam.gvg.graph import GVG

# --- helpers -------------------------------------------------------------------------------


def check_invariants(b: MapBelief) -> None:
    """Links are symmetric with equal lengths, and the open set is exactly the nodes with an
    unexplored slot."""
    for n in b.node_ids:
        for s in range(b.degree(n)):
            link = b.neighbour_link(n, s)
            if link is None:
                continue
            back = b.neighbour_link(link.node, link.slot)
            assert back is not None
            assert (back.node, back.slot) == (n, s)
            assert back.length == link.length
    expected_open = [n for n in b.node_ids if b.unexplored_slots(n)]
    assert b.open_nodes() == expected_open
    assert b.n_open() == len(expected_open)
    for n in b.node_ids:
        assert b.is_open(n) == (n in expected_open)


def quad(b: MapBelief, degree: int = 4) -> int:
    """A meet node with ``degree`` evenly spaced slots."""
    return b.add_node(np.linspace(-math.pi, math.pi, degree, endpoint=False), "meet")


def edge_counts(gvg: GVG, traversals) -> Counter:
    return Counter(gvg.slot(n, s).edge for n, s in traversals)


def path_gvg(lengths: list[float]) -> GVG:
    """A path 0 - 1 - ... along the x axis with the given edge lengths (metres)."""
    g = nx.MultiGraph()
    x = np.concatenate([[0.0], np.cumsum(lengths)])
    g.add_nodes_from(range(len(x)))
    g.add_edges_from((i, i + 1) for i in range(len(lengths)))
    return gvg_from_graph(g, {i: (x[i], 0.0) for i in range(len(x))}, clearance=0.1)


def triangle_gvg() -> GVG:
    g = nx.MultiGraph([(0, 1), (1, 2), (2, 0)])
    pos = {0: (0.0, 0.0), 1: (1.0, 0.0), 2: (0.5, math.sqrt(3) / 2)}
    return gvg_from_graph(g, pos, clearance=0.05)


def ring_with_spur_gvg() -> GVG:
    """A hexagonal ring 0..5 with a two-edge spur 3 - 6 - 7 ending in a dead end."""
    g = nx.MultiGraph([(i, (i + 1) % 6) for i in range(6)] + [(3, 6), (6, 7)])
    pos = {i: (10 * math.cos(i * math.pi / 3), 10 * math.sin(i * math.pi / 3)) for i in range(6)}
    pos |= {6: (-20.0, 0.0), 7: (-30.0, 0.0)}
    return gvg_from_graph(g, pos, clearance=0.5)


def loops_gvg() -> GVG:
    """Self-loops, a triple of parallel edges and a dead end: 0 has a self-loop and three
    parallel edges to 1; 1 has a self-loop and an edge to the dead end 2."""
    g = nx.MultiGraph([(0, 0), (0, 1), (0, 1), (0, 1), (1, 1), (1, 2)])
    return gvg_from_graph(g, {0: (0.0, 0.0), 1: (30.0, 0.0), 2: (60.0, 0.0)}, clearance=0.5)


# --- MapBelief -----------------------------------------------------------------------------


def test_add_node_ids_and_open_status():
    b = MapBelief()
    assert [quad(b), quad(b, 3), b.add_node([], "meet")] == [0, 1, 2]
    assert b.open_nodes() == [0, 1]
    assert b.n_open() == 2
    assert b.unexplored_slots(1) == [0, 1, 2]
    assert b.degree(0) == 4
    assert str(b.node_type(2)) == "meet"
    assert b.closest_open(2) is None  # the isolated node reaches nothing


def test_link_and_unlink_keep_symmetry_and_open_status():
    b = MapBelief()
    a, c = quad(b, 3), b.add_node([0.0], "boundary")
    b.link(a, 1, c, 0, 12.5)
    assert b.neighbour(a, 1) == (c, 0)
    assert b.neighbour(c, 0) == (a, 1)
    assert b.neighbour_link(c, 0).length == 12.5
    assert b.neighbour(a, 0) is None
    assert b.open_nodes() == [a]  # the boundary node is closed by its only edge
    assert b.unexplored_slots(a) == [0, 2]
    check_invariants(b)
    undone = b.unlink(c, 0)
    assert (undone.node, undone.slot, undone.length) == (a, 1, 12.5)
    assert b.open_nodes() == [a, c]
    assert b.unexplored_slots(a) == [0, 1, 2]
    check_invariants(b)


def test_self_loop_and_parallel_edges():
    b = MapBelief()
    a, c = quad(b), quad(b, 3)
    b.link(a, 0, a, 2, 40.0)  # self-loop through two slots
    b.link(a, 1, c, 0, 10.0)
    b.link(a, 3, c, 2, 7.0)  # parallel to the edge above, shorter
    assert b.neighbour(a, 0) == (a, 2)
    assert b.neighbour(a, 2) == (a, 0)
    assert not b.is_open(a)
    assert b.open_nodes() == [c]
    assert len(b.edges()) == 3
    g = b.to_networkx()
    assert g.number_of_edges(a, a) == 1
    assert g.number_of_edges(a, c) == 2
    # The shorter of the parallel edges is the move, and its length is the path length.
    assert b.shortest_path(a, c) == [(a, 3)]
    assert b.shortest_path_length(a, c) == 7.0
    assert b.shortest_path(c, a) == [(c, 2)]
    check_invariants(b)
    b.unlink(a, 2)  # undoing the self-loop from either end frees both slots
    assert b.unexplored_slots(a) == [0, 2]
    check_invariants(b)


def test_link_errors():
    b = MapBelief()
    a, c = quad(b), quad(b)
    b.link(a, 0, c, 0, 1.0)
    with pytest.raises(ExploreError, match="no map node 7"):
        b.link(a, 1, 7, 0, 1.0)
    with pytest.raises(ExploreError, match="has no slot 4"):
        b.link(a, 4, c, 1, 1.0)
    with pytest.raises(ExploreError, match="already explored"):
        b.link(a, 0, c, 1, 1.0)
    with pytest.raises(ExploreError, match="to itself"):
        b.link(a, 1, a, 1, 1.0)
    with pytest.raises(ExploreError, match="> 0"):
        b.link(a, 1, c, 1, 0.0)
    with pytest.raises(ExploreError, match="finite"):
        b.link(a, 1, c, 1, float("nan"))
    with pytest.raises(ExploreError, match="not linked"):
        b.unlink(a, 1)
    with pytest.raises(ExploreError, match="counter-clockwise"):
        b.add_node([0.0, 2.0, 1.0], "meet")
    with pytest.raises(ExploreError, match="'meet' or 'boundary'"):
        b.add_node([0.0], "corner")
    with pytest.raises(ExploreError, match="no map node"):
        b.is_open(99)
    # Refused links left everything as it was.
    assert [len(b.unexplored_slots(n)) for n in (a, c)] == [3, 3]
    assert issubclass(ExploreError, HSSLAMError)
    check_invariants(b)


def test_merge_moves_links_and_deletes_drop():
    b = MapBelief()
    keep, x, y = quad(b), quad(b), quad(b)
    b.link(keep, 0, x, 0, 5.0)
    drop = quad(b)  # provisional node reached from y, also linked to keep and to itself
    b.link(y, 1, drop, 2, 8.0)
    b.link(drop, 3, keep, 1, 9.0)
    b.link(drop, 0, drop, 1, 30.0)
    # drop's slot d is keep's slot (d + 2) % 4: its links land on keep's slots 0..3, but 0
    # and 1 are taken, so the alignment {2: 0, ...} is refused and the belief is unchanged.
    before = [(n, s, b.neighbour(n, s)) for n in b.node_ids for s in range(4)]
    with pytest.raises(ExploreError, match="already explored"):
        b.merge(keep, drop, {0: 2, 1: 3, 2: 0, 3: 1})
    assert [(n, s, b.neighbour(n, s)) for n in b.node_ids for s in range(4)] == before
    # Keep's free slots are 2 and 3: drop's self-loop cannot also fit. Merge a simpler drop.
    b.unlink(drop, 0)
    b.merge(keep, drop, {2: 2, 3: 3})
    assert drop not in b
    assert b.neighbour(y, 1) == (keep, 2)
    assert b.neighbour(keep, 2) == (y, 1)
    assert b.neighbour_link(keep, 2).length == 8.0
    assert b.neighbour(keep, 3) == (keep, 1)  # the drop-keep edge became a self-loop
    assert b.neighbour(keep, 1) == (keep, 3)
    assert not b.is_open(keep)
    assert quad(b) == drop + 1  # ids are never reused
    check_invariants(b)


def test_merge_moves_a_self_loop_and_validates_the_slot_map():
    b = MapBelief()
    keep, drop, z = quad(b), quad(b), quad(b)
    b.link(drop, 0, drop, 2, 20.0)
    b.link(drop, 1, z, 3, 4.0)
    with pytest.raises(ExploreError, match="not in slot_map"):
        b.merge(keep, drop, {0: 0, 2: 2})
    with pytest.raises(ExploreError, match="two slots to one"):
        b.merge(keep, drop, {0: 1, 1: 1, 2: 2})
    with pytest.raises(ExploreError, match="into itself"):
        b.merge(keep, keep, {})
    b.merge(keep, drop, {0: 1, 1: 2, 2: 3})
    assert b.neighbour(keep, 1) == (keep, 3)
    assert b.neighbour(keep, 3) == (keep, 1)
    assert b.neighbour(z, 3) == (keep, 2)
    assert b.unexplored_slots(keep) == [0]
    assert b.node_ids == [keep, z]
    check_invariants(b)


def test_remove_node_frees_its_neighbours():
    b = MapBelief()
    a, c = quad(b), b.add_node([0.0], "boundary")
    b.link(a, 2, c, 0, 3.0)
    b.remove_node(c)
    assert c not in b
    assert b.unexplored_slots(a) == [0, 1, 2, 3]
    check_invariants(b)


def test_shortest_path_and_closest_open():
    b = MapBelief()
    n = [b.add_node([0.0, math.pi / 2, math.pi, -math.pi / 2], "meet") for _ in range(4)]
    # A square 0-1-2-3-0 with one long side 3-0.
    b.link(n[0], 0, n[1], 2, 1.0)
    b.link(n[1], 1, n[2], 3, 2.0)
    b.link(n[2], 2, n[3], 0, 1.0)
    b.link(n[3], 1, n[0], 3, 10.0)
    assert b.shortest_path(n[0], n[3]) == [(n[0], 0), (n[1], 1), (n[2], 2)]
    assert b.shortest_path_length(n[0], n[3]) == 4.0
    assert b.shortest_path(n[2], n[2]) == []
    assert b.closest_open(n[2]) == n[2]  # open nodes include the current one
    lone = b.add_node([0.0], "boundary")
    with pytest.raises(ExploreError, match="no known path"):
        b.shortest_path(n[0], lone)
    # Close 1 and 2 entirely: from 2, nodes 3 (distance 1) is nearer than 0 (distance 3).
    for k in (1, 2):
        for s in b.unexplored_slots(n[k]):
            b.link(n[k], s, b.add_node([0.0], "boundary"), 0, 1.0)
    assert b.closest_open(n[2]) == n[3]
    assert b.path_to_closest_open(n[2]) == [(n[2], 2)]
    # Equal distances go to the lower id: from 1, nodes 0 (via 1.0) and a new one at 1.0.
    assert b.closest_open(n[1]) == n[0]


def test_open_nodes_near_and_the_slack_rule():
    # A closed hub 0 with spokes of 10, 12 and 16 m to open nodes 1, 2, 3 (ids = age).
    b = MapBelief()
    hub = quad(b, 3)
    spokes = [quad(b, 2) for _ in range(3)]
    for slot, (m, length) in enumerate(zip(spokes, (10.0, 12.0, 16.0), strict=True)):
        b.link(hub, slot, m, 0, length)
    assert b.open_nodes_near(hub) == {1: 10.0}
    assert b.open_nodes_near(hub, 1.25) == {1: 10.0, 2: 12.0}
    assert b.open_nodes_near(hub, 1.6) == {1: 10.0, 2: 12.0, 3: 16.0}
    with pytest.raises(ExploreError, match="slack"):
        b.open_nodes_near(hub, 0.9)
    # Make the nearest open node the youngest: relink so node 3 is at 10 m, node 1 at 16 m.
    b.unlink(hub, 0)
    b.unlink(hub, 2)
    b.link(hub, 0, spokes[2], 0, 10.0)
    b.link(hub, 2, spokes[0], 0, 16.0)
    assert RNNAPaper().next_move(b, hub, None) == 0  # the paper's rule: nearest (node 3)
    assert RNNA(slack=1.25, tie_tolerance=0).next_move(b, hub, None) == 1  # within 12.5 m: 2
    assert RNNA(slack=1.6, tie_tolerance=0).next_move(b, hub, None) == 2  # within 16 m: 1
    assert b.open_nodes_near(hub, 1.0, 2.0) == {3: 10.0, 2: 12.0}
    with pytest.raises(ExploreError, match="tolerance"):
        b.open_nodes_near(hub, 1.0, -1.0)


def spokes_belief(lengths: tuple[float, ...]) -> tuple[MapBelief, int]:
    """A closed hub (id 0) whose slot ``i`` leads through ``lengths[i]`` metres to the open
    node ``i + 1`` (ids = age: node 1 is the oldest)."""
    b = MapBelief()
    hub = quad(b, len(lengths))
    for slot, length in enumerate(lengths):
        b.link(hub, slot, quad(b, 2), 0, length)
    return b, hub


def test_tie_within_tolerance_goes_to_the_oldest_open_node():
    # Node 1 (oldest) at 10 m, node 2 at 9 m: the median edge is 9.5 m, the tolerance
    # 0.25 * 9.5 = 2.375 m > 1 m, so the two tie and the older one wins; the literal rule
    # takes the closer.
    b, hub = spokes_belief((10.0, 9.0))
    assert b.median_edge_length() == pytest.approx(9.5)
    assert RNNA().next_move(b, hub, None) == 0
    assert RNNAPaper().next_move(b, hub, None) == 1


def test_outside_the_tolerance_the_closer_open_node_wins():
    # Node 1 at 10 m, node 2 at 6 m: median 8 m, tolerance 2 m < 4 m: the closer (2) wins.
    b, hub = spokes_belief((10.0, 6.0))
    assert RNNA().next_move(b, hub, None) == 1
    assert RNNAPaper().next_move(b, hub, None) == 1
    # Just inside: 10 m against 7.9 m, median 8.95 m, tolerance 2.2375 m > 2.1 m.
    b, hub = spokes_belief((10.0, 7.9))
    assert RNNA().next_move(b, hub, None) == 0


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_random_link_unlink_merge_keep_invariants(data):
    b = MapBelief()
    for _ in range(data.draw(st.integers(2, 6))):
        b.add_node(np.sort(data.draw(st.lists(st.floats(-3, 3), min_size=1, max_size=4))), "meet")
    for _ in range(data.draw(st.integers(0, 25))):
        free = [(n, s) for n in b.node_ids for s in b.unexplored_slots(n)]
        linked = [(n, s) for n in b.node_ids for s in range(b.degree(n)) if b.is_explored(n, s)]
        op = data.draw(st.sampled_from(["link", "unlink", "merge"]))
        if op == "link" and len(free) >= 2:
            (a, sa), (c, sc) = data.draw(st.permutations(free))[:2]
            b.link(a, sa, c, sc, data.draw(st.floats(0.1, 100)))
            assert b.neighbour(a, sa) == (c, sc)
        elif op == "unlink" and linked:
            a, sa = data.draw(st.sampled_from(linked))
            far = b.neighbour(a, sa)
            b.unlink(a, sa)
            assert b.neighbour(*far) is None
        elif op == "merge" and len(b) >= 2:
            keep, drop = data.draw(st.permutations(b.node_ids))[:2]
            dslots = [s for s in range(b.degree(drop)) if b.is_explored(drop, s)]
            kfree = b.unexplored_slots(keep)
            # Links to keep itself need the keep end freed by the merge: skip those cases.
            far = [b.neighbour(drop, s) for s in dslots]
            if len(kfree) >= len(dslots) and all(f[0] != keep for f in far):
                slot_map = dict(zip(dslots, kfree, strict=False))
                n_edges = len(b.edges())
                b.merge(keep, drop, slot_map)
                assert drop not in b
                assert len(b.edges()) == n_edges  # no edge lost or made up
        check_invariants(b)


# --- strategies on hand-made GVGs ----------------------------------------------------------


def test_registry_and_unknown_names():
    assert isinstance(make_strategy("rnna"), RNNA)
    assert isinstance(make_strategy("dfs"), DFS)
    assert sorted(STRATEGIES) == ["dfs", "dfs_nearest", "rnna", "rnna_compact", "rnna_paper"]
    assert make_strategy("rnna_compact").slack == 1.5
    assert (make_strategy("rnna").slack, make_strategy("rnna").tie_tolerance) == (1.0, 0.25)
    assert make_strategy("rnna_paper").tie_tolerance == 0.0
    with pytest.raises(ExploreError, match="slack"):
        RNNA(slack=0.5)
    with pytest.raises(ExploreError, match="tie_tolerance"):
        RNNA(tie_tolerance=-0.1)
    with pytest.raises(ExploreError, match="unknown strategy 'bfs'"):
        make_strategy("bfs")
    with pytest.raises(ExploreError, match="backtrack"):
        DFS(backtrack="random")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "builder", [lambda: lattice_gvg(3, 3, 10.0), ring_with_spur_gvg, loops_gvg]
)
@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_strategies_map_hand_made_worlds(builder, name):
    gvg = builder()
    r = explore_oracle(gvg, name)
    assert r.map_equal
    assert r.mapped_nodes == len(gvg)
    assert r.belief.n_open() == 0
    assert nx.is_isomorphic(r.belief.to_networkx(), gvg.graph)
    counts = edge_counts(gvg, r.traversals)
    assert set(counts) == {(e.u, e.v, e.key) for e in gvg.edges}  # every edge driven
    assert sum(r.through_unexplored) == len(gvg.edges)  # each explored exactly once
    assert len(r.open_after_new) == len(gvg) - 1
    # Only a new node can raise the count, and it is recorded right after its link.
    assert r.max_open == max([1, *r.open_after_new])
    if name.startswith("rnna"):
        assert min(counts.values()) >= 2


def test_rnna_comes_back_after_every_exploring_move():
    gvg = loops_gvg()
    r = explore_oracle(gvg, "rnna")
    for i, explored in enumerate(r.through_unexplored):
        if explored:
            (n, s), (n2, s2) = r.traversals[i], r.traversals[i + 1]
            _, arrival = gvg.follow(n, s)
            assert (n2, s2) == (arrival.node, arrival.index)  # straight back along it
            assert not r.through_unexplored[i + 1]


def test_analytic_travel_on_a_path():
    # 0 -3 m- 1 -5 m- 2. RNNA: 0->1->0 (6), 0->1 (3), 1->2->1 (10) = 19 = 3a + 2b.
    # DFS: 0->1->2 = 8, and it stops there: nothing is open.
    gvg = path_gvg([3.0, 5.0])
    rnna, dfs = explore_oracle(gvg, "rnna"), explore_oracle(gvg, "dfs")
    assert rnna.travel_length_m == pytest.approx(19.0, abs=1e-9)
    assert dfs.travel_length_m == pytest.approx(8.0, abs=1e-9)
    # Node 1's slot 0 points at 0 (angle -pi), slot 1 at 2 (angle 0).
    assert rnna.traversals == ((0, 0), (1, 0), (0, 0), (1, 1), (2, 0))
    assert dfs.traversals == ((0, 0), (1, 1))


def test_analytic_travel_on_a_triangle():
    # Unit triangle. RNNA: both edges of 0 out and back (4), to the nearer open node (1),
    # its last edge out and back (2) = 7. DFS: around the ring once = 3.
    gvg = triangle_gvg()
    assert explore_oracle(gvg, "rnna").travel_length_m == pytest.approx(7.0, abs=1e-9)
    assert explore_oracle(gvg, "dfs").travel_length_m == pytest.approx(3.0, abs=1e-9)


def test_dfs_backtracks_along_its_route():
    # A star: centre 0 with three 10 m arms. 0's slots counter-clockwise from -pi lead to
    # 3, 1, 2. DFS from the tip 1: 1->0->3 (lowest free slot), back 3->0, then 0->2.
    g = nx.MultiGraph([(0, 1), (0, 2), (0, 3)])
    pos = {0: (0.0, 0.0), 1: (10.0, 0.0), 2: (0.0, 10.0), 3: (-10.0, 0.0)}
    gvg = gvg_from_graph(g, pos, clearance=0.1)
    r = explore_oracle(gvg, "dfs", start_node=1)
    nodes = [n for n, _ in r.traversals]
    assert nodes == [1, 0, 3, 0]
    assert r.travel_length_m == pytest.approx(40.0, abs=1e-9)
    assert r.open_after_new == (1, 1, 0)


def test_strategy_requires_the_edge_to_be_linked():
    b = MapBelief()
    a = quad(b, 2)
    rnna = RNNA()
    slot = rnna.next_move(b, a, None)
    assert slot == 0
    c = quad(b, 2)  # arrived at c, but the caller forgot to link the edge
    with pytest.raises(ExploreError, match="not linked"):
        rnna.next_move(b, c, 1)
    with pytest.raises(ExploreError, match="unknown map node"):
        RNNA().next_move(b, 42, None)


def test_rnna_replans_when_the_belief_changes():
    # A path end-0-1-2-3 of 1 m edges, all explored except 3's far slot; the robot at 0
    # heads for 3. After the first move the edge end-0 is undone: 0 is now open and nearer.
    b = MapBelief()
    n = [b.add_node([0.0, math.pi], "meet") for _ in range(4)]
    end = b.add_node([0.0], "boundary")
    b.link(end, 0, n[0], 1, 1.0)
    for k in range(3):
        b.link(n[k], 0, n[k + 1], 1, 1.0)
    rnna = RNNA()
    assert rnna.next_move(b, n[0], None) == 0  # towards 3
    assert rnna.next_move(b, n[1], 1) == 0  # unchanged belief: on along the plan
    assert rnna.next_move(b, n[2], 1) == 0
    rnna.reset()
    assert rnna.next_move(b, n[0], None) == 0  # towards 3 again
    b.unlink(end, 0)
    assert rnna.next_move(b, n[1], 1) == 1  # back to 0 (1 m) rather than on to 3 (2 m)


# --- property test: random connected multigraphs -----------------------------------------


@st.composite
def connected_multigraphs(draw):
    n = draw(st.integers(2, 7))
    g = nx.MultiGraph()
    g.add_nodes_from(range(n))
    for v in range(1, n):  # a random spanning tree keeps it connected
        g.add_edge(draw(st.integers(0, v - 1)), v)
    extra = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=8))
    g.add_edges_from(extra)  # parallel edges and self-loops included
    cells = draw(st.permutations(range(36)))[:n]
    pos = {i: (10.0 * (c % 6), 10.0 * (c // 6)) for i, c in enumerate(cells)}
    start = draw(st.integers(0, n - 1))
    return g, pos, start


@settings(max_examples=80, deadline=None)
@given(connected_multigraphs())
def test_random_multigraphs_are_fully_mapped(case):
    g, pos, start = case
    gvg = gvg_from_graph(g, pos, clearance=0.2)
    for name in sorted(STRATEGIES):
        strategy = make_strategy(name)
        r = explore_oracle(gvg, strategy, start_node=start)
        assert r.map_equal, name
        assert r.belief.n_open() == 0
        assert r.mapped_nodes == len(gvg)
        for node, slot in r.traversals:  # every move is a legal slot of the node
            assert 0 <= slot < gvg.node(node).degree
        assert sum(r.through_unexplored) == g.number_of_edges()
        counts = edge_counts(gvg, r.traversals)
        if name.startswith("rnna"):
            assert min(counts.values()) >= 2
        if name == "dfs":
            assert strategy.fallbacks == 0  # the stack always matched the belief


# --- the paper's comparison ----------------------------------------------------------------


def test_lattice_240_rnna_keeps_fewer_open_nodes_than_dfs():
    # The synthetic stand-in for the default HSE: a 15 x 16 street lattice, 240 nodes,
    # 250 m blocks. Measured: RNNA 16 open nodes at most, 284.0 km; DFS 31, 164.5 km. With
    # exact lengths the paper's rule ties exactly too and does the same.
    gvg = lattice_gvg(15, 16)
    rnna, dfs = explore_oracle(gvg, "rnna"), explore_oracle(gvg, "dfs")
    paper = explore_oracle(gvg, "rnna_paper")
    assert rnna.map_equal and dfs.map_equal and paper.map_equal
    assert rnna.max_open == paper.max_open == 16
    assert paper.travel_km == pytest.approx(rnna.travel_km, abs=1e-6)
    assert dfs.max_open == 31
    assert rnna.travel_km == pytest.approx(284.0, abs=1e-6)
    assert dfs.travel_km == pytest.approx(164.5, abs=1e-6)
    total_km = sum(e.length for e in gvg.edges) / 1000
    assert total_km == pytest.approx(112.25, abs=1e-9)
    assert rnna.travel_km >= 2 * total_km  # every edge at least out and back


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_noisy_lattice_rnna_keeps_the_frontier_at_the_lattice_width(seed):
    # An 8 x 9 lattice of 100 m blocks whose belief lengths carry 2 % odometric noise: no two
    # path lengths tie exactly. Measured: the tolerant rule keeps 9 open nodes (the width)
    # on every seed, as with exact lengths; the literal rule 17, 21, 24, 18.
    gvg = lattice_gvg(8, 9, 100.0)
    rnna = explore_oracle(gvg, "rnna", length_noise=0.02, seed=seed)
    paper = explore_oracle(gvg, "rnna_paper", length_noise=0.02, seed=seed)
    assert rnna.map_equal and paper.map_equal
    assert rnna.max_open == 9
    assert paper.max_open == (17, 21, 24, 18)[seed]
    # The same route as with exact lengths on every seed, and the travel is the true length.
    exact = explore_oracle(gvg, "rnna")
    assert exact.max_open == 9
    assert rnna.traversals == exact.traversals
    assert rnna.travel_km == exact.travel_km == pytest.approx(32.4, abs=1e-6)


@st.composite
def beliefs_with_a_closed_node(draw):
    """A connected belief (spanning tree plus extra edges, lengths 1-100 m) whose node 0 is
    closed and where some other node is open."""
    n = draw(st.integers(2, 10))
    pairs = [(draw(st.integers(0, v - 1)), v) for v in range(1, n)]
    pairs += draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(1, n - 1)), max_size=8))
    lengths = draw(st.lists(st.floats(1.0, 100.0), min_size=len(pairs), max_size=len(pairs)))
    spare = [0, *draw(st.lists(st.integers(0, 2), min_size=n - 1, max_size=n - 1))]
    if not any(spare):
        spare[-1] = 1
    degree = [spare[v] for v in range(n)]
    for a, c in pairs:
        degree[a] += 1
        degree[c] += 1
    b = MapBelief()
    for v in range(n):
        quad(b, degree[v])
    used = [0] * n
    for (a, c), length in zip(pairs, lengths, strict=True):
        sa = used[a]
        used[a] += 1
        sc = used[c]
        used[c] += 1
        b.link(a, sa, c, sc, length)
    return b


@settings(max_examples=100, deadline=None)
@given(beliefs_with_a_closed_node())
def test_rnna_target_is_within_the_tolerance_of_the_closest(b):
    # RNNA's target is the far end of the path it plans from the closed node 0 (the robot
    # would stop at an open node on the way, so the plan itself is read).
    assert not b.is_open(0) and b.n_open() > 0
    dist = {m: b.shortest_path_length(0, m) for m in b.open_nodes()}
    tol = 0.25 * b.median_edge_length()
    rnna = RNNA()
    first = rnna.next_move(b, 0, None)
    at = 0
    for node, slot in [(0, first), *rnna._planner.plan]:
        assert node == at
        at = b.neighbour(at, slot)[0]
    closest = min(dist.values())
    assert dist[at] <= closest + tol + 1e-9
    assert at == min(m for m, d in dist.items() if d <= closest + tol + 1e-9)  # the oldest
    paper = RNNAPaper()
    assert b.neighbour(0, paper.next_move(b, 0, None)) is not None


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_hse_oracle(seed):
    # The default world (3.7 km, ~240 nodes) through the real GVG extractor. The paper's
    # literal rule maps it but keeps about as many open nodes as DFS, and more once the
    # lengths are noisy; the tolerant rule ("rnna") keeps fewer than both, the same with
    # or without 2 % length noise. Measured (seeds 0, 1, 2): rnna 27, 21, 21; rnna_paper
    # 42, 43, 31 (53, 50, 56 with noise); dfs 39, 31, 35.
    from hsslam.gvg import extract_gvg
    from hsslam.world.hse import hse

    gvg = extract_gvg(hse(seed=seed))
    assert gvg.is_connected()
    names = ("rnna", "rnna_paper", "rnna_compact", "dfs")
    runs = {name: explore_oracle(gvg, name) for name in names}
    for r in runs.values():
        assert r.map_equal
        assert r.mapped_nodes == len(gvg)
    total_km = sum(e.length for e in gvg.edges) / 1000
    for name in ("rnna", "rnna_paper", "rnna_compact"):
        assert runs[name].travel_km >= 2 * total_km - 1e-9  # out and back on every edge
    assert runs["dfs"].travel_km < runs["rnna"].travel_km
    assert runs["rnna"].max_open == (27, 21, 21)[seed]
    assert runs["rnna_paper"].max_open == (42, 43, 31)[seed]
    assert runs["rnna"].max_open < min(runs["dfs"].max_open, runs["rnna_paper"].max_open)
    assert runs["rnna_compact"].max_open < runs["dfs"].max_open
    noisy = explore_oracle(gvg, "rnna", length_noise=0.02, seed=0)
    assert noisy.max_open == runs["rnna"].max_open
    assert noisy.travel_km == pytest.approx(runs["rnna"].travel_km, abs=0.01)
    noisy_paper = explore_oracle(gvg, "rnna_paper", length_noise=0.02, seed=0)
    assert noisy_paper.max_open == (53, 50, 56)[seed]
