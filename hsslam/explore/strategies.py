"""Exploration strategies over the map belief: RNNA (the paper's) and DFS (its baseline).

A strategy is asked, at every arrival, which slot of the current map node to leave through.
The caller drives the edge, runs data association on the arrival when the edge was
unexplored, **links the edge in the belief**, and only then asks for the next move. A
strategy never sees ground truth; it reads the belief and keeps a little state of its own (a
pending come-back, a planned path, the DFS stack).

Choices made here (deterministic throughout; no random draws):

- Among several unexplored slots a strategy takes the **lowest counter-clockwise index**.
- Travel to another node follows the shortest known path by odometric length. A planned
  path is kept while the belief is unchanged and planned again when it changed under it (a
  merge, an undone closure, a node that became open).
- **Which open node** (the default ``rnna``): the closest one, where path lengths **equal
  within a tolerance** count as tied and ties go to the **oldest** open node (lowest id =
  mapped first), so that the order is breadth-first and the open set stays on the frontier
  of the explored region. The paper's literal rule (``rnna_paper``: the closest, exact ties
  to the lowest id) leaves the choice between two equally far nodes to the last bits of two
  sums of odometric lengths, which never tie exactly: the closed region then snakes and a
  trail of open nodes grows behind it (oracle on the default world: 31-43 open nodes with
  exact GVG lengths, 35-60 with 2-5 % length noise; on a 15 x 16 lattice of 250 m blocks 16
  with exact ties, 60-67 with 2 % noise). The tolerance is a quarter of the **median known
  edge length** (:data:`TIE_TOLERANCE`), a scale the map itself gives: well above the
  odometric noise of a short path (2 % per 260 m edge: 7 m per edge, 23 m between two
  10-edge paths, against 65 m), and below half the smallest real difference between two
  routes through a street grid (one short block, 80-145 m on the default world), so it
  merges only lengths that are the same up to noise. With it the choice is the same at 0,
  2 and 5 % noise (default world seeds 0-2: 27, 21, 21 open nodes, travel within 3 % of
  the paper's rule's; the lattice: 16). Larger tolerances (0.5-2 edges) merge genuinely different
  distances and gave erratic figures (18-40); a pure breadth-first order (oldest open
  node, whatever its distance) gives 22, 19, 19 at 1.5 times the travel.
- **RNNA** always comes back through an edge it has just explored, even when the arrival was
  matched to an existing node and even when no open node remains afterwards: the
  forward-and-backward pair is what the PC-method calibrates on. It stops (None) at the first
  call after that come-back when no node is open.
- **DFS** is classical depth-first on the robot's route: it keeps the stack of (node, slot) it
  left through unexplored edges and backtracks by driving those edges back, popping until it
  reaches a node with an unexplored slot. It stops as soon as no node is open (it does not
  drive home). If the belief changes so that the stack no longer matches it, or with
  ``backtrack="nearest"``, it goes to the closest open node instead.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal, Protocol, runtime_checkable

from hsslam.explore.belief import ExploreError, MapBelief


@runtime_checkable
class Strategy(Protocol):
    """Picks the slot of the current map node to traverse next."""

    name: ClassVar[str]

    def next_move(self, belief: MapBelief, at: int, arrived_via: int | None) -> int | None:
        """The slot of map node ``at`` to leave through, or None when exploration is done.

        Parameters
        ----------
        belief
            The SLAM's map, with the edge just driven already linked.
        at
            The map node the robot is at.
        arrived_via
            The slot of ``at`` through which the robot arrived (None at the start).
        """
        ...

    def reset(self) -> None:
        """Forget all state (a new exploration)."""
        ...


def _check_arrival(belief: MapBelief, at: int, arrived_via: int | None) -> None:
    if at not in belief:
        raise ExploreError(f"explore: the robot is at unknown map node {at!r}")
    if arrived_via is not None:
        belief.neighbour(at, arrived_via)  # validates the slot index


TIE_TOLERANCE = 0.25
"""Default tie tolerance of :class:`RNNA`, as a fraction of the median known edge length:
path lengths closer than this count as equal (see the module docstring)."""


class _Planner:
    """A shortest known path to the closest open node, handed out one move at a time.

    The plan is kept while the belief is unchanged (driving known edges does not change it)
    and the robot is where the plan says; otherwise it is planned again, so a merge, an
    undone closure or a node that became open elsewhere is taken into account.
    """

    def __init__(self) -> None:
        self.plan: list[tuple[int, int]] = []
        self._version = -1
        self.replans = 0

    def clear(self) -> None:
        self.plan = []

    def next_slot(
        self,
        belief: MapBelief,
        at: int,
        who: str,
        slack: float = 1.0,
        tie_tolerance: float = 0.0,
    ) -> int | None:
        """The next move towards the target, planning one if needed.

        The target is the closest open node (``slack == 1`` and ``tie_tolerance == 0``), else
        the oldest (lowest id) open node whose path length is at most ``slack`` times the
        closest one's plus ``tie_tolerance`` times the median known edge length.
        """
        if not self.plan or self.plan[0][0] != at or belief.version != self._version:
            plan = self._plan(belief, at, slack, tie_tolerance)
            if plan is None:
                if belief.n_open():
                    raise ExploreError(
                        f"{who}: no known path from map node {at} to the open nodes "
                        f"{belief.open_nodes()[:10]}"
                    )
                return None
            self.plan, self._version = plan, belief.version
            self.replans += 1
        if not self.plan:  # at is itself open: nothing to drive
            return None
        return self.plan.pop(0)[1]

    @staticmethod
    def _plan(
        belief: MapBelief, at: int, slack: float, tie_tolerance: float
    ) -> list[tuple[int, int]] | None:
        if slack == 1.0 and tie_tolerance == 0.0:
            return belief.path_to_closest_open(at)
        step = belief.median_edge_length() or 0.0
        near = belief.open_nodes_near(at, slack, tie_tolerance * step)
        return belief.shortest_path(at, min(near)) if near else None


class RNNA:
    """Robust node navigation (Doh et al. 2003, Sec. III): breadth-first at each node.

    At the current node, leave through each unexplored slot and come straight back through
    the arrival slot; when the node has none left it is closed: drive the shortest known path
    to the closest open node and repeat there; stop when no node is open.

    "Closest" is taken within a tolerance: every open node whose known path length is at
    most ``slack`` times the closest one's plus ``tie_tolerance`` times the median known edge
    length is a candidate, and the oldest candidate (lowest id) wins. The defaults (slack 1,
    a quarter of an edge) make lengths that are equal up to odometric noise tie, and ties go
    breadth-first; see the module docstring for why and the figures.

    Parameters
    ----------
    slack
        >= 1: the relative part of the bound (see :class:`RNNACompact`).
    tie_tolerance
        >= 0: the absolute part of the bound, as a fraction of the median known edge length.
        ``slack=1, tie_tolerance=0`` is the paper's literal rule (:class:`RNNAPaper`).
    """

    name: ClassVar[str] = "rnna"

    def __init__(self, slack: float = 1.0, tie_tolerance: float = TIE_TOLERANCE) -> None:
        if not (isinstance(slack, int | float) and math.isfinite(slack) and slack >= 1.0):
            raise ExploreError(f"rnna: slack must be a finite number >= 1, got {slack!r}")
        if not (
            isinstance(tie_tolerance, int | float)
            and math.isfinite(tie_tolerance)
            and tie_tolerance >= 0.0
        ):
            raise ExploreError(
                f"rnna: tie_tolerance must be a finite number >= 0, got {tie_tolerance!r}"
            )
        self.slack = float(slack)
        self.tie_tolerance = float(tie_tolerance)
        self._return_pending = False
        self._planner = _Planner()

    def reset(self) -> None:
        self._return_pending = False
        self._planner.clear()

    def next_move(self, belief: MapBelief, at: int, arrived_via: int | None) -> int | None:
        _check_arrival(belief, at, arrived_via)
        if self._return_pending:
            self._return_pending = False
            if arrived_via is None or belief.neighbour(at, arrived_via) is None:
                raise ExploreError(
                    f"rnna: arrival slot {arrived_via!r} of map node {at} is not linked; "
                    "link the driven edge before asking for the next move"
                )
            self._planner.clear()
            return arrived_via
        if belief.n_open() == 0:
            return None
        if belief.is_open(at):
            self._planner.clear()
            self._return_pending = True
            return belief.unexplored_slots(at)[0]
        return self._planner.next_slot(belief, at, self.name, self.slack, self.tie_tolerance)


class RNNACompact(RNNA):
    """:class:`RNNA` with ``slack=1.5`` and no absolute tolerance: when closed, go to the
    oldest open node among those at most 1.5 times as far as the closest one.

    The first fix of the snaking frontier: a relative bound merges the ties of a neighbour
    step (one edge against 1.5) but also, far from the robot, whole edges of difference, and
    it is no looser near the robot where the noise is small. On the default world it keeps
    as many open nodes as :class:`RNNA` on seeds 0 and 2 (27, 21) and 21-26 on
    seed 1 depending on the noise; kept for comparison.
    """

    name: ClassVar[str] = "rnna_compact"

    def __init__(self) -> None:
        super().__init__(slack=1.5, tie_tolerance=0.0)


class RNNAPaper(RNNA):
    """The paper's rule literally: when closed, go to the closest open node by known path
    length, exact ties to the lowest id (``slack=1``, ``tie_tolerance=0``)."""

    name: ClassVar[str] = "rnna_paper"

    def __init__(self) -> None:
        super().__init__(tie_tolerance=0.0)


class DFS:
    """Depth-first exploration, the paper's baseline (Fig. 2(b), Fig. 10(b)).

    Parameters
    ----------
    backtrack
        ``"stack"`` (classical: drive back along the route, popping the stack of nodes left
        through unexplored edges) or ``"nearest"`` (go to the closest open node by the
        shortest known path).
    """

    name: ClassVar[str] = "dfs"

    def __init__(self, backtrack: Literal["stack", "nearest"] = "stack") -> None:
        if backtrack not in ("stack", "nearest"):
            raise ExploreError(f"dfs: backtrack must be 'stack' or 'nearest', got {backtrack!r}")
        self.backtrack = backtrack
        self._stack: list[tuple[int, int]] = []
        self._planner = _Planner()
        self.fallbacks = 0  # times the stack no longer matched the belief

    def reset(self) -> None:
        self._stack.clear()
        self._planner.clear()
        self.fallbacks = 0

    def next_move(self, belief: MapBelief, at: int, arrived_via: int | None) -> int | None:
        _check_arrival(belief, at, arrived_via)
        if belief.n_open() == 0:
            return None
        if belief.is_open(at):
            slot = belief.unexplored_slots(at)[0]
            self._stack.append((at, slot))
            self._planner.clear()
            return slot
        if self.backtrack == "stack" and self._stack:
            p, s = self._stack.pop()
            nb = belief.neighbour(p, s) if p in belief else None
            if nb is not None and nb[0] == at:
                return nb[1]
            self._stack.clear()
            self.fallbacks += 1
        return self._planner.next_slot(belief, at, self.name)


class DFSNearest(DFS):
    """:class:`DFS` that backtracks to the closest open node instead of along its route."""

    name: ClassVar[str] = "dfs_nearest"

    def __init__(self) -> None:
        super().__init__(backtrack="nearest")


STRATEGIES: dict[str, type[RNNA] | type[DFS]] = {
    "rnna": RNNA,
    "rnna_paper": RNNAPaper,
    "rnna_compact": RNNACompact,
    "dfs": DFS,
    "dfs_nearest": DFSNearest,
}


def make_strategy(name: str) -> Strategy:
    """A fresh strategy by registry name (``"rnna"``, ``"rnna_paper"``, ``"rnna_compact"``,
    ``"dfs"``, ``"dfs_nearest"``)."""
    try:
        return STRATEGIES[name]()
    except KeyError:
        raise ExploreError(
            f"explore: unknown strategy {name!r} (choose from {sorted(STRATEGIES)})"
        ) from None
