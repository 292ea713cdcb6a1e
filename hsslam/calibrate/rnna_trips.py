"""Round trips from the simulator: an RNNA-like visit of a few nodes of a world's GVG.

At each visited node every edge is driven to its neighbour and straight back (two
:class:`~hsslam.robot.records.Traversal` records, each starting with its turn in place: the
second one's is the reversal), then the robot moves on through one edge to the next node of a
breadth-first order. The move-on traversals are not round trips and are not returned.
"""

from __future__ import annotations

from hsslam.calibrate.roundtrip import RoundTrip
from hsslam.robot.simulator import Simulator


def _index_of(sim: Simulator, gvg_slot: int) -> int:
    degree = sim.observe().degree
    return next(i for i in range(degree) if sim.gvg_slot(i) == gvg_slot)


def rnna_round_trips(sim: Simulator, max_round_trips: int) -> list[RoundTrip]:
    """Drive round trips of every edge of successive nodes until ``max_round_trips``."""
    trips: list[RoundTrip] = []
    visited: set[int] = set()
    while len(trips) < max_round_trips:
        node = sim.node
        visited.add(node)
        for gvg_slot in range(sim.observe().degree):
            if len(trips) >= max_round_trips:
                break
            out = sim.traverse(_index_of(sim, gvg_slot))
            back = sim.traverse(out.arrival.arrival_index)
            trips.append(RoundTrip(forward=out.encoders, backward=back.encoders))
        # Move on to an unvisited neighbour if there is one, else through the first edge.
        moved = False
        for gvg_slot in range(sim.observe().degree):
            out = sim.traverse(_index_of(sim, gvg_slot))
            if sim.node not in visited:
                moved = True
                break
            sim.traverse(out.arrival.arrival_index)
        if not moved:
            sim.traverse(_index_of(sim, 0))
    return trips
