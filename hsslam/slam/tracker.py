"""The live map hypotheses: advance each by a traversal, prune, bound, commit.

After every traversal the hypotheses are ranked by score (best first; ties keep their order,
so runs are deterministic) and pruned, in this order:

1. **flags**: a hypothesis whose latest step put a known move outside the odometry gate
   (``chi2``), failed a known move's scan where scans are unique (``scan``) or made its map
   non-planar (``planarity``) is dropped when an unflagged one is alive (when every one is
   flagged, the pool of pruned hypotheses is asked first, see Revival; if it has none to
   offer, they are kept: some interpretation must remain);
2. **ratio**: those less likely than the best by more than ``hypothesis_ratio``;
3. **bound**: all but the ``max_hypotheses`` best (and the reserve, see Reserve); with
   ``diverse_bound`` the likeliest of each departure from the best (the arrival at which it
   forked from the best's line) first, then the rest by score (see Bound).

Hypotheses contradicted by topology (a known edge that ends at a node of another degree) and
closures the chi-square rejects never get here (:mod:`hsslam.slam.stepper`). When one
hypothesis is left after several were alive, the data association is **committed**: its score
goes back to 0. The exploration plans on the best hypothesis; when the best is no longer a
descendant of the previous best, its strategy forgets its plan (it was made for a map the
robot did not follow).

Revival. Pruning by the ratio, the bound or a flag is a bet, not a proof; a contradiction is a
proof. The last ``revival_pool`` pruned hypotheses are kept with the traversals driven since
(latest first). When an arrival contradicts every live hypothesis, the set pruned last is
revived and replayed through those traversals (ranked and pruned as at every step, but what the
replay prunes is not kept again); if none of it survives to the present, the set pruned before
it is tried, and so on back. Only when the pool is exhausted does the run end. A flag is
evidence short of a proof: when every live hypothesis is flagged, the pool is asked the same
way, and what it revives joins them, ranked and pruned with them (the flagged ones then go to
the pool; only a group with a clean survivor is taken, groups that survive flagged go back
to the pool; so a wrong closure that a known move's scan exposes is undone). Scores stay comparable across commits: a commit's reset is added to an offset that
the pool's scores are kept against.

Reserve. The ratio and the bound judge a decision by the evidence so far, and where a region
is a copy of a mapped one that evidence is one-sided for a long time: the hypothesis that takes
the copy for a revisit earns every known move of the copy's edges (its scan matches, its
odometry fits a mapped edge) while the truth maps the same places as new ones, and the wrong
one's variants crowd the truth out (identical blocks, u = 0.2: up to 15 nats behind for 70
arrivals; warehouse032, u = 0.3: 96 nats behind for 240 arrivals, before the copies disagree and
the truth is best again). So beyond the ratio and the bound, up to ``reserve_lineages``
rivals of decisions that every kept hypothesis shares are kept (0 by default: off): a dropped
hypothesis whose departure (the latest arrival it shares with any kept one, :func:`divergence`)
is older than the kept ones' common ancestor, the earliest departures first, one for each.
Each starts a reserve lineage: advanced and scored like the others, its likeliest descendant
stays until the lineage is contradicted or flagged, falls ``reserve_ratio`` (1e8) behind the
best, or has a descendant kept within the ratio and the bound (then it is an ordinary
hypothesis again). The reserve is tested, not trusted: when it is the runner-up the
separating moves drive where it and the best disagree (:mod:`hsslam.slam.separation`), so a
reserve lineage is refuted or restored within a few moves instead of holding its slot. It
changes no decision of the ordinary hypotheses otherwise: a reserved rival does not count as
the clean one beside which a flag drops them, nor against a commit (a lone ordinary
hypothesis is committed, the reserve kept at its distance); the known moves of a lone best
are scored (not gated) while a reserve lives, to compare the two. (A first version let the
reserve count for flags and commits: a lone best's known move outside the gate then dropped
it for the reserve. Without the separating moves against it, the copy trap of identical
blocks u = 0.2, sweep seed index 1, was lost again: its slot was held by an older rival 13.9
nats behind, and the trap's truth, departed at 1015, was dropped by the bound at 1033.)

Bound. Where every crossing looks alike each exploring arrival forks two to four ways, and
the bound's ``max_hypotheses`` likeliest are soon all variants of the last few decisions,
within a few nats of each other, while the truth, which departed from them at an older
decision, is a few nats further behind: warehouse032 u = 0.2, sweep seed indices 5 and 8,
the truth dropped by the bound 8.0 and 6.5 nats behind 16 within 3.9 and 4.3 of the best,
departed at arrivals 402 and 239 where every kept one departed at 490 or later, 243 or
later. ``diverse_bound`` keeps one of each departure first, a stratified sample of the
decisions still open rather than the top of one of them. It mends those two and loses four
others of the ten (4 of 10 against 6): where the truth is a variant of the best's latest
decision it shares a departure with a likelier variant and gives its slot to an older
departure's rival. Off by default.

A hypothesis that an injected false closure replaced (:mod:`hsslam.slam.injection`) goes to
the pool as it was before that move, so that a revival replays the move unforced.

Doubt. While the look-alike rate is in doubt (the first arrivals), a passing scan keeps "a new
place" beside the match, and the hypotheses that take it are marked ``doubted``; at the step
that shows scans unique they are settled as wrong (:meth:`HypothesisTracker._settle_doubt`):
dropped from the pool, and from the live set beside an undoubted one.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from hsslam.config import SLAMConfig
from hsslam.robot.records import Traversal
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.records import SLAMError
from hsslam.slam.stepper import HypothesisStepper

PRUNE_REASONS = ("chi2", "scan", "topology", "planarity", "ratio", "bound")


@dataclass(frozen=True)
class HypothesisStats:
    """What the multi-hypothesis association did in a run."""

    max_alive: int
    forks: int
    commits: int
    pruned: dict[str, int] = field(default_factory=dict)
    #: Times every live hypothesis was contradicted and pruned ones were revived.
    revivals: int = 0
    #: Rivals taken into the reserve, and reserve lineages kept on their merits again.
    reserved: int = 0
    restored: int = 0


@dataclass(frozen=True)
class _Move:
    """A traversal as :meth:`HypothesisTracker.step` took it, for replays."""

    t: Traversal
    odo: np.ndarray
    cov: np.ndarray
    log_edge: float | None
    shape: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class _Grave:
    """A pruned hypothesis: the move (index) whose step pruned it, and its score against
    the tracker's offset (comparable across commits)."""

    move: int
    hypothesis: MapHypothesis
    score: float


