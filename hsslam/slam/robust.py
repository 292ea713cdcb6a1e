"""The robust associator: every deterministic candidate as a robust loop closure.

What a SLAM researcher would try instead of MLDA's hard decisions (issue 16): at an arrival
through an unexplored edge, the best ``robust_candidates`` hypotheses of the deterministic
layer (open nodes and slot alignments, ranked by the odometry's Mahalanobis distance ``d2``
against the map's pose graph; no ``gamma_o`` gate, no scan test) go into a pose graph as
candidate closures, and a robust back end (:func:`hsslam.backend.robust.optimize_robust`:
DCS, GNC-TLS, switchable constraints or PCM) decides which of them it keeps.

The robust graph (one per run; the robust associator runs a single map hypothesis) has one
``Pose2`` per *visit*, the robot's pose at each node it reached (map frame, metres and
radians), as robust pose-graph SLAM has one per keyframe:

- trusted: a gauge prior on the start, one odometry factor per traversal (robot frame, the
  odometry model's covariance), and a *tie* for every known move (the robot drove a mapped
  edge, so it is at the node the map says: its pose is tied to the node's first visit, the
  relative pose a pure rotation by the difference of the two headings in the node frame);
- candidate closures: the same kind of tie from an exploring arrival to each candidate's
  first visit, position sigma ``robust_tie_sigma`` (metres), heading variance that of the
  two fitted headings.

Every exploring arrival re-optimises the whole graph (batch, from the previous solution).

What the exploration plans on. The map (:class:`~hsslam.explore.MapBelief`, the pose graph
of map nodes) is decided at the arrival: after its re-optimisation, the kept closure of this
arrival with the highest weight (ties: the smallest residual) makes it a match to that node;
none kept makes it a new node. That decision is final for the topology: later
re-optimisations may drop a closure that was kept, or keep one that was dropped (a *flip*),
and the map is not rewritten (a known move then ties the robot by the map's topology, which
is why known-move ties are trusted: they are consequences of the map the robot planned on,
not data associations). So "undecided" does not exist for the planner: the currently kept
set decides each arrival once.

How the metrics score it. The arrivals are recorded as MLDA's are (``match`` or ``new``, the
map node), and ``hsslam.eval`` scores them the same way: the topology the exploration used.
The flips are counted separately (``summary.json`` ``robust``: closures offered, kept at the
end, arrivals whose final verdict differs from the one acted on, optimiser CPU).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from hsslam.associate import Alignment, Decision
from hsslam.associate.deterministic import alignments_per_candidate, heading_variance
from hsslam.backend.robust import RobustKernel, RobustResult, RobustSettings, optimize_robust
from hsslam.config import SLAMConfig
from hsslam.odometry import OdometryModel
from hsslam.records import Arrival
from hsslam.robot.records import Traversal
from hsslam.slam.association import Association
from hsslam.slam.frontend import ArrivalFrontend
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.mapping import MapBackEnd
from hsslam.slam.records import Visit

_GAUGE = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-4]))
#: Added to every odometry covariance of the robust graph (m^2, m^2, rad^2): a zero-length
#: traversal must not make a singular factor.
_ODO_FLOOR = np.diag([1e-6, 1e-6, 1e-8])


@dataclass(frozen=True)
class RobustStats:
    """The robust back end's account of a run.

    Attributes
    ----------
    kernel
        The kernel used.
    closures
        Candidate closures offered (at most ``robust_candidates`` per exploring arrival).
    kept
        Closures kept by the final optimisation.
    kept_at_arrival
        Arrivals made a match when they were decided.
    flips
        Exploring arrivals whose verdict under the final optimisation (a match to which
        node, or new) differs from the one the exploration acted on.
    optimisations
        Robust optimisations run.
    cpu_s
        Process time spent in them (seconds).
    """

    kernel: str
    closures: int
    kept: int
    kept_at_arrival: int
    flips: int
    optimisations: int
    cpu_s: float


@dataclass
class _Candidate:
    """One candidate closure: the arrival it belongs to, the node it says this is, the
    alignment, and the tie factor in the robust graph."""

    arrival: int
    node: int
    alignment: Alignment
    factor: gtsam.BetweenFactorPose2


@dataclass
class _Graph:
    """The per-visit graph: trusted factors, the visits' poses, each map node's first visit
    (key, heading, heading variance), and the encoders of every odometry factor."""

    trusted: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)
    values: gtsam.Values = field(default_factory=gtsam.Values)
    anchors: dict[int, tuple[int, float, float]] = field(default_factory=dict)
    odometry: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (factor index, enc)
    visits: int = 0


class RobustAssociator:
    """Candidate closures, the robust optimisation, and the arrival's decision."""

    def __init__(
        self,
        config: SLAMConfig,
        frontend: ArrivalFrontend,
        association: Association,
        backend: MapBackEnd,
    ) -> None:
        cfg = config.association
        self.kernel = RobustKernel(cfg.robust_kernel)
        self.k = cfg.robust_candidates
        self.tie_var = cfg.robust_tie_sigma**2
        # The chi-square bound of a kept closure is MLDA's odometry gate: with the default
        # 0.99 (11.3) true closures of long loops at u = 0.1 were dropped (post-fit d2 12.4
        # on an 800 m world), as gamma_o = 1e-3 lost them for MLDA.
        self.settings = RobustSettings(p=1.0 - cfg.gamma_o)
        self.frontend = frontend
        self.association = association
        self.backend = backend
        self._g = _Graph()
        self._candidates: list[_Candidate] = []
        self._decided: dict[int, int | None] = {}  # arrival step -> node matched (None: new)
        self._pairs: dict[tuple[int, int], bool] = {}
        self._result: RobustResult | None = None
        self._stale = False
        self.optimisations = 0
        self.cpu_s = 0.0

    # --- the robust graph ---------------------------------------------------------------------
    def _start(self, h: MapHypothesis) -> None:
        visit = h.visits[0]
        self._g.trusted.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), _GAUGE))
        self._g.values.insert(0, gtsam.Pose2())
        self._g.anchors[visit.node] = (0, visit.heading, visit.heading_var)
        self._g.visits = 1

    def _advance(self, t: Traversal, odo: np.ndarray, cov: np.ndarray) -> int:
        """A new visit, one odometry factor from the last; returns its key."""
        g = self._g
        key = g.visits
        z = gtsam.Pose2(*np.asarray(odo, dtype=float))
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=float) + _ODO_FLOOR)
        g.odometry.append((g.trusted.size(), np.asarray(t.encoders)))
        g.trusted.add(gtsam.BetweenFactorPose2(key - 1, key, z, noise))
        g.values.insert(key, g.values.atPose2(key - 1).compose(z))
        g.visits += 1
        self._stale = True
        return key

    def _tie(self, node: int, key: int, heading: float, var: float) -> gtsam.BetweenFactorPose2:
        """The robot at visit ``key`` with ``heading`` in ``node``'s frame is at ``node``:
        its pose in the frame of the node's first visit is a rotation."""
        anchor, a_heading, a_var = self._g.anchors[node]
        cov = np.diag([self.tie_var, self.tie_var, max(a_var + var, 1e-8)])
        z = gtsam.Pose2(0.0, 0.0, heading - a_heading)
        return gtsam.BetweenFactorPose2(anchor, key, z, gtsam.noiseModel.Gaussian.Covariance(cov))

    def known(self, h: MapHypothesis, t: Traversal, odo: np.ndarray, cov: np.ndarray) -> None:
        """A move along a known edge (after the stepper applied it to ``h``): odometry and a
        trusted tie to the node the map says the robot is at."""
        if self._g.visits == 0:
            self._start(h)
        key = self._advance(t, odo, cov)
        visit = h.visit
        if visit.node in self._g.anchors:
            self._g.trusted.add(self._tie(visit.node, key, visit.heading, visit.heading_var))

    def reintegrate(self, odometry: OdometryModel) -> None:
        """Re-measure every odometry factor with a new odometry model."""
        g = self._g
        for index, encoders in g.odometry:
            old = g.trusted.at(index)
            odo, cov = odometry.relative_pose(encoders)
            noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov) + _ODO_FLOOR)
            keys = old.keys()
            g.trusted.replace(
                index, gtsam.BetweenFactorPose2(keys[0], keys[1], gtsam.Pose2(*odo), noise)
            )
        self._pairs.clear()  # PCM's pair tests were made against the old odometry
        self._stale = True

    # --- an exploring arrival -----------------------------------------------------------------
    def explore(
        self,
        h: MapHypothesis,
        t: Traversal,
        visit: Visit,
        depart_slot: int,
        odo: np.ndarray,
        cov: np.ndarray,
    ) -> None:
        """Offer the best candidates as closures, optimise, and apply the decision to ``h``."""
        if self._g.visits == 0:
            self._start(h)
        ranked, counts = self._rank(h, t, visit, depart_slot, odo, cov)
        key = self._advance(t, odo, cov)
        degree = t.arrival.degree
        var = heading_variance(self.frontend.angle_sigma, degree)
        first = len(self._candidates)
        for node, alignment in ranked:
            tie = self._tie(node, key, alignment.heading, var)
            self._candidates.append(_Candidate(t.step, node, alignment, tie))
        result = self._optimise()
        match = self._verdict(result, range(first, len(self._candidates)))
        counts["kept"] = sum(result.kept[first:])
        self._decided[t.step] = None if match is None else match[0]
        h.last_decision = Decision("match" if match else "new", match, (), counts)
        self._apply(h, t, visit, depart_slot, odo, cov, match, counts)
        if match is None:
            self._g.anchors[h.visit.node] = (key, h.visit.heading, h.visit.heading_var)

    def _rank(self, h, t, visit, depart_slot, odo, cov):
        """The best ``k`` deterministic hypotheses by ``d2``, and the layer counts."""
        cands = self.association.candidates(h, visit.node, depart_slot)
        per = alignments_per_candidate(
            t.arrival, [(c.signature, c.entry_slots) for c in cands], self.association.angle_tol
        )
        pairs = [(c.node, a) for c, aligns in zip(cands, per, strict=True) for a in aligns]
        test = self.frontend.odometry_test(h.graph, visit, odo, cov, t.arrival.degree)
        if pairs:
            test.prefetch(sorted({n for n, _ in pairs}))
        scored = sorted(((test(n, a)[0], i) for i, (n, a) in enumerate(pairs)))
        best = [pairs[i] for d2, i in scored if math.isfinite(d2)][: self.k]
        counts = {"candidates": len(cands), "deterministic": len(pairs), "robust": len(best)}
        return best, counts

    def _optimise(self) -> RobustResult:
        began = time.process_time()
        result = optimize_robust(
            self._g.trusted,
            self._g.values,
            [c.factor for c in self._candidates],
            self.kernel,
            self.settings,
            pair_cache=self._pairs,
        )
        self.cpu_s += time.process_time() - began
        self.optimisations += 1
        g = self._g
        values = gtsam.Values()
        for key in range(g.visits):
            values.insert(key, result.values.atPose2(key))
        g.values = values
        self._result, self._stale = result, False
        return result

    def _verdict(self, result: RobustResult, indices) -> tuple[int, Alignment] | None:
        """The kept closure of highest weight (smallest residual on ties) among ``indices``."""
        kept = [k for k in indices if result.kept[k]]
        if not kept:
            return None
        best = max(kept, key=lambda k: (result.weights[k], -result.residual_chi2[k]))
        return self._candidates[best].node, self._candidates[best].alignment

    def _apply(self, h, t, visit, depart_slot, odo, cov, match, counts) -> None:
        """The decision in the map: a closure (belief link and pose-graph factor) or a new
        node, as the stepper applies MLDA's."""
        index = t.arrival.arrival_index
        length = float(np.abs(t.encoders.sum(axis=1)).sum() / 2.0)
        if match is not None:
            node, alignment = match
            arrive = self.frontend.arrival_visit(node, alignment, t.arrival.degree)
            self.backend.close(h, t, visit, arrive, odo, cov, undo=False)
            h.belief.link(visit.node, depart_slot, node, alignment.entry_slot(index), length)
            h.arrive(Arrival(t.step, True, "match", node, dict(counts)), arrive, index)
            return
        node = self.backend.create_node(h, t.arrival)
        arrive = self.frontend.start_visit(node, t.arrival.degree)
        self.backend.add_factor(h, t, visit, arrive, odo, cov, new_node=True)
        h.belief.link(visit.node, depart_slot, node, index, length)
        h.open_after_new.append(h.belief.n_open())
        h.arrive(Arrival(t.step, True, "new", node, dict(counts)), arrive, index)

    # --- the account --------------------------------------------------------------------------
    def stats(self) -> RobustStats:
        """Closures, final verdicts against the ones acted on, and the optimiser's cost (a
        last optimisation first when moves were made since the latest)."""
        if self._candidates and (self._stale or self._result is None):
            self._optimise()
        result = self._result
        kept = sum(result.kept) if result is not None else 0
        flips = 0
        by_arrival: dict[int, list[int]] = {}
        for k, c in enumerate(self._candidates):
            by_arrival.setdefault(c.arrival, []).append(k)
        for step, decided in self._decided.items():
            final = None
            if result is not None and step in by_arrival:
                match = self._verdict(result, by_arrival[step])
                final = None if match is None else match[0]
            flips += final != decided
        return RobustStats(
            self.kernel.value,
            len(self._candidates),
            int(kept),
            sum(1 for d in self._decided.values() if d is not None),
            flips,
            self.optimisations,
            self.cpu_s,
        )


__all__ = ["RobustAssociator", "RobustStats"]
