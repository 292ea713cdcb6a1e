"""The map back end of one hypothesis: nodes, traversal factors, closures accepted or undone,
and re-integration of every factor after a re-calibration.

A closure moves many poses at once, and one Gauss-Newton step of iSAM2 is not enough, so a
closure is followed by ``closure_iterations`` updates (or a batch optimisation in the naive
variant) and then by more while the chi-square still falls. A closure that raises the graph's
chi-square (twice gtsam's error) by more than ``closure_chi2`` is undone (iSAM2's factor
removal) or, in a fork made for it, the fork is dropped.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hsslam.associate import NodeSignature
from hsslam.odometry import OdometryModel
from hsslam.robot.records import Observation, Traversal
from hsslam.slam.frontend import ArrivalFrontend
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.records import FactorEntry, Visit

_PRIOR_COV = np.diag([1e-6, 1e-6, 1e-8])


class MapBackEnd:
    """Builds and revises the pose graph and the map belief of a hypothesis.

    Parameters
    ----------
    frontend
        Turns traversals into measurements.
    closure_chi2
        The largest chi-square increase a closure may cause.
    closure_iterations
        iSAM2 updates after a closure.
    batch
        Re-optimise with batch Levenberg-Marquardt after a closure (the naive variant).
    """

    def __init__(
        self, frontend: ArrivalFrontend, closure_chi2: float, closure_iterations: int, batch: bool
    ) -> None:
        self.frontend = frontend
        self.closure_chi2 = float(closure_chi2)
        self.closure_iterations = int(closure_iterations)
        self.batch = bool(batch)

    def start(self, h: MapHypothesis, obs: Observation) -> None:
        """Map node 0 at the origin of the map frame, the robot on it."""
        node = self.create_node(h, obs)
        h.graph.add_first(node, (0.0, 0.0, 0.0), _PRIOR_COV)
        h.visit = self.frontend.start_visit(node, obs.degree)
        h.visits.append(h.visit)

    @staticmethod
    def create_node(h: MapHypothesis, obs: Observation) -> int:
        """A map node for ``obs`` (its slots and signature; no pose yet)."""
        node = h.belief.add_node(obs.edge_angles, obs.node_type)
        h.signatures[node] = NodeSignature.from_observation(obs)
        return node

    def add_factor(
        self,
        h: MapHypothesis,
        t: Traversal,
        depart: Visit,
        arrive: Visit,
        odo: np.ndarray,
        cov: np.ndarray,
        *,
        new_node: bool,
    ) -> FactorEntry | None:
        """The traversal's factor from ``depart`` to ``arrive`` (a new pose when ``new_node``);
        ``None`` for a self-loop edge (a node back to itself), whose relative pose is the
        identity whatever the node's pose, so that it constrains nothing in the graph (MLDA's
        gate has already tested its odometry against the identity)."""
        if not new_node and depart.node == arrive.node:
            return None
        z, r = self.frontend.measurement(
            odo, cov, depart.heading, arrive.heading, depart.heading_var, arrive.heading_var
        )
        if new_node:
            handle = h.graph.add_node(arrive.node, depart.node, z, r)
        else:
            handle = h.graph.add_between(depart.node, arrive.node, z, r)
        entry = FactorEntry(
            handle,
            depart.node,
            arrive.node,
            np.asarray(t.encoders),
            depart.heading,
            arrive.heading,
            depart.heading_var,
            arrive.heading_var,
        )
        h.factors.append(entry)
        return entry

    def close(
        self,
        h: MapHypothesis,
        t: Traversal,
        depart: Visit,
        arrive: Visit,
        odo: np.ndarray,
        cov: np.ndarray,
        *,
        undo: bool = True,
    ) -> bool:
        """Add a loop-closure factor and re-optimise; ``False`` when the closure raised the
        chi-square too much (then, with ``undo``, the factor is removed again)."""
        before = 2.0 * h.graph.error()
        entry = self.add_factor(h, t, depart, arrive, odo, cov, new_node=False)
        if entry is None:  # a self-loop: nothing in the graph moves
            return True
        if self.batch:
            h.graph.optimize()
        else:
            h.graph.update(self.closure_iterations)
        if self._increase(h, before) <= self.closure_chi2:
            return True
        if undo:
            h.graph.remove_factor(entry.handle)
            h.factors.remove(entry)
            h.counts.rejected_closures += 1
        return False

    def _increase(self, h: MapHypothesis, before: float) -> float:
        """The chi-square increase a closure caused, iterating iSAM2 further while it looks
        too large and is still falling (a big closure needs several Gauss-Newton steps; one
        not yet converged must not be mistaken for an inconsistent one)."""
        increase = 2.0 * h.graph.error() - before
        for _ in range(10):
            if increase <= self.closure_chi2 or self.batch:
                break
            h.graph.update(1)
            now = 2.0 * h.graph.error() - before
            if now > increase - 1e-6 * max(1.0, abs(increase)):
                break
            increase = now
        return increase

    def reintegrate(
        self, h: MapHypothesis, odometry: OdometryModel, memo: dict | None = None
    ) -> None:
        """Re-measure every factor with a new odometry model, in one iSAM2 update.

        ``memo`` (a dict, empty at first) shares the work between the hypotheses re-measured
        with one model: their factors are mostly the same traversals (the same encoder
        arrays, forked), and each is integrated once."""
        memo = {} if memo is None else memo
        items = []
        for f in h.factors:
            key = (id(f.encoders), f.depart_heading, f.arrive_heading, f.depart_var, f.arrive_var)
            hit = memo.get(key)
            if hit is None or hit[0] is not f.encoders:
                odo, cov = odometry.relative_pose(f.encoders)
                z, r = self.frontend.measurement(
                    odo, cov, f.depart_heading, f.arrive_heading, f.depart_var, f.arrive_var
                )
                # The array is kept with its result, so that its id is not reused meanwhile.
                hit = memo[key] = (f.encoders, z, r)
            items.append((f.handle, hit[1], hit[2]))
        handles = h.graph.replace_factors(items)
        h.factors = [replace(f, handle=k) for f, k in zip(h.factors, handles, strict=True)]


__all__ = ["MapBackEnd"]
