"""Deferred decisions: keep the hypotheses of an ambiguous arrival alive until evidence
separates them.

A :class:`HypothesisSet` belongs to one *provisional* map node ``P`` (created as if new when
MLDA returned ``"ambiguous"``). Its hypotheses are "``P`` is new" and "``P`` is node ``c`` under
alignment ``a``" for each hypothesis that passed MLDA. Each carries a log-likelihood score:

- a match hypothesis starts at ``-d2 / 2`` of its odometry test (the Gaussian log-likelihood up
  to the normalising term, which the caller may add with
  :func:`~hsslam.associate.odometry.gaussian_log_likelihood`);
- the new-node hypothesis starts at ``-chi2.isf(gamma_o, 3) / 2``: it is scored as a match at
  the edge of the gate, the usual "new target" density of multi-hypothesis tracking expressed in
  the gate's units, so that a match well inside the gate beats it and one at the edge does not.

Later traversals add evidence with :meth:`HypothesisSet.update`: a mapping from hypothesis key
(``None`` for new, else ``(node, slot_of)``) to a log-likelihood increment (``-d2 / 2`` of an
odometry test the hypothesis predicts, ``log p_scan``, or ``-inf`` when the hypothesis predicts
something the robot did not see, e.g. a node of another degree). Hypotheses not in the mapping
get ``default`` (0: the evidence does not bear on them). A hypothesis at ``-inf`` is dropped.
:meth:`HypothesisSet.decision` names the winner once the best score exceeds the runner-up by
``log(ratio)`` (a likelihood ratio, default 100) or is the only one left.

Where the evidence comes from (the pipeline's part). Under "``P`` is ``c`` with alignment
``a``", ``P``'s slot ``s`` is ``c``'s slot ``a.slot_of[s]``. When the robot, exploring ``P`` as
if new (RNNA does this at once: it drives every unexplored edge of ``P`` and back), leaves ``P``
through ``s`` and ``c``'s slot is already explored towards node ``n`` through slot ``t``, the
hypothesis predicts the arrival: node ``n``, entered through ``t``. Its increment is ``-inf`` if
the deterministic test of the arrival against ``n`` (entry slot ``t``) fails, else ``-d2 / 2``
of the odometry test of the traversal from ``c`` to ``n`` (using ``c``'s estimate) plus ``log
p_scan``. The new-node hypothesis predicts an unknown node, scored as before. Each edge of the
ambiguous node that the true match had explored is an independent check, so in a grid with
edges between 100 m and 300 m long and 20 % odometry noise a wrong hypothesis is usually
eliminated within one or two traversals. On a decision the pipeline merges ``P`` into ``c``
(a between factor with the alignment's relative rotation, then the belief's slot map), or keeps
``P`` as new. Until then ``P``'s neighbours' arrivals are associated with the union of the
candidates predicted by the surviving hypotheses.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from scipy.stats import chi2

from hsslam.associate.records import Alignment, AssociationError, Hypothesis

#: Key of a hypothesis: ``None`` for "the provisional node is new", else ``(node, slot_of)``.
HypothesisKey = tuple[int, tuple[int, ...]] | None


@dataclass(frozen=True)
class Track:
    """One hypothesis about a provisional node, with its accumulated score.

    ``node`` and ``alignment`` are ``None`` for the new-node hypothesis; ``log_likelihood``
    is the accumulated score (natural log); ``updates`` counts the evidence it received.
    """

    node: int | None
    alignment: Alignment | None
    log_likelihood: float
    updates: int = 0

    @property
    def key(self) -> HypothesisKey:
        """``None`` for new, else ``(node, alignment.slot_of)``."""
        if self.node is None or self.alignment is None:
            return None
        return (self.node, self.alignment.slot_of)


class HypothesisSet:
    """The competing hypotheses of one provisional node.

    Parameters
    ----------
    provisional
        The provisional map node's id.
    passing
        MLDA's passing hypotheses for the ambiguous arrival.
    gamma_o
        The odometry threshold MLDA used (sets the new-node hypothesis' initial score).
    ratio
        Likelihood ratio of the best over the runner-up needed to decide (> 1).
    include_new
        Keep a "new node" hypothesis (the paper's rule would drop it: a pass means a match).
    """

    def __init__(
        self,
        provisional: int,
        passing: Iterable[Hypothesis],
        gamma_o: float,
        ratio: float = 100.0,
        include_new: bool = True,
    ) -> None:
        if not (math.isfinite(ratio) and ratio > 1.0):
            raise AssociationError(f"ratio: must be finite and > 1, got {ratio!r}")
        if not 0.0 < gamma_o < 1.0:
            raise AssociationError(f"gamma_o: must be in (0, 1), got {gamma_o!r}")
        self.provisional = provisional
        self.log_ratio = math.log(ratio)
        self.new_score = -0.5 * float(chi2.isf(gamma_o, 3))
        tracks = [Track(h.node, h.alignment, -0.5 * h.d2) for h in passing]
        if include_new:
            tracks.append(Track(None, None, self.new_score))
        if len({t.key for t in tracks}) != len(tracks):
            raise AssociationError("passing: two hypotheses with the same node and alignment")
        self._tracks = {t.key: t for t in tracks}

    @property
    def tracks(self) -> tuple[Track, ...]:
        """Surviving hypotheses, best first."""
        return tuple(sorted(self._tracks.values(), key=lambda t: -t.log_likelihood))

    def update(
        self, evidence: Mapping[HypothesisKey, float], default: float = 0.0
    ) -> tuple[Track, ...]:
        """Add log-likelihood increments; drop hypotheses that reach ``-inf``.

        Keys not among the surviving hypotheses raise AssociationError (a typo would otherwise
        silently favour the others).
        """
        unknown = [k for k in evidence if k not in self._tracks]
        if unknown:
            raise AssociationError(f"evidence: unknown hypotheses {unknown}")
        for key, track in list(self._tracks.items()):
            inc = float(evidence.get(key, default))
            if math.isnan(inc):
                raise AssociationError(f"evidence: NaN increment for hypothesis {key}")
            score = track.log_likelihood + inc
            if score == -math.inf:
                del self._tracks[key]
            else:
                self._tracks[key] = Track(track.node, track.alignment, score, track.updates + 1)
        return self.tracks

    def decision(self) -> Track | None:
        """The winning hypothesis, or ``None`` while undecided (or if none survives)."""
        ranked = self.tracks
        if not ranked:
            return None
        if len(ranked) == 1:
            return ranked[0]
        if ranked[0].log_likelihood - ranked[1].log_likelihood >= self.log_ratio:
            return ranked[0]
        return None

    def new_evidence(self) -> float:
        """The increment for the new-node hypothesis when it predicts an unknown node."""
        return self.new_score
