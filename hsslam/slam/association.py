"""Association of an arrival through an unexplored edge, in one map hypothesis: MLDA's layers
over the hypothesis' open nodes, then what to make of the hypotheses that passed.

Two rules, by ``multi_hypothesis``:

- **single** (the paper's, with a deferral): the new-place test removes matches that explain
  the odometry worse than an unmapped look-alike place; one left is a match; several are
  ranked by likelihood (odometry ``-d2/2`` and the scan's log p-value) and the best is taken
  when it is ``defer_ratio`` times likelier than the runner-up; otherwise the arrival becomes a
  new node and is counted ``ambiguous``.
- **multi**: every hypothesis that passed the scan layer, and "a new place", are
  interpretations, each scored by the log-likelihood of the arrival's odometry and scan:
  ``log N(e; 0, S) - log f`` for a match, ``log lambda`` for a new place (``lambda`` the
  density of places, ``f`` the look-alike rate of scans). Interpretations less likely than the
  best by more than ``hypothesis_ratio`` are dropped; the rest become map hypotheses
  (:mod:`hsslam.slam.tracker`).

  Why the scan term sits on the match. The scan of a new place passes the test against a
  mapped node with probability ``f``, the scan of the same place with probability about 1: so
  against the common factor ``f`` (the chance of seeing such a scan at all), a match gains
  ``-log f`` and a new place nothing, *whether or not some node passed*. Charging ``log f`` to
  the new place instead is the same ranking within one arrival, but not across hypotheses: a
  hypothesis whose arrival had no look-alike candidate then got ``log lambda`` while one that
  had a candidate got ``log(lambda f)`` for the same new place, ``-log f`` (1.8 nats at
  ``f = 0.16``) for nothing. On the identical-block world at u = 0.2 that bias let wrong
  hypotheses pull ahead of the true one until the ratio pruned it: 5 of 10 seeds mapped right
  with it, the 5 that failed map right without it. Where scans are unique (``f = 0``) a
  passing scan is the same place: the new place is then not an interpretation.

  Where the world repeats, a new place reached from a place that looked like a mapped node,
  whose scan passes against that node's neighbour through the corresponding edge (a
  :class:`Continuation`), also earns the repeat credit of
  :class:`~hsslam.associate.novelty.RepeatModel` (``repeat_credit``): look-alikes of copied
  blocks come in chains, and counting each as an independent chance favoured the map that took
  the copy for the block.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from hsslam.associate import Alignment, Candidate, Decision, NodeSignature, mlda
from hsslam.associate.deterministic import deterministic_alignments
from hsslam.associate.mlda import ScanCache
from hsslam.associate.novelty import (
    EdgePrior,
    NewPlaceModel,
    RepeatModel,
    close_pairs,
    coincidence_terms,
    log_same_edge,
    log_vacancy,
    place_density,
)
from hsslam.associate.odometry import GraphOdometryTest
from hsslam.associate.scan import (
    SCAN_SIGMA_OFFSET,
    clutter_outliers,
    profile_distances,
    scan_descriptor,
    scan_probability,
)
from hsslam.config import SLAMConfig
from hsslam.robot.records import Observation, Scan, Traversal
from hsslam.slam.frontend import ArrivalFrontend
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.records import Visit, traversal_length

#: Mapped nodes scan-tested by :meth:`Association.recognized`, the nearest by descriptor: the
#: descriptor only ranks (the same place is the nearest by far where scans are unique), and
#: each test costs about 2 ms.
RECOGNITION_CANDIDATES = 2
#: A coincidence term above ``-EXCLUSION_NEGLIGIBLE`` nats is dropped from a hypothesis'
#: ledger (:meth:`Association.exclusion_delta`): its pair is places apart.
EXCLUSION_NEGLIGIBLE = 1e-6

#: A known move's scan test, asked only whether it fails (p <= gamma_s, where scans are
#: unique), stops at the first round whose p exceeds this: true known moves pass at p near 1
#: from the first round, and the rounds left would only lower the statistic.
KNOWN_SCAN_ACCEPT = 0.5


@dataclass(frozen=True)
class Interpretation:
    """One way to read an arrival: a match to ``node`` under ``alignment``, or a new place
    (``node`` None), with the log-likelihood it adds to its hypothesis' score."""

    node: int | None
    alignment: Alignment | None
    log_likelihood: float


