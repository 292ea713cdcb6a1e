"""Records shared across layers: plain values with no behaviour beyond validation.

This module sits at the bottom of the import layers (see ``tests/test_layers.py``): it
imports nothing from hsslam, so every layer may use it. A record lives here when modules of
different layers exchange it and its natural owner sits above one of them:

- :class:`NodeType`: the kind of a GVG node. The ground-truth extractor (``hsslam.gvg``)
  assigns it, and the SLAM's map belief (``hsslam.explore``) stores it per map node; the
  belief must not depend on the ground-truth package for it.
- :class:`Arrival`: what the SLAM decided when the robot reached a node. The SLAM makes it,
  and the ground-truth metrics (``hsslam.eval.metrics``) score it; the SLAM must not import
  the metrics for it.

Both stay importable from their old homes (``hsslam.gvg.graph.NodeType``,
``hsslam.eval.metrics.Arrival``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum


class NodeType(StrEnum):
    """Kind of GVG node."""

    MEET = "meet"
    BOUNDARY = "boundary"


@dataclass(frozen=True)
class Arrival:
    """One arrival at a node, as the SLAM decided it.

    ``outcome`` is ``new``, ``match``, ``known`` (a move along a known edge) or ``ambiguous``;
    ``map_node`` is the map node the robot was put at, after any deferred decision;
    ``candidates`` how many hypotheses passed each MLDA layer."""

    step: int
    through_unexplored: bool
    outcome: str
    map_node: int
    candidates: dict[str, int] = field(default_factory=dict)
