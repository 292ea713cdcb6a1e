"""Run metrics: association verdicts, map equality, SE(2)-aligned error."""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsslam.eval.metrics import (
    Arrival,
    PlaceTruth,
    classify_associations,
    driven_edges,
    evaluate_run,
    first_error,
    map_equals_gvg,
    map_equals_observed,
    map_node_ate,
    node_ate,
    place_xy,
    se2_alignment_rmse,
)
from hsslam.gvg.graph import GVG
from hsslam.robot.records import Phantom


def triangle_gvg() -> GVG:
    """Three meet nodes joined in a triangle, plus a parallel edge 0-1 (degree 3 everywhere
    would need more; degree is irrelevant for these metrics)."""
    g = nx.MultiGraph()
    pts = {0: (0.0, 0.0), 1: (10.0, 0.0), 2: (0.0, 10.0)}
    for n, xy in pts.items():
        g.add_node(n, xy=np.array(xy), type="meet", clearance=1.0)
    for u, v in ((0, 1), (1, 2), (2, 0), (0, 1)):
        a, b = np.array(pts[u]), np.array(pts[v])
        mid = (a + b) / 2 + (np.array([0.0, -2.0]) if g.number_of_edges(u, v) else 0.0)
        g.add_edge(u, v, polyline=np.array([a, mid, b]), clearance=np.ones(3), start=u)
    return GVG(g)


def A(step, unexplored, outcome, node):
    return Arrival(step, unexplored, outcome, node)


def test_verdicts():
    arrivals = [
        A(0, True, "new", 1),  # true 1: new, correct
        A(1, False, "known", 0),  # back at 0
        A(2, True, "new", 2),  # true 2: correct
        A(3, True, "match", 1),  # true 1: correct match
        A(4, True, "new", 3),  # true 0 already mapped: missed match
        A(5, True, "match", 2),  # true 1: false match (map node 2 is true 2)
        A(6, True, "ambiguous", 2),
    ]
    truths = [1, 0, 2, 1, 0, 1, 2]
    counts, verdicts, corr = classify_associations(arrivals, truths, start_true_node=0)
    assert verdicts == [
        "correct",
        "known",
        "correct",
        "correct",
        "missed_match",
        "false_match",
        "ambiguous",
    ]
    assert (counts.correct, counts.false_match, counts.missed_match, counts.ambiguous) == (
        3,
        1,
        1,
        1,
    )
    assert corr == {0: 0, 1: 1, 2: 2, 3: 0}


def test_map_equality():
    gvg = triangle_gvg()
    corr = {0: 0, 1: 1, 2: 2}
    edges = [(0, 1), (1, 2), (0, 2), (1, 0)]
    assert map_equals_gvg(edges, corr, gvg, all_closed=True)
    assert not map_equals_gvg(edges, corr, gvg, all_closed=False)
    assert not map_equals_gvg(edges[:3], corr, gvg, all_closed=True)  # parallel edge lost
    assert not map_equals_gvg(edges, {0: 0, 1: 1, 2: 2, 3: 0}, gvg, all_closed=True)


@given(
    theta=st.floats(-np.pi, np.pi),
    tx=st.floats(-1e3, 1e3),
    ty=st.floats(-1e3, 1e3),
    seed=st.integers(0, 2**32 - 1),
)
def test_rigid_alignment_is_exact_for_rigid_motion(theta, tx, ty, seed):
    pts = np.random.default_rng(seed).uniform(-100, 100, (12, 2))
    c, s = np.cos(theta), np.sin(theta)
    moved = pts @ np.array([[c, -s], [s, c]]).T + [tx, ty]
    assert se2_alignment_rmse(moved, pts) < 1e-6


def test_alignment_rmse_of_known_noise():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    # Opposite offsets along a symmetric pattern that no rigid motion can remove: 1 m each.
    noisy = pts + np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    assert se2_alignment_rmse(noisy, pts) == pytest.approx(1.0, abs=0.05)


def test_evaluate_run_perfect():
    gvg = triangle_gvg()
    arrivals = [
        A(0, True, "new", 1),
        A(1, True, "new", 2),
        A(2, True, "match", 0),
        A(3, True, "match", 1),
    ]
    truths = [1, 2, 0, 1]
    est = {m: gvg.node(m).xy + 5.0 for m in range(3)}
    m = evaluate_run(arrivals, truths, 0, [(0, 1), (1, 2), (2, 0), (0, 1)], True, est, gvg)
    assert m.success_rate == 1.0 and m.map_correct
    assert m.node_ate_m == pytest.approx(0.0, abs=1e-9)
    assert m.first_error is None and m.clean_fraction == 1.0


