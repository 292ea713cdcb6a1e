"""Degree errors the SLAM is told of (``association.degree_errors``): alignments that misread
one branch, a node's slots renumbered when a branch is found or found false, and runs that
map right where the untold SLAM is contradicted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.associate.deterministic import deterministic_alignments, misread_alignments
from hsslam.associate.records import NO_SLOT, Alignment, NodeSignature, wrap
from hsslam.errors import ExploreError
from hsslam.explore import MapBelief
from hsslam.robot.records import Observation, Scan

from .helpers import told_fault_run

SCAN = Scan(np.ones(8), -math.pi, 2 * math.pi / 8, 10.0)
TOL = 0.05


def _ccw(angles) -> np.ndarray:
    return np.sort(wrap(np.asarray(angles, dtype=float)))


@st.composite
def nodes(draw):
    """Slot angles at least 0.5 rad apart (a junction's branches), a heading, an entry."""
    k = draw(st.integers(2, 5))
    gaps = draw(st.lists(st.floats(0.5, 2.0), min_size=k, max_size=k))
    scale = 2 * math.pi / sum(gaps)
    if min(gaps) * scale < 0.5:
        gaps = [1.0] * k
        scale = 2 * math.pi / k
    start = draw(st.floats(-math.pi, math.pi))
    slots = _ccw(start + np.cumsum(np.array(gaps) * scale))
    heading = draw(st.floats(-math.pi, math.pi))
    entry = draw(st.integers(0, k - 1))
    return slots, heading, entry


def _observe(slot_angles, heading, entry_angle):
    """The observation of a robot with ``heading`` in the node frame: edges ``slot -
    heading``, sorted, and the index of the one at ``entry_angle``."""
    edges = _ccw(np.asarray(slot_angles) - heading)
    index = int(np.argmin(np.abs(wrap(edges - wrap(entry_angle - heading)))))
    return Observation(len(edges), "meet", edges, index, SCAN)


@settings(max_examples=200, deadline=None)
@given(nodes(), st.data())
def test_a_hidden_branch_aligns_with_that_slot_unseen_and_the_true_heading(node, data):
    slots, heading, entry = node
    hidden = data.draw(st.sampled_from([s for s in range(len(slots)) if s != entry]))
    obs = _observe(np.delete(slots, hidden), heading, slots[entry])
    sig = NodeSignature(slots, "meet", SCAN)
    found = misread_alignments(obs, sig, TOL, entry_slots=(entry,))
    assert found and all(a.misread == 1 for a in found)
    best = found[0]
    assert best.unseen == (hidden,)
    assert abs(wrap(best.heading - heading)) < 1e-9
    assert best.slot_of[obs.arrival_index] == entry
    np.testing.assert_allclose(
        wrap(slots[list(best.slot_of)] - obs.edge_angles - heading), 0, atol=1e-9
    )
    # The exact test does not pass it (another degree); so it is only offered when told.
    assert deterministic_alignments(obs, sig, TOL, entry_slots=(entry,)) == []


@settings(max_examples=200, deadline=None)
@given(nodes(), st.data())
def test_a_false_branch_aligns_with_no_slot_for_it(node, data):
    slots, heading, entry = node
    gaps = np.diff(np.append(slots, slots[0] + 2 * math.pi))
    wide = int(np.argmax(gaps))
    false = wrap(slots[wide] + 0.5 * gaps[wide])  # the middle of the widest gap
    assume_far = np.min(np.abs(wrap(slots - false)))
    obs = _observe(np.append(slots, false), heading, slots[entry])
    sig = NodeSignature(slots, "meet", SCAN)
    found = misread_alignments(obs, sig, TOL, entry_slots=(entry,))
    assert assume_far >= 0.25 and found
    best = found[0]
    assert best.slot_of.count(NO_SLOT) == 1 and best.unseen == () and best.misread == 1
    m = best.slot_of.index(NO_SLOT)
    assert abs(wrap(obs.edge_angles[m] + best.heading - false)) < 1e-9
    assert abs(wrap(best.heading - heading)) < 1e-9
    assert m != obs.arrival_index  # the way the robot came is never the misread one


def test_an_edge_near_a_slot_is_not_a_false_branch_and_other_degrees_give_nothing():
    plus = _ccw([-math.pi, -math.pi / 2, 0.0, math.pi / 2])
    sig = NodeSignature(plus, "meet", SCAN)
    doubled = Observation(5, "meet", _ccw([*plus, 0.02]), 0, SCAN)  # slot 0 rad seen twice
    assert misread_alignments(doubled, sig, TOL) == []
    same = Observation(4, "meet", plus, 0, SCAN)
    assert misread_alignments(same, sig, TOL) == []  # not one off: the exact test's case
    boundary = Observation(3, "boundary", plus[:3], 0, SCAN)
    assert misread_alignments(boundary, sig, TOL) == []  # another type


def test_reslot_renumbers_both_ends_and_round_trips():
    b = MapBelief()
    a = b.add_node([-math.pi, 0.0, 1.0], "meet")
    c = b.add_node([0.0, 2.0], "meet")
    b.link(a, 1, c, 0, 5.0)
    b.link(a, 0, a, 2, 7.0)  # a self-loop: both ends renumbered
    before = (b.slot_links(a), b.slot_links(c))
    b.reslot(a, [-math.pi, -1.0, 0.0, 1.0], {0: 0, 1: 2, 2: 3})
    assert b.slot_links(a)[2].node == c and b.slot_links(c)[0].slot == 2
    assert b.slot_links(a)[0].slot == 3 and b.slot_links(a)[3].slot == 0
    assert b.unexplored_slots(a) == [1] and b.is_open(a)
    b.reslot(a, [-math.pi, 0.0, 1.0], {0: 0, 2: 1, 3: 2})  # the new slot found false
    assert (b.slot_links(a), b.slot_links(c)) == before
    assert not b.is_open(a)
    with pytest.raises(ExploreError, match="explored slot 1 must be kept"):
        b.reslot(a, [-math.pi, 1.0], {0: 0, 2: 1})
    with pytest.raises(ExploreError, match="maps two slots to one"):
        b.reslot(a, [-math.pi, 0.0, 1.0], {0: 0, 1: 0, 2: 1})


def test_alignment_misread_counts_both_kinds():
    assert Alignment(0.0, (0, 1), 0.0).misread == 0
    assert Alignment(0.0, (0, NO_SLOT, 1), 0.0).misread == 1
    assert Alignment(0.0, (0, 2), 0.0, unseen=(1,)).misread == 1


def _run(told: bool) -> dict:
    return told_fault_run({"degree_errors": 0.02} if told else {}, degree_errors=0.02)


@pytest.mark.slow
def test_told_of_degree_errors_the_slam_maps_what_the_untold_one_cannot():
    """A 60-node varied world at u = 0.2 with 2 % of the arrivals misreading a branch (six
    false branches seen, three of them driven to a dead end, one branch not seen): told, every
    association is right and the map is (three dead ends mapped as places of their own);
    untold, the first misread known move contradicts every hypothesis."""
    told = _run(True)
    drawn = told["perception_faults"]["drawn"]
    assert (drawn["false_branches"], drawn["false_branch_dead_ends"]) == (6, 3)
    assert drawn["branches_missed"] == 1
    assert told["map_correct"] is True and told["success_rate"] == 1.0
    assert (told["gvg_nodes"], told["mapped_nodes"]) == (67, 70)
    assert told["associations"]["correct"] == 111
    untold = _run(False)
    assert untold["status"].startswith("diverged: traversal 119: every map hypothesis")
    assert untold["map_correct"] is False


@settings(max_examples=100, deadline=None)
@given(nodes(), st.data())
def test_two_hidden_branches_align_with_both_slots_unseen_only_when_asked(node, data):
    """A node that holds two false slots (added at two visits) and is seen right: two slots
    without an edge, offered with ``both`` (two misreads, scored twice)."""
    slots, heading, entry = node
    if len(slots) < 4:
        return
    others = [s for s in range(len(slots)) if s != entry]
    hidden = tuple(
        sorted(data.draw(st.lists(st.sampled_from(others), min_size=2, max_size=2, unique=True)))
    )
    obs = _observe(np.delete(slots, list(hidden)), heading, slots[entry])
    sig = NodeSignature(slots, "meet", SCAN)
    assert misread_alignments(obs, sig, TOL, entry_slots=(entry,)) == []
    found = misread_alignments(obs, sig, TOL, entry_slots=(entry,), both=True)
    assert found and all(a.misread == 2 for a in found)
    assert any(a.unseen == hidden and abs(wrap(a.heading - heading)) < 1e-9 for a in found)
