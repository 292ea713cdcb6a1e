"""One traversal in one map hypothesis: a known edge, or an arrival to associate.

Through a **known** edge the arrival node is known: the observation is aligned with it (the
entry slot fixes the cyclic shift) and an odometry factor is added. While several hypotheses
are alive the move is also evidence: its odometry innovation's log density joins the score,
an innovation outside the gate flags the hypothesis (``chi2``), and an arrival that cannot be
the predicted node (another degree or type) contradicts it (``topology``: it is dropped; with
the multi rule a lone hypothesis too, and the tracker revives a pruned one or ends the run).
Where scans are unique (look-alike rate 0), a known move whose scan fails its test flags the
hypothesis too (``scan``, lone or not: :meth:`Association.known_scan_fails`); a flagged lone
hypothesis makes the tracker ask its pool of pruned ones.

Through an **unexplored** edge MLDA tests the open nodes (:mod:`hsslam.slam.association`).
With the single rule one outcome is applied: a match is a loop closure (undone when the
chi-square rejects it, and the arrival becomes a new node), anything else a new node. With the
multi rule each interpretation kept is applied to a fork of the hypothesis; a closure the
chi-square rejects drops its fork, and one that makes the map non-planar flags it.

With ``association.missed_nodes`` (the robot may drive through a meet point undetected) a
known move that does not fit (another degree, or an innovation p below
:data:`MISS_SUSPICION`) also forks the ways a missed node explains it
(:meth:`HypothesisStepper._missed`), and a lone hypothesis is contradicted only when none
fits; an arrival through an unexplored edge is also offered the readings in which an earlier
drive hid a node (:meth:`HypothesisStepper._found_from_side`) or this drive passed a mapped
one (:meth:`HypothesisStepper._passed_mapped`).

With ``injection.false_closures`` an arrival chosen by the
:class:`~hsslam.slam.injection.FalseClosureInjector` is first forced to a wrong match, on a
fork; only when the back end's chi-square rejects it at once (the fork is dropped) is it
decided as above. When it holds, the hypothesis it replaced is set aside (``superseded``) for
the tracker's revival pool.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import chdtri

from hsslam.associate import Alignment, Candidate, Decision, NodeSignature
from hsslam.associate.deterministic import misread_alignments
from hsslam.associate.odometry import innovation_log_likelihood
from hsslam.associate.records import NO_SLOT, wrap
from hsslam.backend import GateResult
from hsslam.config import SLAMConfig
from hsslam.odometry import OdometryModel
from hsslam.records import Arrival
from hsslam.robot.faults import MAX_MISSED_CHAIN
from hsslam.robot.records import Observation, Traversal
from hsslam.slam.association import Association, Continuation, Interpretation, nodes_within
from hsslam.slam.frontend import ArrivalFrontend
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.injection import FalseClosureInjector
from hsslam.slam.mapping import MapBackEnd
from hsslam.slam.planarity import genus
from hsslam.slam.records import SLAMError, Visit, traversal_length
from hsslam.slam.robust import RobustAssociator

#: An unexplored slot not seen at this many visits in a row is dropped
#: (``association.degree_errors``, :meth:`HypothesisStepper._settle_branches`).
UNSEEN_DROP = 2

#: A known move whose odometry innovation has a p-value below this may have passed through a
#: node undetected (``association.missed_nodes``): its alternatives are forked and scored.
#: At u = 0.2 a drive twice a known edge's length is only some 5 sigma along the edge (d2
#: about 25-30, p about 1e-6-1e-5: inside the gate); a true known move falls below 1e-3
#: once in a thousand.
MISS_SUSPICION = 1e-3


@dataclass(frozen=True)
class _Move:
    """One traversal as a hypothesis sees it: the record, where the robot left from, the
    departure slot, the odometry with its covariance (local convention), and the edge
    prior's log density of that odometry (shared by all hypotheses; None without one)."""

    t: Traversal
    visit: Visit
    depart_slot: int
    odo: np.ndarray
    cov: np.ndarray
    log_edge: float | None = None
    shape: tuple[np.ndarray, np.ndarray] | None = None


