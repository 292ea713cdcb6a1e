"""The live map hypotheses: advance each by a traversal, prune, bound, commit.

After every traversal the hypotheses are ranked by score (best first; ties keep their order,
so runs are deterministic) and pruned, in this order:

1. **flags**: a hypothesis whose latest step put a known move outside the odometry gate
   (``chi2``) or made its map non-planar (``planarity``) is dropped when an unflagged one is
   alive (a lone flagged one is kept: some interpretation must remain);
2. **ratio**: those less likely than the best by more than ``hypothesis_ratio``;
3. **bound**: all but the ``max_hypotheses`` best.

Hypotheses contradicted by topology (a known edge that ends at a node of another degree) and
closures the chi-square rejects never get here (:mod:`hsslam.slam.stepper`). When one
hypothesis is left after several were alive, the data association is **committed**: its score
goes back to 0. The exploration plans on the best hypothesis; when the best is no longer a
descendant of the previous best, its strategy forgets its plan (it was made for a map the
robot did not follow).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hsslam.config import SLAMConfig
from hsslam.robot.records import Traversal
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.records import SLAMError
from hsslam.slam.stepper import HypothesisStepper

PRUNE_REASONS = ("chi2", "topology", "planarity", "ratio", "bound")


@dataclass(frozen=True)
class HypothesisStats:
    """What the multi-hypothesis association did in a run."""

    max_alive: int
    forks: int
    commits: int
    pruned: dict[str, int] = field(default_factory=dict)


class HypothesisTracker:
    """The set of live map hypotheses, best first."""

    def __init__(self, config: SLAMConfig, stepper: HypothesisStepper, first: MapHypothesis):
        self.stepper = stepper
        self.log_ratio = math.log(config.association.hypothesis_ratio)
        self.bound = config.association.max_hypotheses
        self.alive = [first]
        self.max_alive = 1
        self.commits = 0

    @property
    def best(self) -> MapHypothesis:
        """The likeliest hypothesis (the one the exploration plans on)."""
        return self.alive[0]

    def step(
        self, t: Traversal, odo: np.ndarray, cov: np.ndarray, log_edge: float | None = None
    ) -> None:
        """Advance every hypothesis by ``t`` (``log_edge``: the edge prior's density of its
        odometry, for new places), then rank and prune."""
        several = len(self.alive) > 1
        children: list[tuple[MapHypothesis, int]] = []
        for rank, h in enumerate(self.alive):
            h.flag = None
            kids = self.stepper.advance(
                h, t, odo, cov, several=several, record=rank == 0, log_edge=log_edge
            )
            children.extend((child, rank) for child in kids)
        if not children:
            raise SLAMError(
                f"traversal {t.step}: every map hypothesis was contradicted by this arrival"
            )
        children.sort(key=lambda c: -c[0].score)
        kept = self._prune(children)
        if kept[0][1] != 0:
            kept[0][0].strategy.reset()
        self.alive = [h for h, _ in kept]
        self.max_alive = max(self.max_alive, len(self.alive))
        if len(self.alive) == 1:
            self.commits += int(several or len(children) > 1)
            self.alive[0].score = 0.0

    def _prune(self, ranked: list[tuple[MapHypothesis, int]]) -> list[tuple[MapHypothesis, int]]:
        pruned = self.stepper.pruned
        clean = [c for c in ranked if c[0].flag is None]
        if clean and len(clean) < len(ranked):
            for h, _ in ranked:
                if h.flag is not None:
                    pruned[h.flag] += 1
            ranked = clean
        floor = ranked[0][0].score - self.log_ratio
        kept = [c for c in ranked if c[0].score >= floor]
        pruned["ratio"] += len(ranked) - len(kept)
        pruned["bound"] += max(0, len(kept) - self.bound)
        return kept[: self.bound]

    def stats(self) -> HypothesisStats:
        """The counts so far."""
        pruned = {k: int(self.stepper.pruned.get(k, 0)) for k in PRUNE_REASONS}
        return HypothesisStats(self.max_alive, self.stepper.forks, self.commits, pruned)


__all__ = ["PRUNE_REASONS", "HypothesisStats", "HypothesisTracker"]
