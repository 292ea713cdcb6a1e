"""The bijection check of hypotheses against the truth (hsslam.eval.lineage)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from hsslam.eval.lineage import agrees_with_truth, first_divergence
from hsslam.records import Arrival


def _arrivals(nodes, outcome="new"):
    return [Arrival(i, True, outcome, n) for i, n in enumerate(nodes)]


@given(
    truths=st.lists(st.integers(-3, 12), min_size=1, max_size=40),
    labels=st.permutations(list(range(16))),
)
def test_any_relabelling_of_the_truth_agrees_and_a_merge_or_a_split_does_not(truths, labels):
    """Map nodes that are a one-to-one relabelling of the true places agree with the truth;
    merging two true places into one node, or giving one place a second node, does not."""
    relabel = {p: labels[k] for k, p in enumerate(sorted(set(truths)))}
    nodes = [relabel[p] for p in truths]
    assert agrees_with_truth(_arrivals(nodes), truths)
    places = sorted(set(truths))
    if len(places) >= 2:
        a, b = places[0], places[1]
        merged = [relabel[a] if p == b else relabel[p] for p in truths]
        assert not agrees_with_truth(_arrivals(merged), truths)
    repeated = [i for i, p in enumerate(truths) if truths.index(p) != i]
    if repeated:
        split = list(nodes)
        split[repeated[0]] = 99  # a second node for a place seen before: a missed match
        assert not agrees_with_truth(_arrivals(split), truths)


def test_the_start_is_held_to_the_rule_and_a_short_truth_judges_a_prefix():
    arrivals = _arrivals([1, 2, 1])
    assert agrees_with_truth(arrivals, [7, 8, 7], start=(5, 0))
    assert not agrees_with_truth(arrivals, [7, 8, 7], start=(7, 0))  # place 7 is node 1
    assert not agrees_with_truth(arrivals, [7, 8, 5], start=(5, 0))  # node 1 is 7 and 5
    assert agrees_with_truth(arrivals, [7, 8])  # the third arrival is not judged yet


def test_first_divergence():
    a = _arrivals([1, 2, 3, 4])
    b = _arrivals([1, 2, 5, 4])
    assert first_divergence(a, b) == 2 and first_divergence(a, a) == 4
    assert first_divergence(a, a[:2]) == 2
    known = [Arrival(i, False, "known", n) for i, n in enumerate([1, 2, 3, 4])]
    assert first_divergence(a, known) == 0  # same nodes, another outcome


def test_a_run_whose_associations_are_all_right_agrees_with_its_truth():
    """The shipped small world at u = 0.05: every association right, so the run's arrivals
    agree with the true places; relabelling one arrival's map node breaks it."""
    import dataclasses

    from hsslam.pipeline import WorldSpec, run
    from tests.helpers import ROOT

    world = WorldSpec(map=ROOT / "data" / "small_world" / "map.yaml")
    r = run(world, uncertainty=0.05, seed=1, out=None, progress=False)
    assert r.summary["success_rate"] == 1.0
    arrivals = list(r.slam_report.arrivals[: r.arrivals])
    truths = list(r.truths)
    assert len(arrivals) == len(truths) > 10
    assert agrees_with_truth(arrivals, truths)
    k = next(i for i, t in enumerate(truths) if truths.index(t) != i)  # a revisit
    wrong = list(arrivals)
    wrong[k] = dataclasses.replace(arrivals[k], map_node=10_000)
    assert not agrees_with_truth(wrong, truths)
