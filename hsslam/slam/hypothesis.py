"""A map hypothesis: one interpretation of the data, as a value that forks cheaply.

It holds everything that depends on how past arrivals were associated: the topological map
(:class:`~hsslam.explore.MapBelief`), the node signatures, the pose graph and its factor
ledger, where the robot is, the exploration strategy's state, the arrivals as this
interpretation decided them, and its score. Everything that does not depend on it (the
odometry model and its calibration, the look-alike rate of places, timings) lives in the
facade and is shared.

Fork cost. :meth:`MapHypothesis.fork` copies the belief's node records, the signature and
ledger containers (their items are immutable and shared), the per-arrival lists, and the
pose graph through iSAM2's copy constructor (a copy of the Bayes tree, no re-elimination):
linear in the map size with small constants (``benchmarks/bench_slam.py`` prints it).

Score. ``score`` is the log-likelihood of all data under this interpretation up to a constant
shared by all live hypotheses (the prediction-error decomposition): each traversal adds the
log density of its odometry innovation ``log N(e; 0, S)`` when it ends at a mapped node, or the
log density of an unmapped place (:mod:`hsslam.associate.novelty`) when it creates a node.
Only differences between live hypotheses mean anything, so a lone hypothesis is reset to 0.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np

from hsslam.associate import Decision, NodeSignature
from hsslam.associate.records import NO_SLOT
from hsslam.backend import PoseGraph, PoseGraphConfig
from hsslam.explore import MapBelief
from hsslam.explore.strategies import Strategy
from hsslam.records import Arrival
from hsslam.slam.records import FactorEntry, Visit


@dataclass
class HypothesisCounts:
    """What one interpretation did: closures undone by the chi-square test, and hypotheses
    that passed every layer and that the new-place test removed."""

    rejected_closures: int = 0
    new_place_rejections: int = 0


@dataclass
class MapHypothesis:
    """One interpretation of the data (see the module docstring)."""

    graph: PoseGraph
    strategy: Strategy
    belief: MapBelief = field(default_factory=MapBelief)
    signatures: dict[int, NodeSignature] = field(default_factory=dict)
    factors: list[FactorEntry] = field(default_factory=list)
    visit: Visit | None = None
    arrived_via: int | None = None
    arrivals: list[Arrival] = field(default_factory=list)
    visits: list[Visit] = field(default_factory=list)
    open_after_new: list[int] = field(default_factory=list)
    counts: HypothesisCounts = field(default_factory=HypothesisCounts)
    score: float = 0.0
    #: Why the latest step made this interpretation doubtful ("chi2", "scan" or
    #: "planarity"); a flagged hypothesis is dropped whenever an unflagged one is alive.
    flag: str | None = None
    last_decision: Decision | None = None
    #: Steps of the injected false closures this interpretation holds
    #: (:mod:`hsslam.slam.injection`; empty without injection).
    injected: frozenset[int] = frozenset()
    #: Whether this interpretation took "a new place" beside a match whose scan passed while
    #: the look-alike rate was in doubt (neither a look-alike seen nor scans shown unique):
    #: once scans are shown unique, such a place was the mapped one, and the tracker drops
    #: it (:meth:`hsslam.slam.tracker.HypothesisTracker.step`).
    doubted: bool = False
    #: Map nodes made as new places that look like another mapped node: node -> (that node,
    #: its slot for each of this node's slots). Where the world repeats, the place reached
    #: from such a node may look like the other's neighbour (a continuation, scored by
    #: :class:`~hsslam.associate.novelty.RepeatModel`).
    alias: dict[int, tuple[int, tuple[int, ...]]] = field(default_factory=dict)
    #: The reserve lineage this interpretation belongs to, or None: the tracker keeps its
    #: likeliest beyond the ratio and the bound, as a rival of a decision that every kept
    #: hypothesis shares (:mod:`hsslam.slam.tracker`, Reserve).
    lineage: int | None = None
    #: The coincidence terms charged so far (``association.exclusion``): a pair of map
    #: nodes -> ``log(1 - P(they stand on one place))`` under the posterior of the step that
    #: last re-evaluated it (:func:`~hsslam.associate.novelty.coincidence_terms`).
    exclusion: dict[tuple[int, int], float] = field(default_factory=dict)
    #: The edge-frame odometry and its covariance of the latest drive out of each (node,
    #: slot) (``association.repeat_odometry``): what a copy of that edge is predicted by.
    edge_shapes: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: Unexplored slots not seen at the latest visits (``association.degree_errors``):
    #: (node, slot) -> visits in a row (:meth:`~hsslam.slam.stepper.HypothesisStepper.
    #: _settle_branches` drops a slot at two).
    unseen: dict[tuple[int, int], int] = field(default_factory=dict)

    @classmethod
    def empty(cls, graph_config: PoseGraphConfig, strategy: Strategy) -> MapHypothesis:
        """A hypothesis with nothing mapped yet."""
        return cls(PoseGraph(graph_config), strategy)

    def fork(self) -> MapHypothesis:
        """An independent copy (see the module docstring for what it costs)."""
        return MapHypothesis(
            graph=self.graph.fork(),
            strategy=copy.deepcopy(self.strategy),
            belief=self.belief.copy(),
            signatures=dict(self.signatures),
            factors=list(self.factors),
            visit=self.visit,
            arrived_via=self.arrived_via,
            arrivals=list(self.arrivals),
            visits=list(self.visits),
            open_after_new=list(self.open_after_new),
            counts=copy.copy(self.counts),
            score=self.score,
            flag=self.flag,
            last_decision=self.last_decision,
            injected=self.injected,
            doubted=self.doubted,
            alias=dict(self.alias),
            lineage=self.lineage,
            exclusion=dict(self.exclusion),
            edge_shapes=dict(self.edge_shapes),
            unseen=dict(self.unseen),
        )

    def reslot(self, node: int, slot_angles: np.ndarray, old_to_new: dict[int, int]) -> None:
        """Give map node ``node`` new slots (``slot_angles``, counter-clockwise, node frame),
        each old slot kept going to ``old_to_new[slot]`` (see
        :meth:`~hsslam.explore.MapBelief.reslot`); everything that names its slots follows:
        the signature, the robot's visit when it is there, the edge shapes and the unseen
        counts. A look-alike note (:attr:`alias`) naming the node is dropped."""
        self.belief.reslot(node, slot_angles, old_to_new)
        sig = self.signatures[node]
        self.signatures[node] = NodeSignature(np.asarray(slot_angles), sig.node_type, sig.scan)
        self.alias = {n: a for n, a in self.alias.items() if n != node and a[0] != node}

        def moved(key: tuple[int, int]) -> tuple[int, int] | None:
            n, slot = key
            if n != node:
                return key
            return (n, old_to_new[slot]) if slot in old_to_new else None

        self.edge_shapes = {k2: v for k, v in self.edge_shapes.items() if (k2 := moved(k))}
        self.unseen = {k2: v for k, v in self.unseen.items() if (k2 := moved(k))}

        def renumbered(v: Visit) -> Visit:
            # (A slot dropped since that visit: NO_SLOT there.)
            if v.node != node:
                return v
            return replace(v, slot_of=tuple(old_to_new.get(s, NO_SLOT) for s in v.slot_of))

        self.visits = [renumbered(v) for v in self.visits]
        if self.visit is not None and self.visit.node == node:
            self.visit = renumbered(self.visit)
            if self.arrived_via is not None:
                self.arrived_via = old_to_new[self.arrived_via]

    def arrive(self, arrival: Arrival, visit: Visit, arrival_index: int) -> None:
        """Record an arrival and put the robot at ``visit``."""
        self.arrivals.append(arrival)
        self.visit = visit
        self.arrived_via = visit.slot_of[arrival_index]
        self.visits.append(visit)


__all__ = ["HypothesisCounts", "MapHypothesis"]
