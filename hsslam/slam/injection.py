"""False closures forced on the SLAM (``injection.false_closures``): does it notice them?

An experiment on the SLAM's decisions, not a fault of the robot: the records are what the
robot sensed; at chosen exploring arrivals the SLAM is made to take a wrong mapped node as
the match, and the run reports what became of each.

Which arrivals. After the best hypothesis' first loop closure, each injection comes ``g``
exploring arrivals (of the best hypothesis) after the previous one (or after that closure),
``g`` uniform in ``[min_gap, max_gap]`` from a generator of the run seed (:data:`SPAWN_KEY`).
An arrival where no live hypothesis has a wrong candidate puts it off to the next one.

Which node. In every live hypothesis that associates the arrival, the MLDA hypothesis
(node, alignment) that passed the deterministic layer and whose node MLDA did not keep (not
among those that passed the odometry and the scan tests) with the smallest odometry ``d2``:
the most plausible of the wrong matches, as a perceptual alias would be. Only what the robot
sensed marks it wrong (MLDA's own tests); ground truth checks it afterwards, in ``eval``.

What the SLAM does with it. The forced match goes to the back end like any closure: when the
chi-square rejects it there and then it is undone (detected after 0 arrivals,
``closure_chi2``) and the arrival is decided as MLDA decides it: the closure is tried on a
fork of the hypothesis, dropped on rejection, so that a rejected injection leaves no trace in
the graph (iSAM2's factor removal would leave a relinearised graph, and later decisions would
drift). Otherwise the hypothesis holds it, with nothing added to its score (a forced match is
no evidence), and the hypothesis it replaced goes to the tracker's revival pool as it was
before the move, as any pruned interpretation would (:attr:`HypothesisStepper.superseded`).
From then on the forced one lives or dies by the usual tests: a known move outside the gate,
a topology contradiction, non-planarity, the ratio to the other hypotheses, and where scans
are unique a known move whose scan fails or a far scan test that passes (``scan``); a flag
on every live hypothesis makes the tracker revive from the pool, and the replaced hypothesis,
replayed through the forced move without the force, takes over.

Accounting (:class:`InjectionStats`). An injection is **detected** when no live hypothesis
holds it any more: after how many arrivals, and by what (why the tracker dropped the last
hypotheses holding it: ``chi2`` a known move outside the gate, ``scan``, ``topology``,
``planarity``, ``ratio``, ``bound``, with ``revival`` when every live one was contradicted or
flagged and pruned ones were revived; or
``closure_chi2``, the back end's test of the closure itself); **undone** when the final best
hypothesis does not hold it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hsslam.associate import Alignment, Decision
from hsslam.config import InjectionConfig
from hsslam.slam.hypothesis import MapHypothesis

#: The injection schedule's spawn key under the run seed (apart from the simulator's streams).
SPAWN_KEY = 0xF1C


@dataclass
class Injection:
    """One forced false closure: at traversal ``step``, map node ``node`` forced in the best
    hypothesis that took it (``-1``: none held it); ``held`` whether any hypothesis kept it
    past the back end's chi-square; ``detected_after`` the arrivals until no live hypothesis
    held it (``None``: not detected), and ``by`` what."""

    step: int
    node: int
    held: bool = False
    detected_after: int | None = None
    by: str | None = None


@dataclass(frozen=True)
class InjectionStats:
    """What became of the injected false closures (see the module docstring); the lists are
    in injection order."""

    injected: int
    detected: int
    undone: int
    steps: tuple[int, ...]
    nodes: tuple[int, ...]
    arrivals_to_detect: tuple[int | None, ...]
    detected_by: tuple[str | None, ...]


def wrong_candidate(decision: Decision) -> tuple[int, Alignment] | None:
    """The most plausible match MLDA did not keep (see the module docstring), or ``None``."""
    kept = {h.node for h in (*decision.passing, *decision.scanned)}
    wrong = [h for h in decision.tested if h.node not in kept]
    if not wrong:
        return None
    best = min(wrong, key=lambda h: (h.d2 if h.d2 == h.d2 else np.inf, h.node))
    return best.node, best.alignment


class FalseClosureInjector:
    """Chooses the arrivals, forces the matches and keeps the account (module docstring)."""

    def __init__(self, config: InjectionConfig, seed: int | np.random.SeedSequence) -> None:
        self.config = config
        self.remaining = int(config.false_closures)
        entropy = seed.entropy if isinstance(seed, np.random.SeedSequence) else seed
        key = (
            (*seed.spawn_key, SPAWN_KEY)
            if isinstance(seed, np.random.SeedSequence)
            else (SPAWN_KEY,)
        )
        self.rng = np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=key))
        #: Exploring arrivals to the next injection; ``None`` until the first closure.
        self.countdown: int | None = None
        self.injections: list[Injection] = []
        self._target: int | None = None
        self._made: Injection | None = None

    # --- the facade's calls, around each traversal ------------------------------------------
    def before(self, step: int, exploring: bool) -> None:
        """Whether traversal ``step`` (an exploring arrival of the best hypothesis, or not) is
        the one to force."""
        self._target, self._made = None, None
        if self.remaining <= 0 or self.countdown is None or not exploring:
            return
        self.countdown -= 1
        if self.countdown <= 0:
            self._target = step

    def force(self, step: int, decision: Decision) -> tuple[int, Alignment] | None:
        """The wrong match to force on a hypothesis associating traversal ``step`` (the live
        pass only: a revived hypothesis replayed through it decides it as MLDA does)."""
        if step != self._target:
            return None
        return wrong_candidate(decision)

    def taken(self, h: MapHypothesis, step: int, node: int, held: bool) -> None:
        """Record that ``h`` was forced to match ``node`` at ``step`` and whether it kept the
        closure (``False``: the chi-square undid it at once)."""
        if self._made is None:
            self._made = Injection(step, node)
            self.injections.append(self._made)
        if held:
            h.injected = h.injected | {step}
            if not self._made.held:
                self._made.held, self._made.node = True, node

    def after(
        self,
        step: int,
        alive: Sequence[MapHypothesis],
        dropped: Sequence[tuple[MapHypothesis, str]],
        revived: bool,
    ) -> None:
        """After traversal ``step``: schedule (the first closure starts the countdown, an
        injection made restarts it) and detect (``dropped``: the hypotheses the tracker
        dropped at this step and why; ``revived``: every live one was contradicted and
        pruned ones were revived)."""
        best = alive[0]
        last = best.arrivals[-1] if best.arrivals else None
        if self.countdown is None and last is not None and last.outcome == "match":
            self.countdown = self._gap()
        made = self._made
        if made is not None:
            self.remaining -= 1
            self.countdown = self._gap()
            if not made.held:
                made.detected_after, made.by = 0, "closure_chi2"
        for inj in self.injections:
            if not inj.held or inj.detected_after is not None:
                continue
            if any(inj.step in h.injected for h in alive):
                continue
            inj.detected_after = step - inj.step
            why = sorted({reason for h, reason in dropped if inj.step in h.injected})
            inj.by = "+".join(["revival", *why] if revived else why) or "unknown"

    def _gap(self) -> int:
        return int(self.rng.integers(self.config.min_gap, self.config.max_gap + 1))

    def stats(self, best: MapHypothesis) -> InjectionStats:
        """The account so far, ``best`` the final best hypothesis."""
        inj = self.injections
        return InjectionStats(
            injected=len(inj),
            detected=sum(i.detected_after is not None for i in inj),
            undone=sum(i.step not in best.injected for i in inj),
            steps=tuple(i.step for i in inj),
            nodes=tuple(i.node for i in inj),
            arrivals_to_detect=tuple(i.detected_after for i in inj),
            detected_by=tuple(i.by for i in inj),
        )


__all__ = ["SPAWN_KEY", "FalseClosureInjector", "Injection", "InjectionStats", "wrong_candidate"]