def test_first_error_skips_known_moves_and_counts_associations():
    assert first_error(["correct", "known", "correct", "missed_match", "correct"]) == 2
    assert first_error(["known", "false_match"]) == 0
    assert first_error(["correct", "known"]) is None
    assert first_error([]) is None


def test_clean_fraction_of_a_broken_run():
    gvg = triangle_gvg()  # 4 edges
    arrivals = [
        A(0, True, "new", 1),  # correct
        A(1, False, "known", 0),
        A(2, True, "new", 2),  # correct
        A(3, True, "new", 3),  # true 1 already mapped: missed match (the first error)
        A(4, True, "match", 1),  # correct again, but after the break
    ]
    truths = [1, 0, 2, 1, 1]
    est = {m: np.zeros(3) for m in range(4)}
    m = evaluate_run(arrivals, truths, 0, [(0, 1), (1, 2)], False, est, gvg)
    assert m.first_error == 2
    assert m.clean_fraction == pytest.approx(2 / 4)
    assert m.success_rate == pytest.approx(3 / 4)


def test_node_ate_is_over_poses_at_nodes_and_map_node_ate_over_nodes():
    gvg = triangle_gvg()
    # Visits 0 -> 1 -> 0 -> 1 -> 2: nodes 0 and 1 twice, node 2 once; node 2's estimate is
    # 3 m off along x, the others exact.
    arrivals = [
        A(0, True, "new", 1),
        A(1, False, "known", 0),
        A(2, False, "known", 1),
        A(3, True, "new", 2),
    ]
    truths = [1, 0, 1, 2]
    est = {m: np.array([*gvg.node(m).xy, 0.0]) for m in range(3)}
    est[2] = est[2] + np.array([3.0, 0.0, 0.0])
    m = evaluate_run(arrivals, truths, 0, [(0, 1), (1, 2)], False, est, gvg)
    xy = {n: gvg.node(n).xy for n in range(3)}
    visits = [0, 1, 0, 1, 2]
    by_pose = se2_alignment_rmse(
        np.array([est[n][:2] for n in visits]), np.array([xy[n] for n in visits])
    )
    by_node = se2_alignment_rmse(
        np.array([est[n][:2] for n in range(3)]), np.array([xy[n] for n in range(3)])
    )
    assert m.node_ate_m == pytest.approx(by_pose, rel=1e-12)
    assert m.map_node_ate_m == pytest.approx(by_node, rel=1e-12)
    # Revisits of the exact nodes weigh the one bad node down.
    assert 0.1 < m.node_ate_m < m.map_node_ate_m


def test_node_ate_counts_a_false_match_where_the_robot_truly_was():
    gvg = triangle_gvg()
    arrivals = [A(0, True, "new", 1), A(1, True, "match", 0)]  # truly at node 2, not 0
    truths = [1, 2]
    est = {m: np.array([*gvg.node(m).xy, 0.0]) for m in range(2)}
    m = evaluate_run(arrivals, truths, 0, [(0, 1), (1, 0)], False, est, gvg)
    assert m.map_node_ate_m == pytest.approx(0.0, abs=1e-9)  # the map nodes sit right
    want = se2_alignment_rmse(
        np.array([est[0][:2], est[1][:2], est[0][:2]]),
        np.array([gvg.node(0).xy, gvg.node(1).xy, gvg.node(2).xy]),
    )
    assert m.node_ate_m == pytest.approx(want, rel=1e-12) and m.node_ate_m > 1.0


# --- the rules under perception faults (see the module docstring) -------------------------------


def t_gvg() -> GVG:
    """A T: meet node 1 at the origin, dead ends 0 (west), 2 (east) and 3 (north)."""
    g = nx.MultiGraph()
    pts = {0: (-10.0, 0.0), 1: (0.0, 0.0), 2: (10.0, 0.0), 3: (0.0, 10.0)}
    for n, xy in pts.items():
        g.add_node(n, xy=np.array(xy), type="meet" if n == 1 else "boundary", clearance=1.0)
    for u in (0, 2, 3):
        a, b = np.array(pts[1]), np.array(pts[u])
        g.add_edge(1, u, polyline=np.array([a, (a + b) / 2, b]), clearance=np.ones(3), start=1)
    return GVG(g)


def pass_phantom(place: int, edge: tuple[int, int, int], xy=(5.0, 0.0)) -> Phantom:
    return Phantom(place, "pass", xy, edge, 5.0)


