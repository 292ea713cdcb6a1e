"""Exploration over the SLAM's map belief: the belief itself, RNNA and DFS, and an oracle run.

- :class:`MapBelief`: the topological map (nodes, CCW slots, links, open nodes, planning).
- :class:`RNNA` (and :class:`RNNAPaper`, :class:`RNNACompact`), :class:`DFS` (and
  :class:`DFSNearest`) behind the :class:`Strategy` protocol, by name through
  :data:`STRATEGIES` / :func:`make_strategy`.
- :func:`explore_oracle`: a strategy run with perfect data association from a GVG.

The oracle (:mod:`~hsslam.explore.oracle`) and the synthetic GVGs
(:mod:`~hsslam.explore.synthetic`) are ground-truth harnesses: they are the only modules here
that may import :mod:`hsslam.gvg`. The oracle's names are loaded on first access, so that
importing this package (as the SLAM does, for the belief and the strategies) does not import
the ground-truth GVG.
"""

from typing import Any

from hsslam.explore.belief import BeliefEdge, ExploreError, MapBelief, SlotLink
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

_LAZY = {"OracleResult", "explore_oracle"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from hsslam.explore import oracle

        return getattr(oracle, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
