"""Moves that separate live map hypotheses (Choset and Nagatani explore until a match is
unique; here the robot goes where two interpretations predict different things).

Two hypotheses that differ by one association (say "this crossing is node ``c``" against
"it is a new node ``c'``") explain every later move alike as long as the robot stays away from
that crossing: the exploration plans on the best, which has already closed the region, so the
runner-up would stay alive for ever and crowd the bound. Where they differ is an edge: a slot
of the crossing that one hypothesis has explored (it knows where the edge leads) and the other
has not (in it the crossing is a new node with unexplored slots). Driving that edge is a known
move in one (its odometry innovation scores it) and an exploration in the other (a new node,
scored by the density of places, or a match), so one such move moves the scores apart.

The places of the two hypotheses are paired through their visit histories (both saw the robot
at the same place at every step; the observation's edge ``m`` is slot ``slot_of[m]`` in each),
and the nearest disagreeing slot by known path in the best hypothesis is the target. The
planner only acts when the best hypothesis' strategy would travel (the robot stands at a
closed node and is not owed a come-back), so breadth-first exploration and its round trips
for the PC-method are left alone.

With ``exploration.separation_rivals`` above 1 the target is the nearest disagreement of the
best with any of that many likeliest rivals (measured on warehouse032 at u = 0.2 with 15: 6
of 10 maps right, as the runner-up alone, other seeds, and some 15 % more driving).

With ``exploration.separation_target: oldest`` the rivals are not the likeliest but those
that departed from the best earliest (the fewest arrivals shared, :func:`~hsslam.slam.tracker.
divergence`; ties by rank). Why: where every crossing looks alike the bound fills with
variants of the latest decisions, which the robot, exploring on next to them, tests anyway,
while a rival of an older decision is tested only where the robot no longer goes and is
crowded out by the bound before the evidence turns (warehouse032, u = 0.2, sweep seed
indices 5 and 8: the truth, departed at arrivals 402 and 239, dropped by the bound behind
16 hypotheses that departed at 490 or later).
"""

from __future__ import annotations

from hsslam.associate.records import NO_SLOT
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.tracker import divergence


def disagreements(a: MapHypothesis, b: MapHypothesis) -> list[tuple[int, int]]:
    """``(node, slot)`` of ``a`` explored in exactly one of ``a`` and ``b`` (at the same
    place), pairing places through the latest visit of each of ``a``'s nodes."""
    out: list[tuple[int, int]] = []
    seen: set[int] = set()
    for va, vb in zip(reversed(a.visits), reversed(b.visits), strict=False):
        if va.node in seen:
            continue
        seen.add(va.node)
        for sa, sb in zip(va.slot_of, vb.slot_of, strict=True):
            if NO_SLOT in (sa, sb):  # (a branch dropped since that visit)
                continue
            if a.belief.is_explored(va.node, sa) != b.belief.is_explored(vb.node, sb):
                out.append((va.node, sa))
    return out


class Separation:
    """Plans the moves to the nearest disagreement of the best and the runner-up (or, with
    ``rivals`` > 1, any of that many likeliest after the best; with ``target="oldest"``,
    that many that departed from the best earliest)."""

    def __init__(self, enabled: bool, rivals: int = 1, target: str = "runner_up") -> None:
        if target not in ("runner_up", "oldest"):
            raise ValueError(f"separation target must be runner_up or oldest, got {target!r}")
        self.enabled = enabled
        self.rivals = int(rivals)
        self.target = target
        self.plan: list[tuple[int, int]] = []
        self.moves = 0

    def next_slot(self, alive: list[MapHypothesis]) -> int | None:
        """The slot of the best hypothesis' current node to leave through, or ``None`` to
        let the strategy choose."""
        if not self.enabled or len(alive) < 2:
            self.plan = []
            return None
        best = alive[0]
        here = best.visit.node
        if (best.arrivals and best.arrivals[-1].through_unexplored) or best.belief.is_open(here):
            self.plan = []
            return None
        if not self.plan or self.plan[0][0] != here:
            self.plan = self._plan(best, self._rivals(alive))
        if not self.plan:
            return None
        self.moves += 1
        return self.plan.pop(0)[1]

    def _rivals(self, alive: list[MapHypothesis]) -> list[MapHypothesis]:
        """The hypotheses after the best to drive against (see the class docstring)."""
        if self.target == "runner_up":
            return alive[1 : 1 + self.rivals]
        best = alive[0]
        order = sorted(range(1, len(alive)), key=lambda k: (divergence(alive[k], best), k))
        return [alive[k] for k in order[: self.rivals]]

    @staticmethod
    def _plan(best: MapHypothesis, others: list[MapHypothesis]) -> list[tuple[int, int]]:
        targets = sorted({t for other in others for t in disagreements(best, other)})
        if not targets:
            return []
        dist = best.belief.path_lengths(best.visit.node)
        reachable = [t for t in targets if t[0] in dist]
        if not reachable:
            return []
        node, slot = min(reachable, key=lambda t: (dist[t[0]], t))
        return [*best.belief.shortest_path(best.visit.node, node), (node, slot)]


__all__ = ["Separation", "disagreements"]
