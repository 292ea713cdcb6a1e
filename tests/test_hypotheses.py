"""Map hypotheses as values: forks are independent, planarity (genus) of maps, and the
multi-hypothesis tracker's pruning rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.backend import PoseGraph, PoseGraphConfig
from hsslam.explore import MapBelief, make_strategy
from hsslam.records import Arrival
from hsslam.slam import MapHypothesis, Visit, genus
from hsslam.slam.separation import Separation, disagreements


def bouquet(pairs: list[tuple[int, int]], degree: int) -> MapBelief:
    """One node whose slots are joined in ``pairs`` (self-loops)."""
    b = MapBelief()
    n = b.add_node([-math.pi + 2 * math.pi * k / degree for k in range(degree)], "meet")
    for s, t in pairs:
        b.link(n, s, n, t, 1.0)
    return b


def test_nested_self_loops_are_planar_and_interleaved_ones_are_a_torus():
    assert genus(bouquet([(0, 1), (2, 3)], 4)) == 0
    assert genus(bouquet([(0, 3), (1, 2)], 4)) == 0
    assert genus(bouquet([(0, 2), (1, 3)], 4)) == 1
    # Three interleaved loops on six slots: genus 1 (V=1, E=3, F=2).
    assert genus(bouquet([(0, 3), (1, 4), (2, 5)], 6)) == 1


def lattice_belief(nx_: int, ny: int, swap: tuple[int, int] | None = None) -> MapBelief:
    """A street lattice with the slots of each node in geometric counter-clockwise order
    (E, N, W, S as present); ``swap`` exchanges which neighbours two slots of one node lead
    to, as a wrong alignment would."""
    b = MapBelief()
    ids = {}
    dirs = {(1, 0): 0.0, (0, 1): math.pi / 2, (-1, 0): -math.pi, (0, -1): -math.pi / 2}
    slots = {}
    for x in range(nx_):
        for y in range(ny):
            nbrs = [d for d in dirs if 0 <= x + d[0] < nx_ and 0 <= y + d[1] < ny]
            nbrs.sort(key=lambda d: dirs[d])
            ids[x, y] = b.add_node([dirs[d] for d in nbrs], "meet")
            slots[x, y] = {d: k for k, d in enumerate(nbrs)}
    if swap is not None:
        node = (1, 1)
        ds = sorted(slots[node], key=lambda d: slots[node][d])
        a, c = ds[swap[0]], ds[swap[1]]
        slots[node][a], slots[node][c] = slots[node][c], slots[node][a]
    for (x, y), table in slots.items():
        for d, s in table.items():
            other = (x + d[0], y + d[1])
            back = (-d[0], -d[1])
            if (x, y) < other:
                b.link(ids[x, y], s, ids[other], slots[other][back], 1.0)
    return b


@settings(max_examples=20, deadline=None)
@given(st.integers(2, 6), st.integers(2, 6))
def test_a_lattice_in_its_geometric_edge_order_has_genus_zero(nx_, ny):
    assert genus(lattice_belief(nx_, ny)) == 0


def test_a_wrong_slot_order_at_one_crossing_breaks_planarity():
    # Swapping two opposite edges of a + crossing (E <-> W) keeps the cyclic order's
    # reflection, which is not a rotation: the embedding is no longer planar.
    assert genus(lattice_belief(3, 3)) == 0
    assert genus(lattice_belief(3, 3, swap=(0, 1))) >= 1


def test_a_forked_pose_graph_is_independent():
    g = PoseGraph()
    g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-6)
    cov = np.diag([0.1, 0.1, 0.01])
    for k in range(1, 20):
        g.add_node(k, k - 1, (1.0, 0.0, 0.1), cov)
    f = g.fork()
    assert np.allclose(f.estimates(), g.estimates(), atol=1e-12)
    f.add_between(0, 19, (0.0, 0.0, 0.0), cov)
    f.update(3)
    # The fork closed a loop: its last node moved and shrank; the original did not.
    assert np.hypot(*f.estimates()[19, :2]) < 5.0
    assert np.hypot(*g.estimates()[19, :2]) > 10.0
    assert f.marginal(19)[0, 0] < 0.5 * g.marginal(19)[0, 0]
    assert g.num_factors == 20 and f.num_factors == 21


def test_a_copied_belief_is_independent():
    b = lattice_belief(2, 2)
    c = b.copy()
    extra = c.add_node([0.0], "boundary")
    assert extra not in b and len(c) == len(b) + 1
    e = b.edges()[0]
    c.unlink(e.a, e.slot_a)
    assert b.neighbour(e.a, e.slot_a) == (e.b, e.slot_b)
    assert c.neighbour(e.a, e.slot_a) is None
    assert b.n_open() == 0 and c.n_open() == 3


def _hypothesis(belief: MapBelief, visits: list[tuple[int, tuple[int, ...]]]) -> MapHypothesis:
    h = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    h.belief = belief
    h.visits = [Visit(n, 0.0, slots) for n, slots in visits]
    h.visit = h.visits[-1]
    return h


def test_separation_targets_the_slot_one_hypothesis_knows_and_the_other_does_not():
    # A: the robot stands at crossing 1 again (re-identified; its slot 1 explored towards 2
    # earlier). B: the same moves, but that arrival was a new node, a duplicate of 1 whose
    # slot 1 is unexplored. Driving that slot separates them; A's node 0 slot 1 (explored in
    # B towards the duplicate) is a disagreement too.
    def base() -> MapBelief:
        b = MapBelief()
        for _ in range(3):
            b.add_node([-1.0, 1.0], "meet")
        b.link(0, 0, 1, 0, 10.0)
        b.link(1, 1, 2, 0, 10.0)
        return b

    a_belief = base()
    b_belief = base()
    dup = b_belief.add_node([-1.0, 1.0], "meet")
    b_belief.link(0, 1, dup, 0, 10.0)
    a = _hypothesis(a_belief, [(0, (0, 1)), (1, (0, 1)), (0, (0, 1)), (1, (0, 1))])
    b = _hypothesis(b_belief, [(0, (0, 1)), (1, (0, 1)), (0, (0, 1)), (dup, (0, 1))])
    assert sorted(disagreements(a, b)) == [(0, 1), (1, 1)]
    assert disagreements(a, a) == []
    sep = Separation(True)
    # The robot at closed node 1 of A (not owed a come-back): the nearest disagreement is
    # its own slot 1.
    assert sep.next_slot([a, b]) == 1 and sep.moves == 1
    assert Separation(False).next_slot([a, b]) is None
    assert sep.next_slot([a]) is None


def _chain_hypotheses() -> tuple[MapHypothesis, MapHypothesis, MapHypothesis]:
    """A chain 0 - 1 - 2 - 3, the robot driven to 3 and back to closed node 1: the best has
    explored node 0's slot 1 and node 3's slot 1, the runner-up not node 3's, the third not
    node 0's."""

    def chain(ends: tuple[bool, bool]) -> MapBelief:
        b = MapBelief()
        for _ in range(4):
            b.add_node([-1.0, 1.0], "meet")
        b.link(0, 0, 1, 0, 10.0)
        b.link(1, 1, 2, 0, 10.0)
        b.link(2, 1, 3, 0, 10.0)
        for node, explored in zip((0, 3), ends, strict=True):
            if explored:
                b.link(node, 1, b.add_node([0.0], "boundary"), 0, 10.0)
        return b

    visits = [(0, (0, 1)), (1, (0, 1)), (2, (0, 1)), (3, (0, 1)), (2, (0, 1)), (1, (0, 1))]
    return tuple(
        _hypothesis(chain(ends), visits) for ends in ((True, True), (True, False), (False, True))
    )


