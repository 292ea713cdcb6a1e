"""Run a strategy with perfect data association from the ground-truth GVG.

This isolates the navigation from odometry and association: the figures it gives (open nodes
against mapped nodes, the paper's Fig. 11, and the travel length) belong to the strategy
alone, and a SLAM run with correct associations must reproduce its traversal sequence.

The belief is fed as a perfect SLAM would: a map node's frame is the world frame, its slots
are the GVG node's slots (same counter-clockwise order, so slot indices agree), and an
arrival through an unexplored edge is linked to the map node of the true GVG node (created on
the first visit). Edge lengths are the GVG polyline lengths.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from hsslam.explore.belief import ExploreError, MapBelief
from hsslam.explore.strategies import Strategy, make_strategy
from hsslam.gvg.graph import GVG


@dataclass(frozen=True)
class OracleResult:
    """What an oracle exploration did.

    Attributes
    ----------
    strategy
        Registry name of the strategy.
    traversals
        Every move in order as ``(gvg node, slot)`` left through.
    through_unexplored
        For each move, whether the edge was unexplored in the belief when driven.
    open_after_new
        Number of open map nodes right after each newly mapped node (the paper's Fig. 11;
        entry ``i`` is for ``i + 2`` mapped nodes, the start node being the first).
    max_open
        The most open nodes at any time (including right after the start node).
    travel_length_m
        Sum of the GVG lengths of all edges driven (metres).
    mapped_nodes, gvg_nodes
        Map nodes at the end, GVG nodes.
    map_equal
        True when every map node is closed and, under the oracle's correspondence, every
        slot of every GVG node leads to the same (node, slot) in the belief as in the GVG:
        the topology, with multiplicities, self-loops and slot order, is the truth's.
    belief
        The final belief (map node ``i`` is GVG node ``gvg_of[i]``).
    gvg_of
        Map node id -> GVG node id.
    """

    strategy: str
    traversals: tuple[tuple[int, int], ...]
    through_unexplored: tuple[bool, ...]
    open_after_new: tuple[int, ...]
    max_open: int
    travel_length_m: float
    mapped_nodes: int
    gvg_nodes: int
    map_equal: bool
    belief: MapBelief = field(repr=False, compare=False)
    gvg_of: Mapping[int, int] = field(repr=False, compare=False)

    @property
    def travel_km(self) -> float:
        """Travel length in kilometres."""
        return self.travel_length_m / 1000.0


def explore_oracle(
    gvg: GVG,
    strategy: str | Strategy,
    start_node: int = 0,
    *,
    max_moves: int | None = None,
    length_noise: float = 0.0,
    seed: int | np.random.Generator | None = 0,
) -> OracleResult:
    """Explore ``gvg`` with ``strategy`` under perfect data association.

    Parameters
    ----------
    gvg
        The ground-truth world graph.
    strategy
        A registry name or a fresh strategy instance.
    start_node
        GVG node id where the robot starts.
    max_moves
        Safety bound on the number of moves (default: generous for any correct strategy);
        exceeding it raises :class:`ExploreError`.
    length_noise
        Relative standard deviation (>= 0, below 0.2) of the belief's edge lengths against
        the true ones: one factor ``1 + length_noise * N(0, 1)`` per GVG edge, in edge order.
    seed
        Seed or generator of those draws.
    """
    strat = make_strategy(strategy) if isinstance(strategy, str) else strategy
    gvg.node(start_node)  # validates the id
    n_edges = len(gvg.edges)
    if not (isinstance(length_noise, int | float) and 0.0 <= length_noise < 0.2):
        raise ExploreError(f"oracle: length_noise must be in [0, 0.2), got {length_noise!r}")
    # Below 0.2 a factor is negative only past 5 sigma; the clip keeps every length > 0.
    draws = np.random.default_rng(seed).standard_normal(n_edges)
    factor = {
        (e.u, e.v, e.key): max(1.0 + length_noise * z, 0.01)
        for e, z in zip(gvg.edges, draws, strict=True)
    }
    limit = max_moves if max_moves is not None else 4 * n_edges + 2 * len(gvg) ** 2 + 10

    belief = MapBelief()
    to_map: dict[int, int] = {}
    to_gvg: dict[int, int] = {}

    def map_node(g: int) -> int:
        node = gvg.node(g)
        m = belief.add_node(node.edge_angles, node.type)
        to_map[g], to_gvg[m] = m, g
        return m

    at = map_node(start_node)
    arrived_via: int | None = None
    traversals: list[tuple[int, int]] = []
    unexplored: list[bool] = []
    open_after_new: list[int] = []
    max_open = belief.n_open()
    travel = 0.0
    while (slot := strat.next_move(belief, at, arrived_via)) is not None:
        if len(traversals) >= limit:
            raise ExploreError(f"oracle: {strat.name} exceeded {limit} moves without finishing")
        g_at = to_gvg[at]
        known = belief.neighbour(at, slot)  # validates the move against the belief
        _, arrival = gvg.follow(g_at, slot)
        length = gvg.edge(arrival.edge).length
        traversals.append((g_at, slot))
        unexplored.append(known is None)
        travel += length
        if known is None:
            is_new = arrival.node not in to_map
            nxt = map_node(arrival.node) if is_new else to_map[arrival.node]
            belief.link(at, slot, nxt, arrival.index, length * factor[arrival.edge])
            if is_new:
                open_after_new.append(belief.n_open())
        else:
            nxt = known[0]
            if (to_gvg[nxt], known[1]) != (arrival.node, arrival.index):
                raise ExploreError(
                    f"oracle: belief says slot {slot} of GVG node {g_at} leads to GVG node "
                    f"{to_gvg[nxt]} slot {known[1]}, the GVG says {arrival.node} slot "
                    f"{arrival.index}"
                )
        max_open = max(max_open, belief.n_open())
        at, arrived_via = nxt, arrival.index
    return OracleResult(
        strategy=strat.name,
        traversals=tuple(traversals),
        through_unexplored=tuple(unexplored),
        open_after_new=tuple(open_after_new),
        max_open=max_open,
        travel_length_m=travel,
        mapped_nodes=len(belief),
        gvg_nodes=len(gvg),
        map_equal=_equal_to_truth(gvg, belief, to_map),
        belief=belief,
        gvg_of=MappingProxyType(to_gvg),
    )


def _equal_to_truth(gvg: GVG, belief: MapBelief, to_map: dict[int, int]) -> bool:
    """Every GVG node mapped and closed, and every slot leads where the GVG's does."""
    if len(belief) != len(gvg) or belief.n_open() or set(to_map) != set(gvg.node_ids):
        return False
    for g in gvg.node_ids:
        for s in gvg.node(g).slots:
            _, arrival = gvg.follow(g, s.index)
            if belief.neighbour(to_map[g], s.index) != (to_map[arrival.node], arrival.index):
                return False
    return True