class HypothesisStepper:
    """Advances one hypothesis by one traversal; counts forks and drops in ``pruned``."""

    def __init__(
        self,
        config: SLAMConfig,
        frontend: ArrivalFrontend,
        association: Association,
        backend: MapBackEnd,
        robust: RobustAssociator | None = None,
        injector: FalseClosureInjector | None = None,
    ) -> None:
        self.config = config
        self.frontend = frontend
        self.association = association
        self.backend = backend
        #: The robust associator (``association.associator: robust``), else None.
        self.robust = robust
        #: Forces the injected false closures (``injection.false_closures``), else None.
        self.injector = injector
        self.pruned: Counter[str] = Counter()
        self.forks = 0
        #: A drive's length this many standard deviations off its known edge's is no known
        #: move along it (the two-sided chi-square(1) tail ``gamma_o``; :meth:`_length_z`).
        self._length_gate = math.sqrt(float(chdtri(1, config.association.gamma_o)))
        #: The odometry model of the traversals (the facade keeps it current), for the
        #: prefix of a drive that passed a node undetected (:meth:`_passes_by`); None: not
        #: checked.
        self.odometry: OdometryModel | None = None
        #: The edge prior's log density of a drive's odometry from the current departure
        #: (the facade sets it each move), or None.
        self.edge_density: Callable[[np.ndarray, np.ndarray], float | None] | None = None
        #: Why the latest contradicted hypothesis was dropped (for the tracker's error).
        self.last_contradiction = ""
        #: Hypotheses a forced closure replaced, as they were before the move; the tracker
        #: takes them into its revival pool (and clears the list) after each move.
        self.superseded: list[MapHypothesis] = []
        #: The best hypothesis' far scan tests of this move, held back for
        #: :meth:`settle_far` when they contradicted it.
        self.pending_far: tuple[bool, ...] = ()
        #: Nodes of the best hypothesis that looked like a certainly different place: node
        #: -> (that place's node, its slot for each of the node's slots, the slots tested),
        #: for the repeat rate's tests (:meth:`_chain_tests`).
        self._far_alias: dict[int, tuple[int, tuple[int, ...], set[int]]] = {}

    @property
    def scans_unique(self) -> bool:
        """Whether scans are shown to be unique so far
        (:attr:`~hsslam.associate.novelty.NewPlaceModel.unique`)."""
        return self.association.new_place.unique

    def advance(
        self,
        h: MapHypothesis,
        t: Traversal,
        odo: np.ndarray,
        cov: np.ndarray,
        *,
        several: bool,
        record: bool,
        log_edge: float | None = None,
        live: bool = True,
        rivals: bool | None = None,
        shape: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> list[MapHypothesis]:
        """The hypotheses ``h`` becomes: itself, several forks, or none (contradicted).
        ``several``: other hypotheses are alive; ``record``: this is the best one, whose
        scan tests against certainly different places teach the look-alike rate;
        ``log_edge``: the edge prior's density of the odometry (scores a new place);
        ``live``: the traversal as it comes (not a revived hypothesis' replay of it);
        ``rivals``: whether a known move outside the gate flags ``h`` (default: ``several``;
        the tracker says no for an ordinary hypothesis whose only rivals are its reserve, so
        that the reserve changes no decision of the others)."""
        depart = (h.visit.node, h.visit.slot_of[t.slot])
        flag = several if rivals is None else rivals
        move = _Move(t, h.visit, depart[1], odo, cov, log_edge, shape)
        out, decision = self._advance(h, move, several, record, live, flag)
        if shape is not None and self.config.association.repeat_odometry:
            for child in out:  # what a copy of this edge is predicted by, from now on
                child.edge_shapes[depart] = shape
        if record:
            self._chain_tests(h, t, out, decision, depart)
        if self.config.association.exclusion:
            for child in out:
                if child.arrivals and child.arrivals[-1].outcome in ("known", "match"):
                    child.score += self.association.exclusion_delta(child)
        return out

    def _advance(
        self, h: MapHypothesis, move: _Move, several: bool, record: bool, live: bool, flag: bool
    ) -> tuple[list[MapHypothesis], Decision | None]:
        """:meth:`advance` of ``move`` (made at ``h``'s visit), and MLDA's decision of an
        exploring arrival (None for a known move)."""
        t, visit, depart_slot = move.t, move.visit, move.depart_slot
        odo, cov = move.odo, move.cov
        known = h.belief.neighbour(visit.node, depart_slot)
        if known is not None:
            out = self._known(h, move, known, several, flag)
            if self.robust is not None:
                self.robust.known(h, t, odo, cov)
            return out, None
        if self.robust is not None:
            self.robust.explore(h, t, visit, depart_slot, odo, cov)
            return [h], None
        decision = self.association.decide(h, t, visit, depart_slot, odo, cov)
        held_back = self._scan_contradiction(h, t, decision)
        contradicted = held_back is not None
        if record and contradicted:
            self.pending_far = held_back  # the tracker records it, or not
        elif record:
            self.association.new_place.record(decision.far_scan)
        h.counts.new_place_rejections += decision.counts["scan"] - decision.counts["place"]
        h.last_decision = decision
        if contradicted:
            h.flag = "scan"
        forced = self._forced(h, move, decision) if live and self.injector else None
        if forced is not None:
            return [forced], decision
        if self.config.association.multi_hypothesis:
            return self._branch(h, move, decision), decision
        match, outcome = self.association.single(decision)
        self._settle(h, move, decision, match, outcome)
        return [h], decision

    def _scan_contradiction(
        self, h: MapHypothesis, t: Traversal, decision: Decision
    ) -> tuple[bool, ...] | None:
        """Where scans are shown to be unique
        (:attr:`~hsslam.associate.novelty.NewPlaceModel.unique`), whether the arrival's scan
        passed against a mapped node that this hypothesis says it cannot be: one the odometry
        puts certainly elsewhere (a far scan test), or, when MLDA matched nothing, one it did
        not test at all (:meth:`Association.recognized`). Either the world's first
        look-alike, or the robot is at that node and the hypothesis' map is wrong. Returns
        the scan tests to hold back for :meth:`settle_far` (the far ones, and a passing one
        for a recognition), or ``None`` when nothing contradicts.

        Why. A false closure the back end kept can sit where the robot does not drive its
        node's older edges again, so no known move checks it; its bent geometry then makes
        the true revisits fail the odometry gate (varied world u = 0.2, sweep seed index 0,
        five injected: the fifth was never undone, 302 revisits missed), and the first far
        scan test to pass (at 25 arrivals there, the forced node itself at d2 = 115.6) is the
        evidence. The hypothesis is flagged ``scan``; the tracker asks its pool, and records
        the tests into the look-alike rate only when nothing better explains them."""
        if not (self.config.association.multi_hypothesis and self.scans_unique):
            return None
        if any(decision.far_scan):
            return decision.far_scan
        if self.association.recognized(h, t.arrival, decision):
            return (*decision.far_scan, True)
        return None

    def settle_far(self, look_alike: bool) -> None:
        """The scan tests held back by :meth:`_scan_contradiction`: recorded into the
        look-alike rate when ``look_alike`` (the flagged hypothesis stayed best: a place looks
        like another after all), dropped when a clean hypothesis took over (the pass was that
        hypothesis' revisit, not a look-alike)."""
        if look_alike and self.pending_far:
            self.association.new_place.record(self.pending_far)
        self.pending_far = ()

    def _forced(self, h: MapHypothesis, m: _Move, decision: Decision) -> MapHypothesis | None:
        """The injector's wrong match forced on a fork of ``h`` when this arrival is chosen;
        ``None`` when there is none to force or the chi-square rejects it, and ``h`` is then
        as it was (the fork is dropped: no trace of the attempt in its graph)."""
        assert self.injector is not None
        match = self.injector.force(m.t.step, decision)
        index = m.t.arrival.arrival_index
        if match is None or index is None:  # (an arrival always has its index)
            return None
        if _entry_taken(h, match[0], match[1], index):
            return None
        trial = h.fork()
        arrival = Arrival(m.t.step, True, "match", -1, dict(decision.counts))
        held = self._close(trial, m, match, arrival, undo=False)
        self.injector.taken(trial, m.t.step, match[0], held)
        if not held:
            return None
        self.superseded.append(h)
        return trial

    def _known(
        self,
        h: MapHypothesis,
        m: _Move,
        known: tuple[int, int],
        several: bool,
        flag: bool,
    ) -> list[MapHypothesis]:
        t = m.t
        node, entry = known
        cfg = self.config.association
        miss = cfg.missed_nodes if cfg.multi_hypothesis else 0.0
        alignment = self.frontend.known_alignment(t.arrival, h.signatures[node], entry)
        if (
            cfg.degree_errors > 0.0
            and node != h.visit.node
            and (alignment is None or alignment.residual > self.association.angle_tol)
        ):
            # Another degree, or the same with edges that do not fit: a misread, or two.
            alignment = self._misread_known(t.arrival, h.signatures[node], entry) or alignment
        if alignment is None:
            alternatives = self._missed(h, m, node, entry) if miss > 0.0 else []
            if alternatives:
                self.forks += len(alternatives) - 1
                return alternatives
            why = (
                f"arrival at known node {node} (degree {h.signatures[node].degree}) shows "
                f"degree {t.arrival.degree}"
            )
            if cfg.multi_hypothesis:  # (several alive implies it)
                # The tracker revives a pruned hypothesis, or ends the run with ``why``.
                self.pruned["topology"] += 1
                self.last_contradiction = why
                return []
            raise SLAMError(f"traversal {t.step}: {why}")
        alternatives: list[MapHypothesis] = []
        if several or miss > 0.0:
            alternatives, kept = self._weigh_known(h, m, node, entry, alignment, several, flag)
            if not kept:
                return alternatives
        if (
            cfg.multi_hypothesis
            and h.flag is None
            and self.association.known_scan_fails(t.arrival, h.signatures[node], alignment.heading)
        ):
            h.flag = "scan"
        if cfg.degree_errors > 0.0:
            alignment = self._settle_branches(h, node, alignment, t.arrival)
        self._move_known(h, m, node, alignment)
        return [h, *alternatives]

    def _weigh_known(
        self,
        h: MapHypothesis,
        m: _Move,
        node: int,
        entry: int,
        alignment: Alignment,
        several: bool,
        flag: bool,
    ) -> tuple[list[MapHypothesis], bool]:
        """A known move's evidence in ``h`` (its score among several, the ``chi2`` flag) and
        the missed-node readings it calls for (forks of ``h`` before the move); ``False``
        when the drive's length rules the edge out (more than the length gate off it, with
        missed nodes told): then only the readings remain, and none is a contradiction."""
        cfg = self.config.association
        miss = cfg.missed_nodes if cfg.multi_hypothesis else 0.0
        gate = self._known_gate(h, m, node, alignment)
        z = self._length_z(h, m) if miss > 0.0 else None
        length_off = z is not None and abs(z) > self._length_gate
        alternatives: list[MapHypothesis] = []
        if miss > 0.0 and (gate.p_value < MISS_SUSPICION or length_off):
            # Forks of h before this move: the node missed now, or one missed before.
            alternatives = self._missed(h, m, node, entry)
            self.forks += len(alternatives)
        if length_off:
            if alternatives:
                self.forks -= 1  # (they replace h)
            else:
                self.pruned["topology"] += 1
                self.last_contradiction = (
                    f"a drive of {traversal_length(m.t):.1f} m along known edge "
                    f"{h.visit.node}-{node} ({z:+.1f} sigma of its length)"
                )
            return alternatives, False
        if several or alternatives:
            h.score += self._known_score(h, m, node, alignment, gate)
            h.score += self.association.misread_penalty(alignment)
            if gate.p_value <= cfg.gamma_o and (flag or alternatives):
                h.flag = "chi2"
        return alternatives, True

    def _misread_known(
        self, obs: Observation, signature: NodeSignature, entry: int
    ) -> Alignment | None:
        """The best alignment of a known move's arrival that misread one branch
        (``association.degree_errors``), or None."""
        found = misread_alignments(obs, signature, self.association.angle_tol, (entry,), both=True)
        return found[0] if found else None

    def _settle_branches(
        self, h: MapHypothesis, node: int, alignment: Alignment, obs: Observation
    ) -> Alignment:
        """What an arrival at ``node`` under ``alignment`` says of its branches
        (``association.degree_errors``), applied to ``h``; returns the alignment in the
        node's slots after.

        - An edge seen where the node has no slot (:data:`NO_SLOT`) becomes an unexplored
          slot in its direction: a branch the node was made without, or a false one, which
          the robot, driving it, finds to be a short dead end (a place of its own), or does
          not see again.
        - An unexplored slot not seen at :data:`UNSEEN_DROP` visits in a row is dropped (a
          false branch seen when the node was made); a real branch hidden twice in a row, at
          ``(P / 2 / (deg - 1))^2`` a visit, comes back as a slot when it is seen again or
          driven into from its other end. Explored slots are never dropped.

        Why. Without it the first misread ends the run (varied world, u = 0.2,
        ``--degree-errors 0.02``: 10 of 10 runs contradicted within 6-142 traversals), or a
        false slot keeps its node open for good."""
        slots = h.signatures[node].slot_angles
        seen = {s for s in alignment.slot_of if s != NO_SLOT}
        for s in seen:
            h.unseen.pop((node, s), None)
        drop = []
        for s in range(len(slots)):
            if s in seen or h.belief.neighbour(node, s) is not None:
                continue
            count = h.unseen.get((node, s), 0) + 1
            if count >= UNSEEN_DROP:
                drop.append(s)
            else:
                h.unseen[(node, s)] = count
        added = [m for m, s in enumerate(alignment.slot_of) if s == NO_SLOT]
        if not drop and not added:
            return alignment
        order = [(float(a), "old", s) for s, a in enumerate(slots) if s not in drop]
        order += [(wrap(float(obs.edge_angles[m]) + alignment.heading), "new", m) for m in added]
        order.sort(key=lambda item: item[0])
        old_to_new: dict[int, int] = {}
        new_of_edge: dict[int, int] = {}
        for k, (_, kind, i) in enumerate(order):
            (old_to_new if kind == "old" else new_of_edge)[i] = k
        h.reslot(node, np.array([a for a, _, _ in order]), old_to_new)
        slot_of = tuple(
            new_of_edge[m] if s == NO_SLOT else old_to_new[s]
            for m, s in enumerate(alignment.slot_of)
        )
        unseen = tuple(old_to_new[s] for s in alignment.unseen if s in old_to_new)
        return Alignment(alignment.heading, slot_of, alignment.residual, unseen)

    def _known_gate(
        self, h: MapHypothesis, m: _Move, node: int, alignment: Alignment
    ) -> GateResult:
        """The odometry gate of the move as a known move to ``node`` under ``alignment``."""
        test = self.frontend.odometry_test(h.graph, m.visit, m.odo, m.cov, m.t.arrival.degree)
        return test.gate(node, alignment)

    def _known_score(
        self, h: MapHypothesis, m: _Move, node: int, alignment: Alignment, gate: GateResult
    ) -> float:
        """A known move's score: its odometry innovation's log density and the scan term."""
        dof = self.config.association.innovation_dof or math.inf
        odometry = innovation_log_likelihood(gate.d2, gate.innovation_covariance, dof)
        return odometry + self.association.known_scan(
            m.t.arrival, h.signatures[node], alignment.heading
        )

    def _move_known(self, h: MapHypothesis, m: _Move, node: int, alignment: Alignment) -> None:
        """The known move's factor, and the robot at ``node``."""
        t = m.t
        arrive = self.frontend.arrival_visit(node, alignment, t.arrival.degree)
        self.backend.add_factor(h, t, m.visit, arrive, m.odo, m.cov, new_node=False)
        h.arrive(Arrival(t.step, False, "known", node), arrive, t.arrival.arrival_index)

    # --- missed nodes -------------------------------------------------------------------------
    def _missed(self, h: MapHypothesis, m: _Move, node: int, entry: int) -> list[MapHypothesis]:
        """Where a known move to ``node`` (entered through ``entry``) does not fit the arrival
        and the robot may drive through a meet point undetected
        (``association.missed_nodes``), the two ways a missed node explains it, each a fork
        of ``h`` scored ``log(missed_nodes)`` on top of its own terms:

        - **passed**: the robot drove through ``node`` undetected, on along its straightest
          way out, and stands at the node beyond (a known move to it, tested like one), or,
          when that way is unexplored, wherever MLDA puts an arrival through it (a new place
          or a match: each interpretation a fork);
        - **found**: the known edge has a node in it that an earlier traversal drove through
          undetected, and the robot stands at it: the edge is split there, the arrival
          associated by MLDA as through an unexplored edge (a new node, or a mapped node with
          two unexplored ways in line), and its straightest way on leads to ``node`` through
          ``entry``.

        Why. Without it the first missed node ends the run: the next drive along that edge,
        or through that node, arrives at a node of another degree (varied world, u = 0.2,
        ``--missed-nodes 0.05``: 10 of 10 runs contradicted within 12-99 traversals)."""
        out: list[MapHypothesis] = []
        log_miss = math.log(self.config.association.missed_nodes)
        for child in [
            *self._passed_through(h, m, node, entry),
            *self._found_inside(h, m, node, entry),
        ]:
            child.score += log_miss
            out.append(child)
        return out

    def _passed_through(
        self, h: MapHypothesis, m: _Move, node: int, entry: int
    ) -> list[MapHypothesis]:
        z = self._length_z(h, m)
        if z is not None and z < self._length_gate:
            return []  # the drive was not longer than the edge: it did not go on
        out: list[MapHypothesis] = []
        edge = h.belief.neighbour_link(m.visit.node, m.depart_slot)
        along = edge.length if edge is not None else 0.0
        for way in ways_through(h.signatures[node].slot_angles, entry, self.association.angle_tol):
            out.extend(self._passed_on(h, m, node, way, along, 1))
        return out

    def _length_z(self, h: MapHypothesis, m: _Move) -> float | None:
        """How far the drive's length is from the known edge's it took, in standard
        deviations (:meth:`_path_z` of that one edge); None without the edge."""
        edge = h.belief.neighbour_link(m.visit.node, m.depart_slot)
        return None if edge is None else self._path_z(m, edge.length, 1)

    def _path_z(self, m: _Move, known: float, edges: int) -> float | None:
        """How far the drive's length is from a known path's, in standard deviations: ``(L -
        E) / sigma`` for the drive's odometric length ``L`` and the path's ``E`` (the sum of
        its ``edges`` known edges' lengths, each that of the drive that made it), ``sigma^2``
        the lengths' wheel noise (``(k_r + k_l) / 4`` per metre), the odometry floor and the
        stops at each of the drives (``(1 + edges) (sigma_floor^2 + 2 stop_sigma^2)``). None
        without the odometry model.

        Why. A drive through a missed node is longer than the edge by the next edge, one
        that stopped at a node inside a long edge shorter: the pose gate sees that only
        weakly where the map is uncertain (u = 0.2: twice an edge's length is some 5 sigma
        of position), the path length to decimetres (60-node varied world, sweep seed index
        6: a drive back along a 407.6 m edge of 407.3 m, its pose gate at p 4e-4, was read as
        a stop at a node inside the edge 4 m from its end)."""
        if self.odometry is None:
            return None
        drive, od = traversal_length(m.t), self.odometry
        var = (od.k_r + od.k_l) / 4.0 * (drive + known)
        var += (1 + edges) * (od.floor[0] ** 2 + 2.0 * od.stop_sigma**2)
        return (drive - known) / math.sqrt(var)

    def _passed_on(
        self, h: MapHypothesis, m: _Move, node: int, way: int, along: float, edges: int
    ) -> list[MapHypothesis]:
        """:meth:`_passed_through` on along ``way`` of ``node``, after ``along`` metres of
        ``edges`` known edges; where the drive is still longer than the path by more than the
        length gate, on through the next node too (each one more scored
        ``log(missed_nodes)``; at most :data:`~hsslam.robot.faults.MAX_MISSED_CHAIN`)."""
        t, visit = m.t, m.visit
        beyond = h.belief.neighbour(node, way)
        if beyond is None:  # on into an unexplored way: associate the arrival from there
            rest = traversal_length(t) - along
            return self._explore_from(h, m, (node, way), max(rest, 0.01 * traversal_length(t)))
        far, far_entry = beyond
        total = along + h.belief.neighbour_link(node, way).length
        z = self._path_z(m, total, edges + 1)
        if z is not None and z > self._length_gate:  # longer still: on through ``far``
            if edges >= MAX_MISSED_CHAIN or far == visit.node:
                return []
            out = []
            for on in ways_through(
                h.signatures[far].slot_angles, far_entry, self.association.angle_tol
            ):
                for child in self._passed_on(h, m, far, on, total, edges + 1):
                    child.score += math.log(self.config.association.missed_nodes)
                    out.append(child)
            return out
        if z is not None and z < -self._length_gate:
            return []  # shorter than the path: the robot did not get that far
        fits = None if far == visit.node else self._known_beyond(h, m, far, far_entry)
        if fits is None:
            return []
        alignment, gate = fits
        child = h.fork()
        child.score += self._known_score(h, m, far, alignment, gate)
        self._move_known(child, m, far, alignment)
        return [child]

    def _known_beyond(
        self, h: MapHypothesis, m: _Move, far: int, far_entry: int
    ) -> tuple[Alignment, GateResult] | None:
        """The arrival as a known move to ``far`` entered through ``far_entry`` (a node a
        missed node's reading puts the robot at): its alignment and odometry gate, or None
        when it does not align or the gate rejects it."""
        alignment = self.frontend.known_alignment(m.t.arrival, h.signatures[far], far_entry)
        if alignment is None:
            return None
        gate = self._known_gate(h, m, far, alignment)
        return None if gate.p_value <= self.config.association.gamma_o else (alignment, gate)

    def _found_inside(
        self, h: MapHypothesis, m: _Move, node: int, entry: int
    ) -> list[MapHypothesis]:
        visit = m.visit
        if node == visit.node or m.t.arrival.node_type != "meet":
            return []
        z = self._length_z(h, m)
        if z is not None and z > -self._length_gate:
            return []  # the drive was not shorter than the edge: it stopped at its end
        split = h.fork()
        edge = split.belief.unlink(visit.node, m.depart_slot)
        split.strategy.reset()  # its plans ran along the edge this splits
        here = min(traversal_length(m.t), 0.99 * edge.length)
        return self._explore_from(
            split, m, (visit.node, m.depart_slot), here, tail=(node, entry, edge.length - here)
        )

    def _explore_from(
        self,
        h: MapHypothesis,
        m: _Move,
        hang: tuple[int, int],
        length: float,
        tail: tuple[int, int, float] | None = None,
    ) -> list[MapHypothesis]:
        """The arrival associated as through an unexplored edge (MLDA and the interpretations,
        as for any exploring arrival), its edge hung from slot ``hang`` (node, slot) with
        ``length``; with ``tail`` ``(node, entry, length)``, the arrival's node is inside an
        edge, and its straightest way on (from the arrival's edge) leads to ``node`` through
        ``entry``. One fork of ``h`` per interpretation that fits."""
        t, visit = m.t, m.visit
        obs = t.arrival
        index = obs.arrival_index
        decision = self.association.decide(h, t, visit, m.depart_slot, m.odo, m.cov)
        chain = self._continuation(h, m)
        interpretations, _ = self.association.interpretations(
            h, decision, m.log_edge, chain, m.shape
        )
        out: list[MapHypothesis] = []
        for i in interpretations:
            node, alignment = i.node, i.alignment
            entry = index if node is None else alignment.entry_slot(index)
            if node is not None and alignment.misread:
                continue  # (a misread beside a missed node: not modelled)
            if node is not None and (h.belief.is_explored(node, entry) or (node, entry) == hang):
                # (The edge hangs from that very slot: an edge cannot end where it starts.
                # MLDA's candidates leave out only the departure's slot, not the hang's.)
                continue
            links: list[tuple[int, int, int, float] | None] = [None]
            if tail is not None:
                angles = obs.edge_angles if node is None else h.signatures[node].slot_angles
                links = [
                    (on, tail[0], tail[1], max(tail[2], 0.01 * length))
                    for on in ways_through(np.asarray(angles), entry, self.association.angle_tol)
                    if node is None or not (h.belief.is_explored(node, on) or node == tail[0])
                ]
            for link in links:
                child = h.fork()
                if node is None:
                    self._new_node(child, m, decision, "new", hang, length, link)
                    self._note_new(child, decision, chain)
                else:
                    arrival = Arrival(t.step, True, "match", -1, dict(decision.counts))
                    closed = self._close(
                        child,
                        m,
                        (node, alignment),
                        arrival,
                        undo=False,
                        hang=hang,
                        length=length,
                        tail=link,
                    )
                    if not closed:
                        self.pruned["chi2"] += 1
                        break  # (the same closure whichever way on)
                    if genus(child.belief) > 0:
                        child.flag = "planarity"
                child.score += i.log_likelihood
                out.append(child)
        return out

    def _settle(
        self,
        h: MapHypothesis,
        m: _Move,
        decision: Decision,
        match: tuple[int, Alignment] | None,
        outcome: str,
    ) -> bool:
        """Apply one outcome to ``h`` (a rejected closure becomes a new node); ``True`` when
        the arrival was matched."""
        t = m.t
        index = t.arrival.arrival_index
        if match is not None and match[1].misread and match[0] == m.visit.node:
            match, outcome = None, "new"  # (as in _branch)
        if match is not None and _entry_taken(h, match[0], match[1], index):
            # Only the naive variant (candidates="all") can propose this: a node entered
            # through an edge it already knows cannot be reached through an unexplored one.
            match, outcome = None, "new"
        arrival = Arrival(t.step, True, outcome, -1, dict(decision.counts))
        if match is not None and self._close(h, m, match, arrival):
            return True
        if match is not None:
            outcome = "new"
        self._new_node(h, m, decision, outcome)
        return False

    def _new_node(
        self,
        h: MapHypothesis,
        m: _Move,
        decision: Decision,
        outcome: str,
        hang: tuple[int, int] | None = None,
        length: float | None = None,
        tail: tuple[int, int, int, float] | None = None,
    ) -> int:
        """A new node for the arrival in ``h``: its pose, the link from slot ``hang`` (node,
        slot; default the departure slot) with ``length`` (default the traversal's), and
        with ``tail`` ``(slot, node, slot, length)`` a link from its own slot on."""
        t = m.t
        index = t.arrival.arrival_index
        node = self.backend.create_node(h, t.arrival)
        arrive = self.frontend.start_visit(node, t.arrival.degree)
        self.backend.add_factor(h, t, m.visit, arrive, m.odo, m.cov, new_node=True)
        _link(h, m, node, index, hang, length, tail)
        h.open_after_new.append(h.belief.n_open())
        h.arrive(Arrival(t.step, True, outcome, node, dict(decision.counts)), arrive, index)
        return node

    def _close(
        self,
        h: MapHypothesis,
        m: _Move,
        match: tuple[int, Alignment],
        arrival: Arrival,
        *,
        undo: bool = True,
        hang: tuple[int, int] | None = None,
        length: float | None = None,
        tail: tuple[int, int, int, float] | None = None,
    ) -> bool:
        """A loop closure in ``h``: factor, optimisation, chi-square, link (``hang``,
        ``length`` and ``tail`` as for :meth:`_new_node`) and ``arrival`` (put at the matched
        node); ``False`` when the chi-square rejected it."""
        t = m.t
        node, alignment = match
        arrive = self.frontend.arrival_visit(node, alignment, t.arrival.degree)
        if not self.backend.close(h, t, m.visit, arrive, m.odo, m.cov, undo=undo):
            return False
        if self.config.association.degree_errors > 0.0:
            alignment = self._settle_branches(h, node, alignment, t.arrival)
            arrive = self.frontend.arrival_visit(node, alignment, t.arrival.degree)
        index = t.arrival.arrival_index
        _link(h, m, node, alignment.entry_slot(index), hang, length, tail)
        h.arrive(replace(arrival, map_node=node), arrive, index)
        return True

    def _branch(
        self,
        h: MapHypothesis,
        m: _Move,
        decision: Decision,
    ) -> list[MapHypothesis]:
        side: list[MapHypothesis] = []
        if self.config.association.missed_nodes > 0:
            side = [*self._found_from_side(h, m), *self._passed_mapped(h, m)]
        if side:
            self.forks += len(side)
        return [*self._branch_open(h, m, decision), *side]

    def _passed_mapped(self, h: MapHypothesis, m: _Move) -> list[MapHypothesis]:
        """With ``association.missed_nodes``: the robot, leaving map node ``X`` through an
        unexplored way, drove through a *mapped* node ``N`` undetected, entering it through
        one of its unexplored slots ``e``, and on along ``N``'s straightest way from ``e``
        (:func:`ways_through`) into an explored edge, so it stands at that edge's far node
        ``M``, entered through the edge's slot: a known move to ``M`` from ``X`` (the
        traversal's odometry is ``X``'s to ``M``'s), tested like one (alignment, odometry
        gate, scan where scans are unique). Candidates ``N``: nodes within the traversal's
        length of ``X``. Each passing one is a fork of ``h`` scored as the known move plus
        ``log(missed_nodes)``, ``X``'s slot linked to ``N``'s ``e`` with the rest of the
        length.

        Why. MLDA's candidates are entered through unexplored slots, so this arrival had
        none that is right: it became a new place next to the mapped ``M`` (a duplicate,
        whose edges the robot then drives as new ones). On the 60-node varied world at
        u = 0.2 with ``--missed-nodes 0.05`` told (sweep seed index 0), the first arrival
        that no live hypothesis explained, at traversal 53, was this case."""
        t, visit = m.t, m.visit
        here = visit.node
        length = traversal_length(t)
        cfg = self.config.association
        log_miss = math.log(cfg.missed_nodes)
        out: list[MapHypothesis] = []
        for node in nodes_within(h, here, length):
            if node == here:
                continue
            angles = h.signatures[node].slot_angles
            for entry in h.belief.unexplored_slots(node):
                for way in ways_through(angles, entry, self.association.angle_tol):
                    beyond = h.belief.neighbour(node, way)
                    if beyond is None or beyond[0] in (here, node):
                        continue
                    far, far_entry = beyond
                    rest = length - h.belief.neighbour_link(node, way).length
                    if rest <= 0.0:
                        continue
                    # The cheap tests first: the arrival at far, then the drive's prefix.
                    beyond_fits = self._known_beyond(h, m, far, far_entry)
                    if beyond_fits is None or not self._passes_by(h, m, node, entry, rest):
                        continue
                    alignment, gate = beyond_fits
                    if self.association.known_scan_fails(
                        t.arrival, h.signatures[far], alignment.heading
                    ):
                        continue
                    child = h.fork()
                    child.belief.link(here, m.depart_slot, node, entry, rest)
                    child.score += self._known_score(h, m, far, alignment, gate) + log_miss
                    self._move_known(child, m, far, alignment)
                    if genus(child.belief) > 0:
                        child.flag = "planarity"
                    out.append(child)
        return out

    def _passes_by(self, h: MapHypothesis, m: _Move, node: int, entry: int, along: float) -> bool:
        """Whether the traversal's odometry after its first ``along`` metres puts the robot at
        ``node``, heading in through slot ``entry`` (the odometry gate at ``node`` passes,
        ``p > gamma_o``), and the edge prior finds that leg at least as likely an edge as the
        whole drive. True when the stepper has no odometry model to integrate the prefix
        with."""
        if self.odometry is None:
            return True
        enc = np.asarray(m.t.encoders, dtype=float)
        reach = np.cumsum(np.abs(enc).sum(axis=1) / 2.0)
        k = min(max(int(np.searchsorted(reach, along)) + 1, 1), len(enc))
        odo, cov = self.odometry.relative_pose(enc[:k])
        if self.edge_density is not None and m.log_edge is not None:
            # The leg to the node passed is an edge; the whole drive, under this reading, is
            # not: a leg the edge prior finds less likely than the whole drive is no edge.
            leg = self.edge_density(odo, cov)
            if leg is None or leg < m.log_edge:
                return False
        angles = h.signatures[node].slot_angles
        heading = wrap(float(angles[entry]) + math.pi)
        test = self.frontend.odometry_test(h.graph, m.visit, odo, cov, len(angles))
        gate = test.gate(node, Alignment(heading, (entry,), 0.0))
        return gate.p_value > self.config.association.gamma_o

    def _found_from_side(self, h: MapHypothesis, m: _Move) -> list[MapHypothesis]:
        """With ``association.missed_nodes``: the robot, leaving map node ``X`` through an
        unexplored way, arrives at ``A`` through a slot of ``A`` that is explored, because an
        earlier drive along that edge went through ``X`` undetected (``A``'s edge to ``B``
        is ``A - X - B``). Candidates: nodes within twice the traversal's length whose
        explored slots lead, by an edge longer than this traversal, to a third node; MLDA
        tests them as any match (odometry, scan). Each passing one is a fork of ``h`` scored
        as the match plus ``log(missed_nodes)``: the long edge is split at ``X``, ``A``'s slot
        linked to this traversal and ``X``'s straightest way on (from the way it left by) to
        ``B``'s slot, with the rest of the length.

        Why. Without it a node missed on an edge's first drive and reached later from
        another side makes a duplicate of every node the robot then drives to through that
        edge's slots: they are no candidates (explored), so the arrival is a new place
        (varied world, u = 0.2, ``--missed-nodes 0.05`` told: 141-205 missed matches a run)."""
        t, visit = m.t, m.visit
        here = visit.node
        ways = [
            w
            for w in ways_through(
                h.signatures[here].slot_angles, m.depart_slot, self.association.angle_tol
            )
            if h.belief.neighbour(here, w) is None
        ]
        if not ways:
            return []
        length = traversal_length(t)
        candidates = []
        for node in nodes_within(h, here, 2.0 * length):
            slots = tuple(
                s
                for s, link in enumerate(h.belief.slot_links(node))
                if link is not None and link.node not in (here, node) and link.length > length
            )
            if node != here and slots:
                candidates.append(Candidate(node, h.signatures[node], slots))
        if not candidates:
            return []
        decision = self.association.decide(
            h, t, visit, m.depart_slot, m.odo, m.cov, candidates=candidates
        )
        interpretations, _ = self.association.interpretations(h, decision, m.log_edge)
        index = t.arrival.arrival_index
        log_miss = math.log(self.config.association.missed_nodes)
        out = []
        for i in interpretations:
            if i.node is None or i.alignment.misread:
                continue
            for on in ways:
                child = h.fork()
                edge = child.belief.unlink(i.node, i.alignment.entry_slot(index))
                arrival = Arrival(t.step, True, "match", -1, dict(decision.counts))
                if not self._close(child, m, (i.node, i.alignment), arrival, undo=False):
                    self.pruned["chi2"] += 1
                    break  # (the same closure whichever way on)
                rest = max(edge.length - length, 0.01 * length)
                child.belief.link(here, on, edge.node, edge.slot, rest)
                child.strategy.reset()  # its plans ran along the edge this splits
                if genus(child.belief) > 0:
                    child.flag = "planarity"
                child.score += i.log_likelihood + log_miss
                out.append(child)
        return out

    def _branch_open(
        self,
        h: MapHypothesis,
        m: _Move,
        decision: Decision,
    ) -> list[MapHypothesis]:
        index = m.t.arrival.arrival_index
        chain = self._continuation(h, m)
        interpretations, log_place = self.association.interpretations(
            h, decision, m.log_edge, chain, m.shape
        )
        kept = [
            i
            for i in interpretations
            if i.node is None
            or not (
                _entry_taken(h, i.node, i.alignment, index)
                # (a misread back onto the departure node would renumber the slot driven)
                or (i.alignment.misread and i.node == m.visit.node)
            )
        ]
        if len(kept) <= 1:
            match = (kept[0].node, kept[0].alignment) if kept and kept[0].node is not None else None
            matched = self._settle(h, m, decision, match, "match" if match else "new")
            # (log lambda of the map before the arrival: a rejected closure's new node.)
            h.score += kept[0].log_likelihood if matched else log_place
            if not matched:
                self._note_new(h, decision, chain)
            return [h]
        children = [c for i in kept if (c := self._child(h, m, decision, i, chain)) is not None]
        if not children:
            self._settle(h, m, decision, None, "new")
            return [h]
        self.forks += len(children) - 1
        return children

    def _child(
        self,
        h: MapHypothesis,
        m: _Move,
        decision: Decision,
        interpretation: Interpretation,
        chain: Continuation | None = None,
    ) -> MapHypothesis | None:
        """A fork of ``h`` under one interpretation, or None when the chi-square rejects it."""
        child = h.fork()
        child.score += interpretation.log_likelihood
        if interpretation.node is None:
            self._settle(child, m, decision, None, "new")
            self._note_new(child, decision, chain)
            return child
        match = (interpretation.node, interpretation.alignment)
        arrival = Arrival(m.t.step, True, "match", -1, dict(decision.counts))
        if not self._close(child, m, match, arrival, undo=False):
            self.pruned["chi2"] += 1
            return None
        if genus(child.belief) > 0:
            child.flag = "planarity"
        return child

    def _note_new(self, h: MapHypothesis, decision: Decision, chain: Continuation | None) -> None:
        """``h`` took this arrival for a new place (its latest arrival's node): mark it
        :attr:`~MapHypothesis.doubted` when a match's scan passed and only the want of tests
        made that match doubtful; and note what the place looks like
        (:attr:`~MapHypothesis.alias`): the node it continues (``chain`` passed), else the
        likeliest match whose scan passed."""
        if decision.scanned and self.association.doubting:
            h.doubted = True
        if not self.config.association.repeat_credit:
            return
        node = h.arrivals[-1].map_node
        if chain is not None and chain.passed:
            h.alias[node] = (chain.node, tuple(chain.alignment.slot_of))
        elif decision.scanned:
            best = decision.scanned[0]
            h.alias[node] = (best.node, tuple(best.alignment.slot_of))

    def _continuation(self, h: MapHypothesis, m: _Move) -> Continuation | None:
        """The arrival as a continuation of a look-alike in ``h``
        (:meth:`Association.continuation`), or None (also with ``repeat_credit`` off)."""
        if not self.config.association.repeat_credit:
            return None
        return self.association.continuation(h, m.visit.node, m.depart_slot, m.t.arrival)

    def _chain_tests(
        self,
        h: MapHypothesis,
        t: Traversal,
        out: list[MapHypothesis],
        decision: Decision | None,
        depart: tuple[int, int],
    ) -> None:
        """The repeat rate's tests (:class:`~hsslam.associate.novelty.RepeatModel`) in the
        best hypothesis ``h``; ``out``: what it became by move ``t``, which left ``depart``
        (node, slot). Where an arrival looked like a certainly different place ``X`` (a far
        look-alike), the node it became is remembered with ``X``; whenever the robot later
        leaves that node through a slot whose counterpart at ``X`` is mapped (to ``X'``),
        the arrival is scan-tested against ``X'`` (once per slot; not where a child put the
        arrival at ``X'`` itself). Made with ``repeat_credit`` off too: ``rho`` then only says
        how much the world repeats (``summary.json``)."""
        node, slot = depart
        far = self._far_alias.get(node)
        # (The node may be another hypothesis' of that number since: its slots must fit.)
        if far is not None and slot not in far[2] and slot < len(far[1]):
            c = self.association.counterpart(h, far[0], far[1][slot], t.arrival)
            if c is not None:
                far[2].add(slot)
                if all(k.arrivals[-1].map_node != c.node for k in out if k.arrivals):
                    self.association.repeat.record(c.passed)
        if decision is None or not decision.far_alike or not out:
            return
        visit = out[0].visit  # the likeliest interpretation's node for the arrival
        a = decision.far_alike[0]
        slots = [0] * len(visit.slot_of)
        for m, own in enumerate(visit.slot_of):
            slots[own] = a.alignment.slot_of[m]
        self._far_alias[visit.node] = (a.node, tuple(slots), set())


def straightest_way(slot_angles: np.ndarray, entry: int) -> int | None:
    """The slot a robot that entered a node through ``entry`` leaves by when it drives on
    without turning (the least turn from its heading, ``slot_angles[entry] + pi``), or
    ``None`` at a dead end."""
    angles = np.asarray(slot_angles, dtype=float)
    if len(angles) < 2:
        return None
    turn = np.abs(wrap(angles - angles[entry] - math.pi))
    turn[entry] = np.inf
    return int(np.argmin(turn))


def ways_through(slot_angles: np.ndarray, way: int, tol: float = 0.0) -> list[int]:
    """The slots a drive through a node undetected may have joined to ``way``: the
    straightest ways on from ``way`` (a drive that entered through it), and every slot whose
    straightest way on is ``way`` (a drive that left through it), where "straightest" is
    the least turn up to ``tol`` (radians: the map's slot angles are noisy, and a stem of a
    T has two arms about equally straight). One slot where the node is symmetric and
    ``tol`` small; more where it is not."""
    angles = np.asarray(slot_angles, dtype=float)
    k = len(angles)
    if k < 2:
        return []
    turn = np.abs(wrap(angles[None, :] - angles[:, None] - math.pi))  # [from, to]
    np.fill_diagonal(turn, np.inf)
    least = turn.min(axis=1)
    on = [
        s
        for s in np.argsort(turn[way], kind="stable")
        if s != way and turn[way, s] <= least[way] + tol
    ]
    back = [s for s in range(k) if s != way and turn[s, way] <= least[s] + tol]
    return [int(s) for s in dict.fromkeys([*on, *back])]


def _link(
    h: MapHypothesis,
    m: _Move,
    node: int,
    entry: int,
    hang: tuple[int, int] | None,
    length: float | None,
    tail: tuple[int, int, int, float] | None,
) -> None:
    """The arrival's edge into slot ``entry`` of ``node`` from ``hang`` (default: the
    departure slot; ``length`` default the traversal's), and the ``tail`` link ``(slot of
    node, far node, its slot, length)``, if any."""
    a, slot = hang if hang is not None else (m.visit.node, m.depart_slot)
    h.belief.link(a, slot, node, entry, traversal_length(m.t) if length is None else length)
    if tail is not None:
        on, far, far_entry, rest = tail
        h.belief.link(node, on, far, far_entry, rest)


def _entry_taken(h: MapHypothesis, node: int, alignment: Alignment, index: int) -> bool:
    """Whether the slot ``alignment`` enters ``node`` through is explored in ``h`` (a branch
    the node has no slot for, :data:`NO_SLOT`, is not)."""
    entry = alignment.entry_slot(index)
    return entry != NO_SLOT and h.belief.is_explored(node, entry)


__all__ = ["HypothesisStepper", "straightest_way"]
