"""The tracker's reserve: rivals of a decision every kept hypothesis shares, kept beyond the
ratio and the bound (:mod:`hsslam.slam.tracker`, Reserve), and ``divergence``, the fork point
of two hypotheses found on their shared arrival records."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hsslam.backend import PoseGraphConfig
from hsslam.config import SLAMConfig
from hsslam.explore import make_strategy
from hsslam.records import Arrival
from hsslam.slam import MapHypothesis
from hsslam.slam.tracker import HypothesisTracker, divergence

from .test_slam_parts import ANGLES_B, ODO_COV, _Story, obs, traversal


def _root() -> MapHypothesis:
    h = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    h.label = "root"
    return h


@given(
    st.lists(
        st.tuples(st.integers(min_value=0, max_value=100), st.integers(min_value=0, max_value=31)),
        max_size=12,
    )
)
def test_divergence_is_the_arrival_of_the_fork(plan):
    """A family grown one arrival a step; hypothesis ``k + 1`` is forked from an earlier one
    (``plan[k][0]`` modulo ``k + 1``) at step ``plan[k][1]`` or its parent's birth, whichever
    is later. Any two share exactly the arrival records before the later of their forks
    apart: ``divergence`` is the first index where the records differ, checked linearly."""
    steps = 32
    parents, born = [0], [0]
    for k, (choice, at) in enumerate(plan):
        parent = choice % (k + 1)
        parents.append(parent)
        born.append(max(at, born[parent]))
    hyps: list[MapHypothesis | None] = [_root()] + [None] * len(plan)
    for step in range(steps):
        for k in range(1, len(hyps)):
            if born[k] == step:
                source = hyps[parents[k]]
                assert source is not None
                hyps[k] = source.fork()
        for h in hyps:
            if h is not None:
                h.arrivals.append(Arrival(step, True, "new", step))
    for a in hyps:
        for b in hyps:
            shared = next(
                (
                    i
                    for i, (x, y) in enumerate(zip(a.arrivals, b.arrivals, strict=False))
                    if x is not y
                ),
                min(len(a.arrivals), len(b.arrivals)),
            )
            assert divergence(a, b) == shared == divergence(b, a)
    assert divergence(hyps[0], hyps[0]) == steps


class _Recording(_Story):
    """``test_slam_parts``' scripted stepper, recording an arrival on every child, so that
    hypotheses have fork points (:func:`divergence`)."""

    def advance(
        self, h, t, odo, cov, *, several, record, log_edge=None, live=True, rivals=None, shape=None
    ):
        out = super().advance(h, t, odo, cov, several=several, record=record, live=live)
        for c in out:
            c.arrivals.append(Arrival(t.step, True, "new", t.step))
        return out


def _run(script, moves, **association):
    tracker = HypothesisTracker(
        SLAMConfig().with_overrides(association=association), _Recording(script), _root()
    )
    labels = []
    for k in range(moves):
        tracker.step(traversal(k, 0, obs(ANGLES_B, 0)), np.zeros(3), ODO_COV)
        labels.append([(h.label, h.lineage is not None) for h in tracker.alive])
    return tracker, labels


# A copy trap in miniature. Move 0: "T" (the truth) and "B" (a look-alike taken for a
# revisit, 1 nat ahead). B's lineage then gains 4 nats a move over T (its known moves) and
# forks two variants a move, which fill the bound of 2; on moves 6-11 B's known moves fail
# (the copies disagree): B loses 10 a move.
COPY_TRAP = {("root", 0): [("T", -1.0), ("B", 0.0)]}
for _m in range(1, 12):
    COPY_TRAP[("T", _m)] = [("T", 0.0)]
    COPY_TRAP[("B", _m)] = [("B", 4.0), ("B", 3.5)] if _m < 6 else [("B", -10.0), ("B", -10.5)]


def test_without_a_reserve_the_bound_crowds_the_truth_out():
    tracker, labels = _run(COPY_TRAP, 12, max_hypotheses=2, reserve_lineages=0)
    assert all(label == "B" for label, _ in labels[-1])
    assert tracker.stats().reserved == 0


def test_the_reserve_keeps_the_rival_of_a_shared_decision_until_it_is_best_again():
    tracker, labels = _run(COPY_TRAP, 12, max_hypotheses=2, reserve_lineages=1, reserve_ratio=1e100)
    # Move 1: the bound keeps two B variants, T is the rival of their shared decision.
    assert labels[1] == [("B", False), ("B", False), ("T", True)]
    # T falls 4 nats a move behind (21 at move 5, past the ratio's 13.8) and is kept.
    assert ("T", True) in labels[5]
    # Move 8: B lost 10 on each of moves 6-8, T is best again, an ordinary hypothesis (B 9
    # nats behind); from move 9 on B is past the ratio, and the rival of T's decision at
    # move 0: the reserve.
    assert labels[8] == [("T", False), ("B", False)]
    assert labels[-1] == [("T", False), ("B", True)]
    stats = tracker.stats()
    assert stats.reserved == 2 and stats.restored == 1


def test_a_reserve_lineage_is_dropped_past_the_reserve_ratio():
    # e^20: T is 17 nats behind at move 4 and 21 at move 5, where it leaves.
    _, labels = _run(
        COPY_TRAP, 12, max_hypotheses=2, reserve_lineages=1, reserve_ratio=float(np.exp(20.0))
    )
    assert ("T", True) in labels[4] and all(label == "B" for label, _ in labels[5])
    assert all(label == "B" for label, _ in labels[-1])


def test_only_rivals_of_a_decision_every_kept_one_shares_are_reserved():
    """Move 0 forks A and B; each forks two variants at move 1 (scores within the ratio).
    The bound of 2 keeps A's two variants; B's variants departed from the kept ones at move
    0, before their common ancestor (move 1): one is reserved, the likeliest. A's variants
    dropped beyond the bound would depart at move 1, which the kept ones do not share."""
    script = {
        ("root", 0): [("A", 0.0), ("B", -0.5)],
        ("A", 1): [("A1", 0.0), ("A2", -0.1), ("A3", -0.2)],
        ("B", 1): [("B1", 0.0), ("B2", -0.1)],
    }
    _, labels = _run(script, 2, max_hypotheses=2, reserve_lineages=2)
    assert labels[1] == [("A1", False), ("A2", False), ("B1", True)]


def test_a_reserve_changes_no_decision_of_the_kept_ones():
    """The bound of 1 keeps B; T, the rival of B's decision at move 0, is reserved. At move
    1 B's known move falls outside the gate (flagged ``chi2``) and T's is clean: the flag
    does not drop a lone kept hypothesis for its reserve (without the reserve nothing would
    have been checked), and B is committed (score 0) with T kept at its distance."""
    script = {
        ("root", 0): [("T", -1.0), ("B", 0.0)],
        ("T", 1): [("T", -0.5)],
        ("B", 1): [("B", 0.0, "chi2")],
    }
    tracker, labels = _run(script, 2, max_hypotheses=1, reserve_lineages=1)
    assert labels[0] == [("B", False), ("T", True)]
    assert labels[1] == [("B", False), ("T", True)]
    assert [h.score for h in tracker.alive] == [0.0, -1.5]
    assert tracker.ordinary == tracker.alive[:1]
    assert tracker.stats().pruned["chi2"] == 0


def test_the_diverse_bound_keeps_the_likeliest_of_each_departure():
    """Move 0 forks A and B; at move 1 A forks three variants, B two, B's 1 nat below A's.
    The bound of 3 keeps A's three (all departed from the best at move 1); with
    ``diverse_bound`` it keeps the best, the likeliest other A variant (its own departure,
    move 1) and the likeliest B (departed at move 0), then nothing else: one slot each."""
    script = {
        ("root", 0): [("A", 0.0), ("B", -0.5)],
        ("A", 1): [("A1", 0.0), ("A2", -0.1), ("A3", -0.2)],
        ("B", 1): [("B1", -0.5), ("B2", -0.6)],
    }
    _, plain = _run(script, 2, max_hypotheses=3)
    assert [label for label, _ in plain[1]] == ["A1", "A2", "A3"]
    _, diverse = _run(script, 2, max_hypotheses=3, diverse_bound=True)
    assert [label for label, _ in diverse[1]] == ["A1", "A2", "B1"]
    # With room left the rest is filled by score.
    _, roomy = _run(script, 2, max_hypotheses=4, diverse_bound=True)
    assert [label for label, _ in roomy[1]] == ["A1", "A2", "A3", "B1"]