def test_a_missed_nodes_edge_stands_for_the_path_through_it():
    """The robot left west end 0, drove through meet node 1 undetected and stopped at 2: map
    edge (0, 1) stands for 0-1-2. The map is right once node 1 is mapped with its north
    branch, and wrong when the path is doubled by edges to node 1 or node 1 is never mapped."""
    gvg = t_gvg()
    corr = {0: 0, 1: 2, 2: 1, 3: 3}  # map node -> place
    edges = [(0, 1), (2, 3)]
    through = [(1,), ()]
    assert map_equals_gvg(edges, corr, gvg, True, edge_passed=through)
    assert not map_equals_gvg(edges, corr, gvg, True)  # without the path: 0-2 is no GVG edge
    doubled = [*edges, (2, 0), (2, 1)]
    assert not map_equals_gvg(doubled, corr, gvg, True, edge_passed=[*through, (), ()])
    lacking = {0: 0, 1: 2, 3: 3}
    assert not map_equals_gvg([(0, 1), (1, 3)], lacking, gvg, True, edge_passed=[(1,), (1,)])
    # The reversed edge reads its path backwards.
    assert map_equals_gvg([(1, 0), (3, 2)], corr, gvg, True, edge_passed=[(1,), ()])


def test_evaluate_run_finds_each_edges_path_from_the_arrivals():
    gvg = t_gvg()
    arrivals = [
        A(0, True, "new", 1),  # 0 -> (through 1) -> 2
        A(1, False, "known", 0),  # back along it, but the robot stops at 1 this time
        A(2, True, "new", 2),  # from "0" (truly 1) explores: reaches 3
    ]
    truths = [2, 1, 3]
    places = PlaceTruth(passed=((1,), (), ()))
    est = {m: np.zeros(3) for m in range(3)}
    m = evaluate_run(arrivals, truths, 0, [(0, 1), (0, 2)], True, est, gvg, places)
    assert m.outcomes == ["correct", "known", "correct"]
    assert m.known_wrong == 1  # the known move ended at 1, not at map node 0's place 0
    assert not m.map_correct  # node 1 is not mapped; map edge (0, 2) claims 0-3


def test_a_node_never_stopped_at_makes_the_map_wrong_but_right_where_observed():
    """The robot left west end 0 through meet node 1 undetected to east end 2, and back the
    same way: node 1 (and the north dead end 3 behind it) it never saw. No SLAM can map them,
    so the strict rule says wrong; where observed (stops 0 and 2, edges 0-1 and 1-2 driven)
    the one map edge standing for 0-1-2 is right."""
    gvg = t_gvg()
    arrivals = [A(0, True, "new", 1), A(1, False, "known", 0)]
    places = PlaceTruth(passed=((1,), (1,)))
    est = {m: np.zeros(3) for m in range(2)}
    m = evaluate_run(arrivals, [2, 0], 0, [(0, 1)], True, est, gvg, places)
    assert m.outcomes == ["correct", "known"]
    assert not m.map_correct and m.map_correct_observed and m.unobserved_nodes == 2
    paths = [(0, 1, 2), (2, 1, 0)]
    assert driven_edges(paths) == {(0, 1), (1, 2)}
    # A second map node for place 2, or a map that is not closed: wrong here too.
    assert not map_equals_observed([(0, 1), (1, 2)], {0: 0, 1: 2, 2: 2}, gvg, True, paths)
    assert not map_equals_observed([(0, 1)], {0: 0, 1: 2}, gvg, False, paths)
    # Had the robot stopped at 1 once, 1 must be mapped.
    stopped = [(0, 1, 2), (2, 1)]
    assert not map_equals_observed([(0, 1)], {0: 0, 1: 2}, gvg, True, stopped)
    # Without the path through 1, map edge 0-2 is no GVG edge.
    assert not map_equals_observed([(0, 1)], {0: 0, 1: 2}, gvg, True, paths, edge_passed=[()])


def _perfect_map(walk: list[int], gvg: GVG) -> tuple[dict[int, int], list, bool]:
    """The map a SLAM that never errs makes of a true walk without faults: a map node per
    place at its first visit, a map edge per GVG edge at its first drive, closed when every
    edge of every mapped place was driven."""
    corr, ids, edges, seen = {}, {}, [], set()
    for p in walk:
        if p not in ids:
            ids[p] = len(ids)
            corr[ids[p]] = p
    for p, q in itertools.pairwise(walk):
        pair = (min(p, q), max(p, q))
        if pair not in seen:
            seen.add(pair)
            edges.append((ids[p], ids[q]))
    incident = {(min(e.u, e.v), max(e.u, e.v)) for e in gvg.edges if e.u in ids or e.v in ids}
    return corr, edges, incident <= seen


