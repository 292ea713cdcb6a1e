"""Which map hypotheses agree with the ground truth: the check behind every trace of a lost map.

A map hypothesis (:class:`hsslam.slam.hypothesis.MapHypothesis`) holds one
:class:`~hsslam.records.Arrival` per traversal, each naming the map node the robot was put at.
It agrees with the truth so far when its associations are a **bijection** between the true
places reached and its map nodes: each true place has one map node (no duplicate: no missed
match) and each map node one true place (no merge: no false match). This is stricter than the
run's final scoring (:func:`hsslam.eval.metrics.classify_associations`, which forgives nothing
either, but is computed once at the end on the committed map) and cheap enough to ask of every
live hypothesis at every step, which is how the traces in the closing notes of issue 11 found
where the true interpretation left the live set (wrap ``HypothesisTracker.step``, ask
:func:`agrees_with_truth` of each hypothesis in ``tracker.alive`` and ``tracker.dropped``).

Under perception faults a true place may be a phantom (a negative id, see
:mod:`hsslam.eval.metrics`): it is a place like any other here, and a missed node's arrival
is judged by the place where the robot stopped.
"""

from __future__ import annotations

from collections.abc import Sequence

from hsslam.records import Arrival


def agrees_with_truth(
    arrivals: Sequence[Arrival], true_places: Sequence[int], start: tuple[int, int] | None = None
) -> bool:
    """Whether ``arrivals`` (a hypothesis' associations, in traversal order) map the true places
    ``true_places`` (the place each traversal reached, same order; a shorter list judges only
    that many arrivals) one-to-one onto map nodes. ``start``: ``(true place, map node)`` of the
    start, held to the same rule."""
    forward: dict[int, int] = {}
    backward: dict[int, int] = {}
    pairs = zip(arrivals, true_places, strict=False)
    for truth, node in ([start] if start is not None else []) + [(t, a.map_node) for a, t in pairs]:
        if forward.setdefault(truth, node) != node or backward.setdefault(node, truth) != truth:
            return False
    return True


def first_divergence(a: Sequence[Arrival], b: Sequence[Arrival]) -> int:
    """Index of the first arrival that two hypotheses associate differently (another outcome
    or map node); the shorter length when one is a prefix of the other. Two forks of one
    hypothesis agree up to the traversal that forked them."""
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x.map_node != y.map_node or x.outcome != y.outcome:
            return i
    return min(len(a), len(b))


__all__ = ["agrees_with_truth", "first_divergence"]
