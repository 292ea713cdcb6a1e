"""Exploration over the SLAM's map belief: the belief itself, RNNA and DFS, and an oracle run.

- :class:`MapBelief`: the topological map (nodes, CCW slots, links, open nodes, planning).
- :class:`RNNA` (and :class:`RNNAPaper`, :class:`RNNACompact`), :class:`DFS` (and
  :class:`DFSNearest`) behind the :class:`Strategy` protocol, by name through
  :data:`STRATEGIES` / :func:`make_strategy`.
- :func:`explore_oracle`: a strategy run with perfect data association from a GVG.
"""

from hsslam.explore.belief import BeliefEdge, ExploreError, MapBelief, SlotLink
from hsslam.explore.oracle import OracleResult, explore_oracle
from hsslam.explore.strategies import (
    DFS,
    RNNA,
    STRATEGIES,
    DFSNearest,
    RNNACompact,
    RNNAPaper,
    Strategy,
    make_strategy,
)

__all__ = [
    "DFS",
    "RNNA",
    "STRATEGIES",
    "BeliefEdge",
    "DFSNearest",
    "ExploreError",
    "MapBelief",
    "OracleResult",
    "RNNACompact",
    "RNNAPaper",
    "SlotLink",
    "Strategy",
    "explore_oracle",
    "make_strategy",
]