@given(st.integers(0, 3), st.lists(st.integers(0, 2), max_size=12))
def test_without_missed_nodes_the_strict_and_the_observed_rule_agree(start, turns):
    """On true walks of the T (each step to one of the current place's neighbours), the map a
    faultless SLAM makes is right by the strict rule exactly when it is right where
    observed: a closed map has driven every edge of its places, so it reached them all."""
    gvg = t_gvg()
    neighbours = {0: [1], 2: [1], 3: [1], 1: [0, 2, 3]}
    walk = [start]
    for k in turns:
        options = neighbours[walk[-1]]
        walk.append(options[k % len(options)])
    corr, edges, closed = _perfect_map(walk, gvg)
    paths = [tuple(walk[i : i + 2]) for i in range(len(walk) - 1)] or [(start,)]
    strict = map_equals_gvg(edges, corr, gvg, closed)
    assert strict == map_equals_observed(edges, corr, gvg, closed, paths)
    assert strict == (len(set(walk)) == 4 and closed)


def test_a_spurious_node_is_right_as_a_node_of_its_own():
    """Phantom -1 on edge (1, 2): mapped as its own node between 1 and 2 the map is right
    (contracted, its two edges are the GVG's one); merged with a real node it is a false
    match; mapped twice, a missed match."""
    gvg = t_gvg()
    ph = {-1: pass_phantom(-1, (1, 2, 0))}
    arrivals = [A(0, True, "new", 1), A(1, True, "new", 2), A(2, True, "new", 3)]
    truths = [1, -1, 2]
    _, verdicts, corr = classify_associations(arrivals, truths, 0)
    assert verdicts == ["correct", "correct", "correct"] and corr[2] == -1
    corr = {0: 0, 1: 1, 2: -1, 3: 2, 4: 3}
    edges = [(0, 1), (1, 2), (2, 3), (1, 4)]
    assert map_equals_gvg(edges, corr, gvg, True, phantoms=ph)
    assert not map_equals_gvg(edges, corr, gvg, True)  # a phantom unknown to the truth
    assert not map_equals_gvg([*edges, (2, 4)], corr, gvg, True, phantoms=ph)  # 3 branches
    # A SLAM that removed the phantom's node and joined its edges is right too.
    assert map_equals_gvg([(0, 1), (1, 3), (1, 4)], corr, gvg, True, phantoms=ph)
    merged = [A(0, True, "new", 1), A(1, True, "match", 0)]  # phantom taken for node 0
    assert classify_associations(merged, [1, -1], 0)[1] == ["correct", "false_match"]
    twice = [A(0, True, "new", 1), A(1, True, "new", 2), A(2, True, "new", 3)]
    assert classify_associations(twice, [-1, 1, -1], 0)[1] == ["correct", "correct", "missed_match"]


def test_a_false_branchs_dead_end_is_dropped_with_its_edge():
    gvg = t_gvg()
    ph = {-1: pass_phantom(-1, (1, 2, 0)), -2: Phantom(-2, "dead_end", (0.0, -0.5), (-1,), 0.5)}
    corr = {0: 0, 1: 1, 2: -1, 3: 2, 4: 3, 5: -2}
    edges = [(0, 1), (1, 2), (2, 3), (1, 4), (2, 5)]  # the dead end hangs off the phantom
    assert map_equals_gvg(edges, corr, gvg, True, phantoms=ph)
    assert not map_equals_gvg([*edges, (5, 4)], corr, gvg, True, phantoms=ph)
    # Two map nodes for one phantom: wrong whatever the edges.
    assert not map_equals_gvg(edges, {**corr, 6: -2}, gvg, True, phantoms=ph)


def test_poses_at_phantoms_are_compared_with_their_positions():
    gvg = t_gvg()
    ph = {-1: pass_phantom(-1, (1, 2, 0), xy=(5.0, 0.0))}
    est = {
        0: np.array([-10.0, 0.0, 0.0]),
        1: np.array([0.0, 0.0, 0.0]),
        2: np.array([5.0, 0.0, 0.0]),
    }
    assert np.array_equal(place_xy(-1, gvg, ph), [5.0, 0.0])
    assert node_ate([0, 1, 2], [0, 1, -1], est, gvg, ph) == pytest.approx(0.0, abs=1e-9)
    assert map_node_ate(est, {0: 0, 1: 1, 2: -1}, gvg, ph) == pytest.approx(0.0, abs=1e-9)