@dataclass(frozen=True)
class Continuation:
    """Where an arrival continues a look-alike: the robot left a node made as a new place
    that looks like mapped node ``of`` (:attr:`MapHypothesis.alias`), through the edge whose
    counterpart there leads to ``node``; ``alignment`` is the arrival's at ``node`` through
    that edge's entry, ``passed`` whether its scan passes the test there."""

    of: int
    node: int
    alignment: Alignment
    passed: bool
    #: The slot of ``of`` whose edge leads to ``node`` (-1 where not known).
    slot: int = -1


class Association:
    """MLDA over a hypothesis' candidates, and the rule for what passes."""

    def __init__(
        self,
        config: SLAMConfig,
        frontend: ArrivalFrontend,
        range_sigma: float,
        new_place: NewPlaceModel,
    ) -> None:
        self.config = config
        self.cfg = config.association
        self.frontend = frontend
        self.range_sigma = float(range_sigma)
        #: The scan test's offset prior: a cell-sized stop error, and two stops' error
        #: (``association.stop_sigma``) apart.
        self.sigma_offset = math.hypot(SCAN_SIGMA_OFFSET, math.sqrt(2.0) * self.cfg.stop_sigma)
        #: Stops apart see past different corners: the scan test then leaves out what the
        #: stored stop could not have seen (``scan_test``'s ``visibility``).
        self.scan_visibility = self.cfg.stop_sigma > 0.0
        #: The scan test's outlier share for the robot's stated clutter
        #: (``association.scan_clutter``).
        self.scan_outliers = clutter_outliers(self.cfg.scan_clutter)
        self.angle_tol = config.resolved_angle_tolerance(frontend.angle_sigma)
        self.new_place = new_place
        #: How often the world repeats around a look-alike (``association.repeat_credit``).
        self.repeat = RepeatModel()
        self._scans = ScanCache()
        #: p-values of known moves' scan tests stopped early (:data:`KNOWN_SCAN_ACCEPT`).
        self._accepted = ScanCache()
        # Each hypothesis' known edge lengths, place density and vacancy for the current
        # arrival (its map does not change between MLDA and the interpretations), keyed by
        # identity and holding the hypothesis.
        self._arrival: object | None = None
        self._lengths: dict[int, tuple[MapHypothesis, list[float]]] = {}
        self._densities: dict[int, tuple[MapHypothesis, float | None]] = {}
        self._vacancies: dict[int, tuple[MapHypothesis, float]] = {}
        #: Stored scans' descriptors by the scan's identity (the scan held, so its id stays
        #: its own).
        self._descriptors: dict[int, tuple[Scan, np.ndarray | None]] = {}

    def decide(
        self,
        h: MapHypothesis,
        t: Traversal,
        visit: Visit,
        depart_slot: int,
        odo: np.ndarray,
        cov: np.ndarray,
        candidates: list[Candidate] | None = None,
    ) -> Decision:
        """MLDA's decision for this arrival in hypothesis ``h`` (reads ``h``, changes
        nothing), over ``candidates`` when given (else the open nodes, :meth:`candidates`)."""
        cfg = self.cfg
        if t.arrival is not self._arrival:
            self._arrival, self._lengths = t.arrival, {}
            self._densities, self._vacancies = {}, {}
        dof = cfg.innovation_dof if cfg.multi_hypothesis and cfg.innovation_dof else math.inf
        test = self.frontend.odometry_test(h.graph, visit, odo, cov, t.arrival.degree, dof)
        far_tests = cfg.far_scan_tests if cfg.new_place_test else 0
        if candidates is not None:
            # A second decision of this arrival in h (over other nodes): its own decision
            # has set the vacancy and teaches the look-alike rate.
            far_tests = 0
        else:
            if cfg.multi_hypothesis and cfg.new_place_prior == "edges":
                self._vacancies[id(h)] = (h, self._log_vacancy(h, test, t.arrival.degree))
            candidates = self.candidates(h, visit.node, depart_slot)
            if cfg.degree_errors > 0.0:
                candidates += self._missing_branch_candidates(h, t, visit.node, candidates)
        return mlda(
            t.arrival,
            candidates,
            test,
            angle_tol=self.angle_tol,
            sigma_range=self.range_sigma,
            sigma_offset=self.sigma_offset,
            scan_outliers=self.scan_outliers,
            scan_visibility=self.scan_visibility,
            gamma_o=cfg.gamma_o,
            gamma_s=cfg.gamma_s,
            use_scan=cfg.scan_test,
            log_new_place=self.log_new_place(h),
            far_scan_tests=far_tests,
            scan_cache=self._scans,
            misread=cfg.degree_errors > 0.0,
        )

    def _missing_branch_candidates(
        self, h: MapHypothesis, t: Traversal, here: int, offered: list[Candidate]
    ) -> list[Candidate]:
        """Closed nodes the arrival may enter through a branch they were made without
        (``association.degree_errors``): one slot fewer than the arrival's edges, of its type,
        within twice the traversal's length of the departure (the odometry gate decides;
        this only bounds its work). Offered with no entry slot
        (:func:`~hsslam.associate.deterministic.misread_alignments`' ``new_entry``)."""
        obs = t.arrival
        taken = {c.node for c in offered}
        return [
            Candidate(node, sig, ())
            for node in nodes_within(h, here, 2.0 * traversal_length(t))
            if node not in taken
            and (sig := h.signatures[node]).degree == obs.degree - 1
            and sig.node_type == obs.node_type
        ]

    def misread_penalty(self, alignment: Alignment) -> float:
        """``log(degree_errors / 2)`` for each branch ``alignment`` takes as misread (one
        kind of misread of the two, at the stated rate); 0 for an exact alignment."""
        n = alignment.misread
        return n * math.log(0.5 * self.cfg.degree_errors) if n else 0.0

    def candidates(self, h: MapHypothesis, here: int, depart_slot: int) -> list[Candidate]:
        """Open nodes with an unexplored slot the robot may have entered through (RNNA's
        point: only open nodes can be reached through an unexplored edge). The naive variant
        (``candidates="all"``) offers every mapped node with no slot restriction."""
        if self.config.naive.candidates == "all":
            return [Candidate(n, h.signatures[n], None) for n in h.belief.node_ids]
        out = []
        for node in h.belief.open_nodes():
            entries = [
                s for s in h.belief.unexplored_slots(node) if node != here or s != depart_slot
            ]
            if entries:
                out.append(Candidate(node, h.signatures[node], tuple(entries)))
        return out

    def log_new_place(self, h: MapHypothesis) -> float | None:
        """``log(lambda * f)`` for MLDA's new-place test, or ``None`` while it cannot reject
        anything (off, too few tests, or ``f`` still 0: the map's density is then not needed)."""
        cfg = self.cfg
        if not (cfg.new_place_test and cfg.scan_test and self.new_place.active):
            return None
        density = self._density(h)
        return None if density is None else self.new_place.log_threshold(density)

    def _log_vacancy(self, h: MapHypothesis, test: GraphOdometryTest, degree: int) -> float:
        """``log P(no mapped place where the arrival is)`` in ``h``
        (:func:`~hsslam.associate.novelty.log_vacancy`): two places closer than half the
        10th-percentile edge are one; nodes within that plus the median edge are asked."""
        lengths = self._edge_lengths(h)
        if len(lengths) < 5:
            return 0.0
        radius = 0.5 * float(np.percentile(lengths, 10))
        z, r = test.measurement(Alignment(0.0, tuple(range(degree)), 0.0))
        reach = radius + float(np.median(lengths))
        return log_vacancy(h.graph, test.depart_node, z, r, radius, reach)

    def exclusion_delta(self, h: MapHypothesis) -> float:
        """Re-evaluate, under ``h``'s current posterior, the coincidence terms of its map
        nodes (:func:`~hsslam.associate.novelty.coincidence_terms`): the pairs whose
        estimates are closer than the 10th-percentile edge (twice the vacancy's radius) and
        those charged before; stores them in ``h.exclusion`` and returns the change of their
        sum (what ``h``'s score gains, a negative number where two nodes came together).
        The radius is the arrival's: ``_edge_lengths`` lists a hypothesis' edges once per
        arrival, so one advanced in place is measured without the edge it just drove (the
        pinned runs hold that; asking the belief afresh moves them)."""
        lengths = self._edge_lengths(h)
        if len(lengths) < 5:
            return 0.0
        radius = 0.5 * float(np.percentile(lengths, 10))
        pairs = close_pairs(h.graph, 2.0 * radius) | set(h.exclusion)
        terms = coincidence_terms(h.graph, sorted(pairs), radius)
        # Pairs apart again (a term above -1e-6 nats) are let go, as if never charged.
        kept = {k: v for k, v in terms.items() if v < -EXCLUSION_NEGLIGIBLE}
        delta = sum(kept.values()) - sum(h.exclusion.values())
        h.exclusion = kept
        return delta

    def _edge_lengths(self, h: MapHypothesis) -> list[float]:
        """The hypothesis' known edge lengths (metres), listed once per arrival."""
        hit = self._lengths.get(id(h))
        if hit is not None and hit[0] is h:
            return hit[1]
        lengths = list(h.belief.edge_lengths())
        self._lengths[id(h)] = (h, lengths)
        return lengths

    def _spacing(self, h: MapHypothesis) -> float | None:
        """The median known edge length (metres), or None without edges."""
        lengths = self._edge_lengths(h)
        return float(np.median(lengths)) if lengths else None

    def _density(self, h: MapHypothesis) -> float | None:
        """Places per m^2 per radian from the hypothesis' map (None while it is too small
        for a hull, or has no edge); computed once per hypothesis and arrival."""
        hit = self._densities.get(id(h))
        if hit is not None and hit[0] is h:
            return hit[1]
        spacing = self._spacing(h)
        density = None if spacing is None else place_density(h.graph.estimates()[:, :2], spacing)
        self._densities[id(h)] = (h, density)
        return density

    # --- single-hypothesis rule -------------------------------------------------------------
    def single(self, decision: Decision) -> tuple[tuple[int, Alignment] | None, str]:
        """The match to take (or None) and the outcome label, by the single rule."""
        if decision.kind != "ambiguous":
            return decision.match, decision.kind
        match = self._resolve_ambiguity(decision)
        return match, ("match" if match is not None else "ambiguous")

    def _resolve_ambiguity(self, decision: Decision) -> tuple[int, Alignment] | None:
        """The likeliest hypothesis when it beats the runner-up by ``defer_ratio``."""
        passing = decision.passing
        if not self.cfg.defer_ambiguous or len(passing) < 2:
            return None
        scores = sorted(
            (
                -0.5 * h.d2
                + (math.log(h.p_scan) if h.p_scan == h.p_scan and h.p_scan > 0 else 0.0),
                k,
            )
            for k, h in enumerate(passing)
        )
        (best, k_best), (second, _) = scores[-1], scores[-2]
        if best - second >= math.log(self.cfg.defer_ratio):
            h = passing[k_best]
            return h.node, h.alignment
        return None

    # --- multi-hypothesis rule --------------------------------------------------------------
    def interpretations(
        self,
        h: MapHypothesis,
        decision: Decision,
        log_edge: float | None = None,
        chain: Continuation | None = None,
        shape: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[list[Interpretation], float]:
        """Every interpretation within ``hypothesis_ratio`` of the likeliest, best first
        (matches in MLDA's order, then the new place), and the score of a new node: the
        edge prior's density ``log_edge`` of this traversal's odometry mixed with
        ``log lambda`` (:class:`~hsslam.associate.novelty.EdgePrior`; ``log lambda`` alone
        without it, see :meth:`log_place`), and, when the arrival is a passing
        :class:`Continuation` (``chain``) of a look-alike, the repeat credit
        (:meth:`~hsslam.associate.novelty.RepeatModel.credit`)."""
        matches = [
            Interpretation(
                m.node,
                m.alignment,
                _finite(m.log_likelihood) + self.misread_penalty(m.alignment),
            )
            for m in decision.scanned
        ]
        matches += self._near_misses(decision)
        log_place = EdgePrior.mix(log_edge, self.log_place(h))
        log_odometry = log_place
        vacancy = self._vacancies.get(id(h))
        if log_edge is not None and vacancy is not None and vacancy[0] is h:
            log_place += vacancy[1]
        f = self._look_alike() if self.cfg.scan_test else 1.0
        if chain is not None and chain.passed and self.cfg.repeat_credit:
            log_place += self.repeat.credit(f, self._copy_odometry(h, chain, shape, log_odometry))
        new = log_place
        if f > 0.0:
            bonus = -math.log(f)
            matches = [replace(i, log_likelihood=i.log_likelihood + bonus) for i in matches]
        elif matches:
            new = -math.inf
        out = [*matches, Interpretation(None, None, new)]
        best = max(i.log_likelihood for i in out)
        floor = best - math.log(self.cfg.hypothesis_ratio)
        kept = [i for i in out if i.log_likelihood >= floor and i.log_likelihood > -math.inf]
        return sorted(kept, key=lambda i: -i.log_likelihood), log_place

    def _copy_odometry(
        self,
        h: MapHypothesis,
        chain: Continuation,
        shape: tuple[np.ndarray, np.ndarray] | None,
        log_new: float,
    ) -> float:
        """``log r`` of the repeat credit (``association.repeat_odometry``): the density of
        this drive's edge-frame odometry ``shape`` under "the same edge as the counterpart's
        latest drive" over ``log_new``, the new place's odometry density; 0 (the scan's
        credit alone) without the option, the shape, or a drive out of the counterpart."""
        if not self.cfg.repeat_odometry or shape is None:
            return 0.0
        known = h.edge_shapes.get((chain.of, chain.slot))
        if known is None:
            return 0.0
        return log_same_edge(shape[0], shape[1], known[0], known[1]) - log_new

    def known_scan(self, obs: Observation, signature: NodeSignature, heading: float) -> float:
        """The scan's log-likelihood ratio, against "a new place", of an arrival that a
        hypothesis says is the mapped node with ``signature`` (a known move), as a match
        scores it: ``-log f`` when the scan passes the test at the known alignment's
        ``heading``, and ``log(p_scan / gamma_s)`` less where it fails (down to the near-miss
        floor, or with ``scan_failure_floor`` to a clear failure's ``log(gamma_s / (1 -
        f))``). 0 where scans are unique (``f = 0``) or the scan test is off.

        Why. Every arrival at a mapped place, a match or a known move alike, repeats that
        place's scan, which a new place would pass only with probability ``f``. Scored on the
        match alone, a hypothesis that took a true revisit for a new place (and then finds
        its "new" region's places as matches) earned ``-log f`` (1.9-2.7 nats on the
        identical-block world, ``f`` 0.07-0.15) for each arrival that the true hypothesis
        drove as a known move and earned nothing for.
        """
        cfg = self.cfg
        f = self._look_alike() if cfg.scan_test else 0.0
        if f <= 0.0 or f >= 1.0:  # (1: before any test, every place may pass: no evidence)
            return 0.0
        p = self._scan_p(obs, signature, heading)
        score = -math.log(f)
        if p > cfg.gamma_s:
            return score
        if cfg.scan_failure_floor:
            near = score + math.log(p / cfg.gamma_s) if p > 0.0 else -math.inf
            return max(near, _clear_failure(cfg.gamma_s, f))
        return score + math.log(max(p, cfg.scan_near_miss * cfg.gamma_s) / cfg.gamma_s)

    def continuation(
        self, h: MapHypothesis, node: int, depart_slot: int, obs: Observation
    ) -> Continuation | None:
        """Whether the arrival ``obs``, reached from ``node`` through its slot
        ``depart_slot``, continues a look-alike: ``node`` looks like mapped node ``X``
        (:attr:`MapHypothesis.alias`) and the counterpart of ``depart_slot`` at ``X`` is
        explored, to ``X'``; then the arrival is scan-tested against ``X'`` at the heading
        its entry slot fixes. ``None`` where ``node`` has no look-alike, the counterpart is
        unexplored, the arrival cannot be ``X'`` (another degree or type), or the scan test
        is off."""
        alias = h.alias.get(node)
        if alias is None or not self.cfg.scan_test or depart_slot >= len(alias[1]):
            return None
        return self.counterpart(h, alias[0], alias[1][depart_slot], obs)

    def counterpart(
        self, h: MapHypothesis, of: int, slot: int, obs: Observation
    ) -> Continuation | None:
        """``obs`` scan-tested against the node at the other end of slot ``slot`` of mapped
        node ``of`` in ``h`` (entered through that edge's slot there); ``None`` where the
        slot is unexplored or the arrival cannot be that node, and where ``of`` has no such
        slot (a node number of another hypothesis' map, from the repeat rate's tests)."""
        if of not in h.signatures or not 0 <= slot < h.belief.degree(of):
            return None
        there = h.belief.neighbour(of, slot)
        if there is None:
            return None
        other, entry = there
        alignment = self.frontend.known_alignment(obs, h.signatures[other], entry)
        if alignment is None:
            return None
        p = self._scan_p(obs, h.signatures[other], alignment.heading)
        return Continuation(of, other, alignment, p > self.cfg.gamma_s, slot)

    def recognized(self, h: MapHypothesis, obs: Observation, decision: Decision) -> bool:
        """Whether an arrival that MLDA matched to nothing passes the scan test against a
        mapped node MLDA did not test (one of the :data:`RECOGNITION_CANDIDATES` nearest by
        :func:`~hsslam.associate.scan.scan_descriptor` among the nodes of its degree and
        type, under each alignment of the deterministic layer). Only asked where scans are
        shown unique: there such a pass says the robot is at that node, and the hypothesis
        that put it elsewhere (or made the node's way in explored) is wrong.

        Why. A wrong closure that bends the map can leave the true revisits outside MLDA's
        candidates altogether (their entry slots explored in the bent map): varied world,
        u = 0.2, sweep seed index 6, five injected: the third was never undone, 306
        revisits missed, and no far scan test met the true node."""
        if decision.passing:
            return False
        mine = scan_descriptor(obs.scan)  # (not kept: an arrival's scan is asked once)
        if mine is None:
            return False
        tested = {x.node for x in decision.tested}
        nodes, descriptors = [], []
        for node, sig in h.signatures.items():
            if node in tested or sig.node_type != obs.node_type:
                continue
            if sig.slot_angles.size != obs.degree:
                continue
            d = self._descriptor(sig.scan)
            if d is not None:
                nodes.append(node)
                descriptors.append(d)
        if not nodes:
            return False
        distance = np.linalg.norm(np.asarray(descriptors) - mine, axis=1)
        for k in np.argsort(distance, kind="stable")[:RECOGNITION_CANDIDATES]:
            sig = h.signatures[nodes[int(k)]]
            for alignment in self._likeliest(obs, sig):
                if self._scan_p(obs, sig, alignment.heading) > self.cfg.gamma_s:
                    return True
        return False

    def _likeliest(self, obs: Observation, sig: NodeSignature) -> list[Alignment]:
        """The deterministic layer's alignments of ``obs`` with ``sig`` that a recognition
        scan-tests: the one whose heading brings the range profiles closest
        (:func:`~hsslam.associate.scan.profile_distances`) where both scans are full turns,
        every one otherwise.

        Why. A recognition is asked at every arrival MLDA matched to nothing, and nearly
        always fails at every alignment: a + crossing's four scan tests were most of its
        cost (varied world, u = 0.2, seed 0: 365 recognitions, a ninth of the run). At
        the same place the true heading's profile is the nearest by far."""
        alignments = deterministic_alignments(obs, sig, self.angle_tol)
        if len(alignments) < 2:
            return alignments
        costs = profile_distances(obs.scan, [a.heading for a in alignments], sig.scan)
        if costs is None:
            return alignments
        return [alignments[int(np.argmin(costs))]]

    def _descriptor(self, scan: Scan) -> np.ndarray | None:
        hit = self._descriptors.get(id(scan))
        if hit is None:
            hit = (scan, scan_descriptor(scan))
            self._descriptors[id(scan)] = hit
        return hit[1]

    def known_scan_fails(self, obs: Observation, signature: NodeSignature, heading: float) -> bool:
        """Whether a known move's scan contradicts the hypothesis that says the arrival is the
        mapped node with ``signature``: where scans are unique (the look-alike rate ``f`` is
        0) and the scan fails its test at the known alignment's ``heading`` (p at most
        ``gamma_s``). False where the scan test is off or places look alike (there a failed
        scan is scored, :meth:`known_scan`, not flagged).

        Why. Where every place's scan is its own, the scan of a known move is the check that
        the map put the robot where it is: a wrong closure sends the next known moves to
        another place's node, whose scan fails (varied world, u = 0.2, seed 0, five injected
        false closures: each of the three the back end kept was followed within two arrivals
        by known moves with p_scan = 0, while no true known move of the run, or of seed 1's
        638, failed). Without it nothing checked them: a known move's gate passes (p 0.1-0.6
        there) and a lone hypothesis is not scored."""
        cfg = self.cfg
        if not cfg.scan_test or self.new_place.shown_alike > 0.0:
            return False
        # Only whether it fails is asked: a test passing clearly at some round stops there
        # (a known move is nearly always the place, p near 1 from the first round).
        return self._scan_p(obs, signature, heading, accept=KNOWN_SCAN_ACCEPT) <= cfg.gamma_s

    def _scan_p(
        self,
        obs: Observation,
        signature: NodeSignature,
        heading: float,
        accept: float | None = None,
    ) -> float:
        """The scan test's p of the arrival against ``signature`` at ``heading`` (cached with
        MLDA's): a known move's, or a recognition's. With ``accept`` the test may stop at the
        first round whose p exceeds it (:func:`~hsslam.associate.scan.scan_test`); such a p
        is kept apart, so that no caller asking for the full test reads it, while a test that
        ran every round is the full one and shared."""
        key = (signature.scan, heading)
        p = self._scans.get(obs.scan, key)
        if p is None and accept is not None:
            p = self._accepted.get(obs.scan, key)
        if p is None:
            p = scan_probability(
                obs.scan,
                heading,
                signature.scan,
                self.range_sigma,
                sigma_offset=self.sigma_offset,
                outliers=self.scan_outliers,
                visibility=self.scan_visibility,
                accept=accept,
            )
            early = accept is not None and p > accept
            (self._accepted if early else self._scans).put(obs.scan, key, p)
        return p

    def _look_alike(self) -> float:
        """``f`` as matches and known moves are scored: 0 where scans are shown unique
        (:attr:`~hsslam.associate.novelty.NewPlaceModel.unique`), the look-alike rate's
        lower bound (with ``look_alike_score: mean`` its posterior mean) where a look-alike
        has been seen, and its upper bound while neither is
        shown (with ``doubt_unique_scans`` the last two also where scans are shown unique).

        Why the upper bound before either is shown. Taking ``f`` as 0 until a look-alike is
        seen made the first passing scan a certain match, however few tests stood behind
        that certainty: identical blocks, sparse layout, u = 0.2, sweep seed index 0 took a
        look-alike for a revisit at traversal 47 after 3 tests against other places (none
        passed; the upper bound was 0.54), kept it alone, and ended at the map-growth limit.
        Doubted, "a new place" stays an interpretation beside such a match until the tests
        show one way or the other."""
        new_place = self.new_place
        if new_place.unique and not self.cfg.doubt_unique_scans:
            return 0.0
        f = new_place.look_alike
        if f <= 0.0:
            return new_place.look_alike_upper
        return new_place.look_alike_mean if self.cfg.look_alike_score == "mean" else f

    @property
    def doubting(self) -> bool:
        """Whether a passing scan is in doubt only for want of tests
        (:attr:`~hsslam.associate.novelty.NewPlaceModel.in_doubt`; not with
        ``doubt_unique_scans``, which doubts for good): see :attr:`MapHypothesis.doubted`."""
        return self.cfg.scan_test and not self.cfg.doubt_unique_scans and self.new_place.in_doubt

    def _near_misses(self, decision: Decision) -> list[Interpretation]:
        """Matches that passed the odometry and narrowly failed the scan test
        (``p_scan > scan_near_miss * gamma_s``), kept where places are shown to look alike
        (``f > 0``), scored with ``log(p_scan / gamma_s)`` on top of the odometry's.

        Where look-alikes abound the scan says little about *which* place this is, and a
        true revisit whose scan test falls just short of ``gamma_s`` (sensor noise, a stop
        off the meet point) would otherwise leave "new" as the only interpretation: a
        duplicate node that no later evidence can undo (warehouse032 at u = 0.05: a true
        match at d2 = 3.0 with p_scan = 7.6e-4). Where scans tell places apart (``f = 0``)
        nothing changes."""
        cfg = self.cfg
        f = self.new_place.shown_alike
        if f <= 0.0 or (cfg.scan_near_miss >= 1.0 and not cfg.scan_failure_floor):
            return []
        if cfg.scan_failure_floor:
            # Scored after the match's -log f is added (interpretations): the floor is then
            # the clear failure's log(gamma_s / (1 - f)).
            floor = _clear_failure(cfg.gamma_s, f) + math.log(f)
            return [
                Interpretation(
                    m.node,
                    m.alignment,
                    _finite(m.log_likelihood)
                    + max(math.log(m.p_scan / cfg.gamma_s) if m.p_scan > 0 else -math.inf, floor),
                )
                for m in decision.scan_missed
            ]
        floor = cfg.scan_near_miss * cfg.gamma_s
        return [
            Interpretation(
                m.node,
                m.alignment,
                _finite(m.log_likelihood) + math.log(m.p_scan / cfg.gamma_s),
            )
            for m in decision.scan_missed
            if m.p_scan > floor
        ]

    def log_place(self, h: MapHypothesis) -> float:
        """``log lambda``: the log density of an unmapped place's pose (per m^2 per radian),
        from the hypothesis' own map (one place per square of the median edge while the map
        is too small for a hull)."""
        density = self._density(h)
        if density is None:
            spacing = self._spacing(h) or 1.0
            density = 1.0 / (spacing * spacing * 2.0 * math.pi)
        return math.log(density)


def _clear_failure(gamma_s: float, f: float) -> float:
    """``log(gamma_s / (1 - f))``: how much likelier a clear scan failure is for the same
    place (probability ``gamma_s``) than for another (``1 - f``); ``-inf`` at ``gamma_s`` 0
    (no scan fails then)."""
    return math.log(gamma_s) - math.log1p(-f) if gamma_s > 0.0 else -math.inf


def nodes_within(h: MapHypothesis, here: int, reach: float) -> list[int]:
    """``h``'s map nodes (``here`` among them) whose position estimates are within ``reach``
    metres of ``here``'s, in id order: where a traversal of about ``reach / 2`` from ``here``
    can end."""
    at = h.graph.estimate(here)
    out = []
    for node in h.belief.node_ids:
        pose = h.graph.estimate(node)
        if math.hypot(pose.x() - at.x(), pose.y() - at.y()) <= reach:
            out.append(node)
    return out


def _finite(value: float) -> float:
    """A NaN log-likelihood (a test that does not give one) counts as impossible."""
    return value if value == value else -math.inf


__all__ = ["Association", "Continuation", "Interpretation"]