def test_separation_against_more_rivals_takes_the_nearest_disagreement_of_any():
    """A chain 0 - 1 - 2 - 3, the robot back at closed node 1; the best has explored node 0's
    slot 1 and node 3's slot 1. The runner-up has not explored node 3's (20 m away), the third
    hypothesis not node 0's (10 m away). Against the runner-up alone the plan heads for node 3;
    against two rivals, for node 0, the nearest disagreement with any of them."""

    best, runner_up, third = _chain_hypotheses()
    assert disagreements(best, runner_up) == [(3, 1)]
    assert disagreements(best, third) == [(0, 1)]
    one, two = Separation(True), Separation(True, rivals=2)
    assert one.next_slot([best, runner_up, third]) == 1  # towards 2, then 3
    assert one.plan == [(2, 1), (3, 1)]
    assert two.next_slot([best, runner_up, third]) == 0  # towards 0
    assert two.plan == [(0, 1)]


def test_separation_against_the_oldest_departure_drives_where_that_rival_disagrees():
    """The chain of the test above, with arrival records: the runner-up departed from the
    best at its third arrival, the third hypothesis at its first (an older decision). Against
    the oldest departure the plan heads for node 0, where the third disagrees, though the
    runner-up is likelier; against the runner-up, for node 3."""

    shared = [Arrival(k, False, "new", k) for k in range(4)]
    best, runner_up, third = _chain_hypotheses()
    best.arrivals = list(shared)
    runner_up.arrivals = [*shared[:2], *(Arrival(k, False, "match", 0) for k in (2, 3))]
    third.arrivals = [shared[0], *(Arrival(k, False, "match", 0) for k in (1, 2, 3))]
    alive = [best, runner_up, third]
    oldest = Separation(True, target="oldest")
    assert oldest.next_slot(alive) == 0 and oldest.plan == [(0, 1)]
    assert Separation(True).next_slot(alive) == 1  # the runner-up's: towards 2, then 3
    # Two that departed alike: the likelier of them.
    third.arrivals = [*shared[:2], *(Arrival(k, False, "match", 0) for k in (2, 3))]
    assert Separation(True, target="oldest").next_slot(alive) == 1
    with pytest.raises(ValueError, match="runner_up or oldest"):
        Separation(True, target="newest")