class HypothesisTracker:
    """The set of live map hypotheses, best first."""

    def __init__(self, config: SLAMConfig, stepper: HypothesisStepper, first: MapHypothesis):
        self.stepper = stepper
        self.log_ratio = math.log(config.association.hypothesis_ratio)
        self.bound = config.association.max_hypotheses
        self.diverse = config.association.diverse_bound
        self.alive = [first]
        self.max_alive = 1
        self.commits = 0
        self.revivals = 0
        #: Whether the latest step revived pruned hypotheses (their factors then need the
        #: current odometry model: the facade re-integrates them).
        self.revived = False
        self._pool: deque[_Grave] = deque(maxlen=config.association.revival_pool)
        self._keep_pool = config.association.revival_pool > 0
        self._moves: list[_Move] = []  # the moves since the oldest grave's
        self._first_move = 0  # index of self._moves[0]
        self._offset = 0.0  # the scores taken out by commits
        self._unique = False  # whether scans were shown unique after the previous step
        self.reserve_slots = config.association.reserve_lineages
        self.log_reserve = math.log(config.association.reserve_ratio)
        self._lineages = 0  # reserve lineages numbered so far
        #: Rivals taken into the reserve, and reserve lineages kept on their merits again
        #: (within the ratio and the bound).
        self.reserved = 0
        self.restored = 0
        #: The hypotheses the latest step dropped, each with why (a reason of
        #: :data:`PRUNE_REASONS`; a closure rejected in a fork made for it drops no
        #: hypothesis that lived).
        self.dropped: list[tuple[MapHypothesis, str]] = []

    @property
    def best(self) -> MapHypothesis:
        """The likeliest hypothesis (the one the exploration plans on)."""
        return self.alive[0]

    @property
    def ordinary(self) -> list[MapHypothesis]:
        """The live hypotheses but the reserve (the ones kept on their merits)."""
        return [h for h in self.alive if h.lineage is None]

    def step(
        self,
        t: Traversal,
        odo: np.ndarray,
        cov: np.ndarray,
        log_edge: float | None = None,
        shape: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Advance every hypothesis by ``t`` (``log_edge``: the edge prior's density of its
        odometry, for new places; ``shape``: its edge-frame odometry and covariance), then
        rank and prune; revive pruned ones when every live hypothesis is contradicted."""
        move = self._first_move + len(self._moves)
        m = _Move(t, odo, cov, log_edge, shape)
        self.dropped = []
        if self._keep_pool:
            self._moves.append(m)
        several = len(self.ordinary) > 1
        kept, born = self._next(self.alive, m, record=True, bury=move, live=True)
        self.revived = not kept
        if not kept:
            kept = self._revive(move)
            if not kept:
                raise SLAMError(
                    f"traversal {t.step}: every map hypothesis was contradicted by this arrival"
                    + (f" ({self.stepper.last_contradiction})" if not several else "")
                )
            self.revivals += 1
            born = len(kept)
        elif all(h.flag is not None for h, _ in kept if h.lineage is None):
            revived = self._revive(move, clean=True)
            if revived:
                self.revived = True
                self.revivals += 1
                merged = sorted(kept + revived, key=lambda c: -c[0].score)
                kept, born = self._prune(merged, bury=move), len(merged)
        self.stepper.settle_far(kept[0][0].flag is not None)
        kept = self._settle_doubt(kept, move)
        if kept[0][1] != 0:
            kept[0][0].strategy.reset()
        self.alive = [h for h, _ in kept]
        self.max_alive = max(self.max_alive, len(self.alive))
        if len(self.ordinary) == 1:  # committed (a reserve beside it keeps its distance)
            self.commits += int(several or born > 1)
            top = self.alive[0].score
            self._offset += top
            for h in self.alive:
                h.score -= top
        self._forget()

    def _next(
        self,
        alive: list[MapHypothesis],
        m: _Move,
        *,
        record: bool,
        bury: int | None,
        live: bool = False,
    ) -> tuple[list[tuple[MapHypothesis, int]], int]:
        """``alive`` advanced by move ``m``, ranked and pruned (each child with its parent's
        rank; empty when every one was contradicted), and how many children there were.
        ``record``: the best one's far scan tests teach the look-alike rate; ``bury``: see
        :meth:`_prune`; ``live``: the move as it comes, not a revival's replay."""
        several = len(alive) > 1
        rivals = sum(h.lineage is None for h in alive) > 1
        children: list[tuple[MapHypothesis, int]] = []
        for rank, h in enumerate(alive):
            h.flag = None
            kids = self.stepper.advance(
                h,
                m.t,
                m.odo,
                m.cov,
                several=several,
                record=record and rank == 0,
                log_edge=m.log_edge,
                shape=m.shape,
                live=live,
                rivals=rivals or h.lineage is not None,
            )
            if not kids:
                self.dropped.append((h, "topology"))
            children.extend((child, rank) for child in kids)
        if bury is not None and self._keep_pool:
            # Hypotheses a forced closure replaced: as they were before this move, so that a
            # revival replays the move without the force.
            for h in self.stepper.superseded:
                self._pool.append(_Grave(bury - 1, h, h.score + self._offset))
        self.stepper.superseded.clear()
        if not children:
            return [], 0
        children.sort(key=lambda c: -c[0].score)
        return self._prune(children, bury=bury), len(children)

    def _settle_doubt(
        self, kept: list[tuple[MapHypothesis, int]], move: int
    ) -> list[tuple[MapHypothesis, int]]:
        """When this step showed scans to be unique, the interpretations that took a new
        place beside a passing scan only because that was not shown yet
        (:attr:`~hsslam.slam.hypothesis.MapHypothesis.doubted`) are settled: the place was
        the mapped one. They leave the pool, and the live set when an undoubted one is
        alive; when none is, the pool's undoubted ones are revived as after a
        contradiction (and if none survives, the doubted ones stay, unmarked).

        Why. The doubted alternatives of the first arrivals are pruned by the ratio within
        a few steps and wait in the pool; a later revival (a flag) replayed each of them
        through every move since (varied world, u = 0.2, sweep seed index 5: eight graves
        from moves 77-134 replayed at move 979, 54 s of a 69 s run) for interpretations the
        look-alike rate has since ruled out."""
        unique = self.stepper.scans_unique
        turned, self._unique = unique and not self._unique, unique
        if not turned:
            return kept
        if self._keep_pool and any(g.hypothesis.doubted for g in self._pool):
            graves = [g for g in self._pool if not g.hypothesis.doubted]
            self._pool.clear()
            self._pool.extend(graves)
        if not any(h.doubted for h, _ in kept):
            return kept
        clean = [c for c in kept if not c[0].doubted]
        if not clean:
            revived = self._revive(move)
            if revived:
                self.revived = True
                self.revivals += 1
                return revived
            for h, _ in kept:
                h.doubted = False
            return kept
        for h, _ in kept:
            if h.doubted:
                self.stepper.pruned["scan"] += 1
                self.dropped.append((h, "scan"))
        return clean

    def _revive(self, move: int, *, clean: bool = False) -> list[tuple[MapHypothesis, int]]:
        """Pruned hypotheses replayed up to ``move`` (inclusive), latest pruned first; empty
        when none survives. ``clean``: a group counts only when one of its survivors is
        unflagged at ``move``; groups that survive flagged go back to the pool (as pruned by
        ``move``), since a flagged hypothesis is no better explanation than the flagged live
        ones, and their scores, replayed alone (a lone hypothesis' known moves are not
        scored), do not compare with the live ones' (varied world, sweep seed index 8: a
        revived hypothesis holding an injected closure outranked the true one that way)."""
        flagged: list[MapHypothesis] = []
        found: list[tuple[MapHypothesis, int]] = []
        while self._pool and not found:
            start = self._pool[-1].move
            group: list[_Grave] = []
            while self._pool and self._pool[-1].move == start:
                group.append(self._pool.pop())
            for g in group:
                g.hypothesis.score = g.score - self._offset
                g.hypothesis.lineage = None  # a revived one is judged afresh, no reserve
            alive = sorted((g.hypothesis for g in group), key=lambda h: -h.score)
            kept: list[tuple[MapHypothesis, int]] = [(h, 0) for h in alive]
            for k in range(start + 1, move + 1):
                m = self._moves[k - self._first_move]
                kept, _ = self._next([h for h, _ in kept], m, record=False, bury=None)
                if not kept:
                    break
            if clean and all(h.flag is not None for h, _ in kept):
                flagged.extend(h for h, _ in kept)
            else:
                found = [(h, 1) for h, _ in kept]  # rank 1: the best's plan is forgotten
        self._pool.extend(_Grave(move, h, h.score + self._offset) for h in flagged)
        return found

    def _prune(
        self, ranked: list[tuple[MapHypothesis, int]], *, bury: int | None
    ) -> list[tuple[MapHypothesis, int]]:
        """Flags, ratio, bound (see the module docstring); what is dropped goes to the pool
        as pruned by move ``bury`` (``None``: not kept)."""
        pruned = self.stepper.pruned
        dropped: list[MapHypothesis] = []
        # A flag drops a hypothesis beside a clean one; a reserve lineage's clean hypothesis
        # does not count against an ordinary one (the reserve changes no other decision).
        beside = any(h.flag is None and h.lineage is None for h, _ in ranked)
        flagged = [h for h, _ in ranked if h.flag is not None and (beside or h.lineage is not None)]
        if len(flagged) == len(ranked):  # some interpretation must remain
            flagged = []
        if flagged:
            for h in flagged:
                pruned[h.flag] += 1
                dropped.append(h)
                self.dropped.append((h, h.flag))
            gone = {id(h) for h in flagged}
            ranked = [c for c in ranked if id(c[0]) not in gone]
        floor = ranked[0][0].score - self.log_ratio
        within = [c for c in ranked if c[0].score >= floor]
        kept = self._bounded(within)
        reserve = self._reserve(ranked, kept)
        keep = {id(h) for h, _ in kept} | {id(h) for h, _ in reserve}
        for h, _ in ranked:
            if id(h) not in keep:
                why = "ratio" if h.score < floor else "bound"
                pruned[why] += 1
                dropped.append(h)
                self.dropped.append((h, why))
        if bury is not None and self._keep_pool:
            # Worst first, so that the pool's bound drops the least likely of a step.
            dropped.sort(key=lambda h: h.score)
            self._pool.extend(_Grave(bury, h, h.score + self._offset) for h in dropped)
        return kept + reserve

    def _bounded(self, within: list[tuple[MapHypothesis, int]]) -> list[tuple[MapHypothesis, int]]:
        """The ``max_hypotheses`` of ``within`` (best first) that the bound keeps: the
        likeliest, or with ``diverse_bound`` the likeliest of each departure from the best
        first (see the module docstring, Bound), in rank order."""
        if len(within) <= self.bound:
            return within
        if not self.diverse:
            return within[: self.bound]
        best = within[0][0]
        seen: set[int] = set()
        first: list[int] = []
        for n, (h, _) in enumerate(within):
            left = divergence(h, best)
            if left not in seen:
                seen.add(left)
                first.append(n)
        chosen = set(first[: self.bound])
        for n in range(len(within)):
            if len(chosen) >= self.bound:
                break
            chosen.add(n)
        return [within[n] for n in sorted(chosen)]

    def _reserve(
        self, ranked: list[tuple[MapHypothesis, int]], kept: list[tuple[MapHypothesis, int]]
    ) -> list[tuple[MapHypothesis, int]]:
        """The reserve kept beside ``kept`` (see the module docstring), taken from ``ranked``
        (best first)."""
        if self.reserve_slots == 0 or not kept:
            return []
        best = kept[0][0]
        held = {h.lineage for h, _ in kept} - {None}
        self.restored += len(held)
        for h, _ in kept:  # kept on its merits: an ordinary hypothesis again
            h.lineage = None
        ids = {id(h) for h, _ in kept}
        limit = best.score - self.log_reserve
        rest = [c for c in ranked if id(c[0]) not in ids and c[0].score >= limit]
        out: list[tuple[MapHypothesis, int]] = []
        lineages: set[int] = set()
        for c in rest:  # the likeliest of each reserve lineage not kept on its merits
            lineage = c[0].lineage
            if lineage is not None and lineage not in held and lineage not in lineages:
                lineages.add(lineage)
                out.append(c)
        free = self.reserve_slots - len(out)
        if free > 0:
            # The kept ones' common ancestor: rivals departed from every kept one before it.
            shared = min((divergence(h, best) for h, _ in kept[1:]), default=len(best.arrivals))

            def departure(h: MapHypothesis) -> int:
                return max(divergence(h, k) for k, _ in kept)

            departures = [(departure(h), n) for n, (h, _) in enumerate(rest) if h.lineage is None]
            taken = {departure(h) for h, _ in out}
            for left, n in sorted(departures):  # the earliest first, one each
                if free == 0 or left >= shared:
                    break
                if left in taken:
                    continue
                taken.add(left)
                rest[n][0].lineage = self._lineages
                self._lineages += 1
                self.reserved += 1
                out.append(rest[n])
                free -= 1
        # Never more than the slots: new rivals fill free ones, a lineage keeps one each.
        out.sort(key=lambda c: -c[0].score)
        return out

    def _forget(self) -> None:
        """Drop the moves no pooled hypothesis needs for a replay."""
        if not self._keep_pool:
            return
        oldest = self._pool[0].move + 1 if self._pool else self._first_move + len(self._moves)
        if oldest > self._first_move:
            del self._moves[: oldest - self._first_move]
            self._first_move = oldest

    def stats(self) -> HypothesisStats:
        """The counts so far."""
        pruned = {k: int(self.stepper.pruned.get(k, 0)) for k in PRUNE_REASONS}
        return HypothesisStats(
            self.max_alive,
            self.stepper.forks,
            self.commits,
            pruned,
            self.revivals,
            self.reserved,
            self.restored,
        )


def divergence(a: MapHypothesis, b: MapHypothesis) -> int:
    """How many arrivals ``a`` and ``b`` share from the start: the index of the arrival at
    which they were forked apart (their common ancestor's arrival records are the same
    objects; a fork's later ones are its own), found by bisection."""
    lo, hi = 0, min(len(a.arrivals), len(b.arrivals))
    while lo < hi:
        mid = (lo + hi) // 2
        if a.arrivals[mid] is b.arrivals[mid]:
            lo = mid + 1
        else:
            hi = mid
    return lo


__all__ = ["PRUNE_REASONS", "HypothesisStats", "HypothesisTracker", "divergence"]
