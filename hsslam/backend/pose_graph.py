"""The topological map's metric layer: one ``gtsam.Pose2`` per map node, solved by iSAM2.

Frames and units: a node's pose is its frame (origin at the node; the SLAM puts the x axis
along the robot's heading at the node's first visit) in the world frame, (x, y) in metres and theta in radians. A between factor
measures the pose of node ``j`` in the frame of node ``i`` (``x_i^-1 * x_j``). Covariances are
3x3 in the tangent space (x, y, theta) of the measured pose, gtsam's right-perturbation
convention; marginals are in each pose's own body frame, as gtsam gives them.

Design: the list of factor records (what the caller asked for) is the source of truth and
the iSAM2 object is derived from it. Every input is validated before iSAM2 sees it, so a bad
call leaves the graph as it was; if iSAM2 throws anyway (a numerically indeterminate system,
which leaves iSAM2 half-updated), the solver is rebuilt from the records, first with QR
factorisation (robust where Cholesky fails on poorly conditioned graphs), and if that fails
too the previous state is restored and a BackendError names the offending node. Handles are
our own stable integers, not iSAM2 slots, so that :meth:`PoseGraph.optimize` can rebuild the
solver without invalidating them.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import gtsam
import numpy as np

from hsslam.backend import g2o, tum
from hsslam.backend.gate import mahalanobis_gate
from hsslam.backend.records import FactorKind, FactorRecord, GateResult
from hsslam.backend.validate import PoseLike, as_covariance, as_node, as_pose2
from hsslam.errors import BackendError

_INDETERMINATE = re.compile(r"Indetermina\w+ linear system.*?near variable\s+(\d+)", re.DOTALL)

#: Most keys in one joint-marginal query of :meth:`PoseGraph.joint_marginals`.
MAX_JOINT_KEYS = 128

#: Gauge prior used by :meth:`PoseGraph.from_g2o` (g2o files carry none): 1 mm, 1 mrad.
DEFAULT_GAUGE_COV = np.diag([1e-6, 1e-6, 1e-6])


def _pair_block(joint, i: int, j: int) -> np.ndarray:
    """The 6x6 joint covariance of ``(x_i, x_j)`` (blocks ordered ``i`` then ``j``) from a
    gtsam ``JointMarginal`` holding both keys."""
    out = np.empty((6, 6))
    out[:3, :3] = joint.at(i, i)
    out[:3, 3:] = joint.at(i, j)
    out[3:, :3] = joint.at(j, i)
    out[3:, 3:] = joint.at(j, j)
    return out


@dataclass(frozen=True)
class PoseGraphConfig:
    """iSAM2 settings of a :class:`PoseGraph`.

    Attributes
    ----------
    relinearize_threshold
        Relinearise a variable when its update exceeds this (tangent units, m and rad).
    relinearize_skip
        Check for relinearisation every this many updates. Marginals are taken at the
        linearisation point, so with the defaults they lag the estimate slightly; use
        ``0.0`` and ``1`` (slower) where marginals must match batch results exactly.
    factorization
        ``"CHOLESKY"`` (fast) or ``"QR"`` (robust). With Cholesky, a graph that turns out
        indeterminate is rebuilt with QR once and stays on QR.
    """

    relinearize_threshold: float = 0.1
    relinearize_skip: int = 10
    factorization: Literal["CHOLESKY", "QR"] = "CHOLESKY"

    def __post_init__(self) -> None:
        if not self.relinearize_threshold >= 0.0:
            raise BackendError(
                f"relinearize_threshold must be >= 0, got {self.relinearize_threshold!r}"
            )
        if not (isinstance(self.relinearize_skip, int) and self.relinearize_skip >= 1):
            raise BackendError(
                f"relinearize_skip must be an integer >= 1, got {self.relinearize_skip!r}"
            )
        if self.factorization not in ("CHOLESKY", "QR"):
            raise BackendError(f"factorization must be CHOLESKY or QR, got {self.factorization!r}")


@dataclass(frozen=True)
class OptimizationResult:
    """Outcome of :meth:`PoseGraph.optimize` (errors are 0.5 * sum of whitened squares)."""

    initial_error: float
    final_error: float
    iterations: int


class _Indeterminate(Exception):
    """gtsam reported an indeterminate linear system near ``node``."""

    def __init__(self, node: int | None) -> None:
        super().__init__(node)
        self.node = node


def _translate(exc: RuntimeError) -> _Indeterminate | None:
    match = _INDETERMINATE.search(str(exc))
    if match:
        return _Indeterminate(int(match.group(1)))
    return None


def _xyt(pose: gtsam.Pose2) -> tuple[float, float, float]:
    return (pose.x(), pose.y(), pose.theta())


def _read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


def _make_factor(record: FactorRecord) -> gtsam.NonlinearFactor:
    noise = gtsam.noiseModel.Gaussian.Covariance(np.array(record.covariance))
    pose = gtsam.Pose2(*record.measurement)
    if record.kind is FactorKind.PRIOR:
        return gtsam.PriorFactorPose2(record.i, pose, noise)
    return gtsam.BetweenFactorPose2(record.i, record.j, pose, noise)


class PoseGraph:
    """A 2D pose graph over integer node ids, optimised incrementally with iSAM2.

    Parameters
    ----------
    config
        iSAM2 settings; the defaults suit on-line use.

    Examples
    --------
    >>> g = PoseGraph()
    >>> g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-6)
    0
    >>> h = g.add_node(1, 0, (1.0, 0.0, 0.0), np.eye(3) * 1e-2)
    >>> round(g.estimate(1).x(), 6)
    1.0
    """

    def __init__(self, config: PoseGraphConfig | None = None) -> None:
        self._config = config or PoseGraphConfig()
        self._factorization = self._config.factorization
        self._records: dict[int, FactorRecord] = {}
        self._factors: dict[int, gtsam.NonlinearFactor] = {}
        self._slots: dict[int, int] = {}  # handle -> iSAM2 factor slot
        self._nodes: set[int] = set()
        self._next_handle = 0
        self._isam = gtsam.ISAM2(self._isam_params(self._factorization))
        # Joint marginals asked for since the solver last changed. MLDA asks for the same pair
        # once per alignment of a candidate (a symmetric crossing has up to four), and each
        # query walks the Bayes tree; any update or rebuild empties the cache.
        self._joint_cache: dict[tuple[int, int], np.ndarray] = {}
        # Poses asked for since the solver last changed (the gates and the vacancy ask for
        # the same few nodes many times an arrival); emptied with the joint cache.
        self._pose_cache: dict[int, gtsam.Pose2] = {}

    # ------------------------------------------------------------------ properties

    @property
    def config(self) -> PoseGraphConfig:
        """The settings this graph was made with."""
        return self._config

    @property
    def factorization(self) -> str:
        """The factorisation in use now (``"QR"`` after a fallback from Cholesky)."""
        return self._factorization

    @property
    def num_nodes(self) -> int:
        """Number of pose variables."""
        return len(self._nodes)

    @property
    def num_factors(self) -> int:
        """Number of active factors (priors included, removed ones excluded)."""
        return len(self._records)

    @property
    def dof(self) -> int:
        """Residual degrees of freedom: 3 * factors - 3 * variables."""
        return 3 * len(self._records) - 3 * len(self._nodes)

    def __len__(self) -> int:
        return len(self._nodes)

    def __contains__(self, node: object) -> bool:
        return node in self._nodes

    def nodes(self) -> tuple[int, ...]:
        """Node ids in increasing order (the row order of :meth:`estimates`)."""
        return tuple(sorted(self._nodes))

    def factor(self, handle: int) -> FactorRecord:
        """The record of an active factor."""
        return self._records[self._check_handle(handle)]

    def factors(self) -> tuple[FactorRecord, ...]:
        """All active factors in the order they were added."""
        return tuple(self._records.values())

    def fork(self) -> PoseGraph:
        """An independent copy that shares nothing mutable with this graph.

        iSAM2's copy constructor clones the Bayes tree and the linearisation point, so the
        fork costs a copy of the tree (no re-elimination) and both graphs then evolve apart:
        what a map hypothesis needs when one interpretation of the data becomes several.
        Factor objects are immutable and shared; records, slots and the node set are copied.
        """
        other = PoseGraph.__new__(PoseGraph)
        other._config = self._config
        other._factorization = self._factorization
        other._records = dict(self._records)
        other._factors = dict(self._factors)
        other._slots = dict(self._slots)
        other._nodes = set(self._nodes)
        other._next_handle = self._next_handle
        other._isam = gtsam.ISAM2(self._isam)
        other._joint_cache = dict(self._joint_cache)
        other._pose_cache = dict(self._pose_cache)
        return other

    # ------------------------------------------------------------------ building

    def add_first(self, node: int, pose: PoseLike, prior_cov: np.ndarray) -> int:
        """Add the first node, anchored by a prior on its world pose.

        Parameters
        ----------
        node
            Node id (non-negative integer).
        pose
            World pose (x, y in metres, theta in radians) or a ``gtsam.Pose2``.
        prior_cov
            3x3 covariance of the prior (m^2, rad^2).

        Returns
        -------
        int
            Handle of the prior factor.
        """
        node = as_node(node, "node")
        pose2 = as_pose2(pose, "pose")
        cov = as_covariance(prior_cov, "prior_cov")
        if self._nodes:
            raise BackendError(f"node {node}: add_first on a graph that already has nodes")
        record = self._record(FactorKind.PRIOR, node, None, pose2, cov)
        values = gtsam.Values()
        values.insert(node, pose2)
        self._commit([record], values, [], new_nodes=[node])
        return record.handle

    def add_node(self, node: int, from_node: int, delta: PoseLike, cov: np.ndarray) -> int:
        """Add a new node reached from an existing one by a traversal.

        Parameters
        ----------
        node
            Id of the new node.
        from_node
            Existing node the traversal started from.
        delta
            Pose of ``node`` in the frame of ``from_node`` (metres, radians).
        cov
            3x3 covariance of ``delta``.

        Returns
        -------
        int
            Handle of the traversal factor. The new node's initial value is
            ``estimate(from_node) * delta``.
        """
        node = as_node(node, "node")
        from_node = as_node(from_node, "from_node")
        pose2 = as_pose2(delta, "delta")
        cov = as_covariance(cov, "cov")
        if node in self._nodes:
            raise BackendError(f"node {node}: already in the graph")
        self._require_node(from_node, "from_node")
        record = self._record(FactorKind.BETWEEN, from_node, node, pose2, cov)
        values = gtsam.Values()
        values.insert(node, self.estimate(from_node).compose(pose2))
        self._commit([record], values, [], new_nodes=[node])
        return record.handle

    def add_between(self, i: int, j: int, delta: PoseLike, cov: np.ndarray) -> int:
        """Add a factor between two existing nodes (a loop closure or a re-traversal).

        ``delta`` is the pose of ``j`` in the frame of ``i`` (metres, radians), ``cov`` its
        3x3 covariance. Returns the factor's handle (for :meth:`remove_factor`).
        """
        i = as_node(i, "i")
        j = as_node(j, "j")
        pose2 = as_pose2(delta, "delta")
        cov = as_covariance(cov, "cov")
        self._require_node(i, "i")
        self._require_node(j, "j")
        if i == j:
            raise BackendError(f"i, j: a between factor needs two distinct nodes, got {i} twice")
        record = self._record(FactorKind.BETWEEN, i, j, pose2, cov)
        self._commit([record], gtsam.Values(), [])
        return record.handle

    def remove_factor(self, handle: int) -> None:
        """Remove a factor (undo a closure) and re-optimise incrementally.

        Raises BackendError if the handle is unknown or if removing the factor would leave a
        node without a path of factors to a prior (an unconstrained node).
        """
        handle = self._check_handle(handle)
        self._check_constrained_without(handle)
        self._commit([], gtsam.Values(), [handle])

    def replace_factor(self, handle: int, delta: PoseLike, cov: np.ndarray) -> int:
        """Replace a factor's measurement and covariance in one incremental update.

        The new factor joins the same nodes; for a prior ``delta`` is the world pose.
        Returns the new handle (the old one becomes invalid).
        """
        handle = self._check_handle(handle)
        pose2 = as_pose2(delta, "delta")
        cov = as_covariance(cov, "cov")
        old = self._records[handle]
        record = self._record(old.kind, old.i, old.j, pose2, cov)
        self._commit([record], gtsam.Values(), [handle])
        return record.handle

    def replace_factors(self, items: Sequence[tuple[int, PoseLike, np.ndarray]]) -> list[int]:
        """Replace many factors' measurements and covariances in one iSAM2 update.

        ``items`` holds ``(handle, delta, cov)`` triples; all are validated before the graph
        is touched. Returns the new handles in the same order. This is what a re-calibration
        of the odometry needs: every past traversal factor changes at once, and one update
        costs about as much as one of the many single replacements it stands for.
        """
        handles = [self._check_handle(h) for h, _, _ in items]
        if len(set(handles)) != len(handles):
            raise BackendError("replace_factors: a handle appears twice")
        checked = [
            (as_pose2(d, f"items[{k}].delta"), as_covariance(c, f"items[{k}].cov"))
            for k, (_, d, c) in enumerate(items)
        ]
        olds = [self._records[h] for h in handles]
        records = [
            self._record(old.kind, old.i, old.j, pose, cov)
            for old, (pose, cov) in zip(olds, checked, strict=True)
        ]
        self._commit(records, gtsam.Values(), handles)
        return [r.handle for r in records]

    def update(self, iterations: int = 1) -> None:
        """Run extra iSAM2 updates without new factors (relinearises per the config)."""
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
            raise BackendError(f"iterations: expected an integer >= 0, got {iterations!r}")
        for _ in range(iterations):
            self._commit([], gtsam.Values(), [])

    # ------------------------------------------------------------------ queries

    def estimate(self, node: int) -> gtsam.Pose2:
        """Current world pose of ``node`` (metres, radians)."""
        pose = self._pose_cache.get(node) if type(node) is int else None
        if pose is None:
            node = self._require_node(as_node(node, "node"), "node")
            pose = self._pose_cache[node] = self._isam.calculateEstimatePose2(node)
        return pose

    def estimates(self) -> np.ndarray:
        """(N, 3) array of world poses (x, y, theta), rows in :meth:`nodes` order."""
        values = self._isam.calculateEstimate()
        return np.array([_xyt(values.atPose2(k)) for k in self.nodes()], dtype=float).reshape(-1, 3)

    def values(self) -> gtsam.Values:
        """A copy of the current estimate as ``gtsam.Values`` (integer keys)."""
        return self._isam.calculateEstimate()

    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """A ``gtsam.NonlinearFactorGraph`` of the active factors, in handle order."""
        graph = gtsam.NonlinearFactorGraph()
        for factor in self._factors.values():
            graph.add(factor)
        return graph

    def marginal(self, node: int) -> np.ndarray:
        """3x3 marginal covariance of ``node`` in its own body frame (m^2, rad^2)."""
        node = self._require_node(as_node(node, "node"), "node")
        try:
            return np.array(self._isam.marginalCovariance(node))
        except RuntimeError as exc:
            raise self._as_backend_error(exc, "marginal") from None

    def joint_marginal(self, i: int, j: int) -> np.ndarray:
        """6x6 joint covariance of (x_i, x_j), blocks ordered i then j, body frames.

        Repeated queries of the same ordered pair between two changes of the graph are served
        from a cache (the value is exactly the one iSAM2 gave the first time).
        """
        i = self._require_node(as_node(i, "i"), "i")
        j = self._require_node(as_node(j, "j"), "j")
        if i == j:
            raise BackendError(f"i, j: joint marginal needs two distinct nodes, got {i} twice")
        cached = self._joint_cache.get((i, j))
        if cached is None:
            try:
                joint = self._isam.jointMarginalCovariance([i, j])
            except RuntimeError as exc:
                raise self._as_backend_error(exc, "joint marginal") from None
            # fullMatrix() orders blocks by sorted key, not by the order asked for.
            cached = _pair_block(joint, i, j)
            self._joint_cache[(i, j)] = cached
        return cached.copy()

    def joint_marginals(self, i: int, others: Iterable[int]) -> dict[int, np.ndarray]:
        """6x6 joint covariances of ``(x_i, x_j)`` for many ``j`` from one iSAM2 query.

        One ``jointMarginalCovariance`` over ``i`` and all of ``others`` walks the Bayes tree
        once instead of once per pair: measured on a 900-pose loop graph, 20 candidates cost
        3.8 ms against 13.7 ms for 20 pair queries, 60 cost 9.2 ms against 49 ms. The numbers
        agree with :meth:`joint_marginal` to about 1e-12 relative, not to the last bit (a
        different elimination of the same system), so this does not feed the pair cache.

        Returns
        -------
        dict
            ``j -> 6x6`` (blocks ordered ``i`` then ``j``, body frames) for every distinct
            ``j != i`` in ``others``.
        """
        i = self._require_node(as_node(i, "i"), "i")
        js = sorted({self._require_node(as_node(j, "others"), "others") for j in others} - {i})
        out: dict[int, np.ndarray] = {}
        # A dense joint over k keys grows faster than k pair queries beyond a few hundred keys
        # (1500-pose graph: 128 keys 37 ms against 207 ms of pairs, 512 keys 2.4 s against
        # 0.96 s), so large sets are asked for in chunks of consecutive ids.
        for start in range(0, len(js), MAX_JOINT_KEYS):
            chunk = js[start : start + MAX_JOINT_KEYS]
            try:
                joint = self._isam.jointMarginalCovariance([i, *chunk])
            except RuntimeError as exc:
                raise self._as_backend_error(exc, "joint marginal") from None
            for j in chunk:
                out[j] = _pair_block(joint, i, j)
        return out

    def pair_marginals(self, pairs: Iterable[tuple[int, int]]) -> dict[tuple[int, int], np.ndarray]:
        """6x6 joint covariances of many pairs ``(x_i, x_j)`` from few iSAM2 queries.

        The pairs' keys are asked for together (in groups of at most ``MAX_JOINT_KEYS``
        keys), as :meth:`joint_marginals` does for one node against many; the numbers agree
        with :meth:`joint_marginal`'s to about 1e-12 relative and do not feed its cache.

        Returns
        -------
        dict
            ``(i, j) -> 6x6`` (blocks ordered ``i`` then ``j``, body frames) for each pair.
        """
        todo = []
        for i, j in pairs:
            i = self._require_node(as_node(i, "pairs"), "pairs")
            j = self._require_node(as_node(j, "pairs"), "pairs")
            if i == j:
                raise BackendError(
                    f"pairs: a joint marginal needs two distinct nodes, got {i} twice"
                )
            todo.append((i, j))
        # Consecutive pairs share a query while their keys number at most MAX_JOINT_KEYS.
        groups: list[tuple[set[int], list[tuple[int, int]]]] = []
        for pair in todo:
            if not groups or len(groups[-1][0] | set(pair)) > MAX_JOINT_KEYS:
                groups.append((set(), []))
            groups[-1][0].update(pair)
            groups[-1][1].append(pair)
        out: dict[tuple[int, int], np.ndarray] = {}
        for keys, group in groups:
            try:
                joint = self._isam.jointMarginalCovariance(sorted(keys))
            except RuntimeError as exc:
                raise self._as_backend_error(exc, "joint marginal") from None
            for i, j in group:
                out[(i, j)] = _pair_block(joint, i, j)
        return out

    def mahalanobis_gate(self, i: int, j: int, delta: PoseLike, cov: np.ndarray) -> GateResult:
        """Gate a measured pose ``delta`` of ``j`` in the frame of ``i`` against the estimates.

        ``cov`` is the measurement's 3x3 covariance R. Returns the squared Mahalanobis
        distance with S = H J H^T + R (J the joint marginal of i and j) and its chi-square
        p-value with 3 degrees of freedom.
        """
        z = as_pose2(delta, "delta")
        r = as_covariance(cov, "cov")
        joint = self.joint_marginal(i, j)
        return mahalanobis_gate(self.estimate(i), self.estimate(j), joint, z, r)

    def error(self) -> float:
        """Total graph error at the current estimate: 0.5 * sum of whitened squared residuals."""
        return float(self.factor_graph().error(self.values()))

    def factor_chi2(self, handle: int) -> float:
        """Whitened squared residual of one factor (chi-square with 3 dof if consistent)."""
        handle = self._check_handle(handle)
        return 2.0 * float(self._factors[handle].error(self.values()))

    def chi2(self, handle: int | None = None) -> float:
        """Normalised chi-square: whitened squared residuals over degrees of freedom.

        With no handle, the whole graph: ``2 * error() / dof`` (NaN when ``dof == 0``, a tree,
        whose residuals vanish at the optimum). With a handle, that factor's
        ``factor_chi2 / 3``. Values near 1 mean the residuals match the covariances.
        """
        if handle is not None:
            return self.factor_chi2(handle) / 3.0
        if self.dof <= 0:
            return float("nan")
        return 2.0 * self.error() / self.dof

    # ------------------------------------------------------------------ batch

    def optimize(
        self,
        max_iterations: int = 100,
        relative_error_tol: float = 1e-5,
        absolute_error_tol: float = 1e-5,
    ) -> OptimizationResult:
        """Batch Levenberg-Marquardt on all active factors from the current estimate.

        The result becomes the estimate: the iSAM2 solver is rebuilt at it (handles stay).
        The tolerances are gtsam's (defaults as in ``LevenbergMarquardtParams``); LM stops
        when the error decreases by less than either between iterations.
        """
        tolerances = (max_iterations, relative_error_tol, absolute_error_tol)
        graph = self.factor_graph()
        initial = self.values()
        try:
            result, iterations = self._run_lm(graph, initial, tolerances)
        except _Indeterminate as exc:
            if self._factorization == "QR":
                raise self._indeterminate_error(exc.node, "optimize") from None
            self._factorization = "QR"
            try:
                result, iterations = self._run_lm(graph, initial, tolerances)
            except _Indeterminate as exc2:
                raise self._indeterminate_error(exc2.node, "optimize") from None
        self._rebuild(result)
        return OptimizationResult(
            initial_error=float(graph.error(initial)),
            final_error=float(graph.error(result)),
            iterations=iterations,
        )

    def _run_lm(
        self,
        graph: gtsam.NonlinearFactorGraph,
        initial: gtsam.Values,
        tolerances: tuple[int, float, float],
    ) -> tuple[gtsam.Values, int]:
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(tolerances[0])
        params.setRelativeErrorTol(tolerances[1])
        params.setAbsoluteErrorTol(tolerances[2])
        params.setLinearSolverType(
            "MULTIFRONTAL_QR" if self._factorization == "QR" else "MULTIFRONTAL_CHOLESKY"
        )
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
        try:
            result = optimizer.optimize()
        except RuntimeError as exc:
            translated = _translate(exc)
            if translated is None:
                raise
            raise translated from None
        return result, int(optimizer.iterations())

    # ------------------------------------------------------------------ interop

    @classmethod
    def from_g2o(
        cls,
        path: str | Path,
        prior_cov: np.ndarray = DEFAULT_GAUGE_COV,
        config: PoseGraphConfig | None = None,
    ) -> PoseGraph:
        """Load a g2o SE(2) pose graph (``VERTEX_SE2`` / ``EDGE_SE2``).

        The file's vertex poses are the initial values; a prior with covariance ``prior_cov``
        on the lowest vertex id fixes the gauge (g2o files have none). Edge handles follow
        file order, after the prior's handle 0. One iSAM2 update is run; call
        :meth:`optimize` to converge.

        Raises
        ------
        BackendError
            On a malformed line (file, line and field named) or a vertex that no chain of
            edges connects to the first one.
        """
        data = g2o.read_g2o(path)
        cov = as_covariance(prior_cov, "prior_cov")
        graph = cls(config)
        if not data.vertices:
            return graph
        anchor = min(v.node for v in data.vertices)
        poses = {v.node: gtsam.Pose2(*v.pose) for v in data.vertices}
        records = [graph._record(FactorKind.PRIOR, anchor, None, poses[anchor], cov)]
        for edge in data.edges:
            edge_cov = np.linalg.inv(edge.information)
            edge_cov = 0.5 * (edge_cov + edge_cov.T)
            delta = gtsam.Pose2(*edge.delta)
            records.append(graph._record(FactorKind.BETWEEN, edge.i, edge.j, delta, edge_cov))
        loose = _unconstrained(poses.keys(), records)
        if loose:
            raise BackendError(
                f"{path}: vertex {min(loose)} is not connected to vertex {anchor} by edges "
                f"({len(loose)} unconstrained vertices)"
            )
        values = gtsam.Values()
        for node, pose in poses.items():
            values.insert(node, pose)
        graph._commit(records, values, [], new_nodes=list(poses))
        return graph

    def write_g2o(self, path: str | Path) -> None:
        """Write current estimates and between factors as g2o.

        Priors are not written (g2o has no prior record); :meth:`from_g2o` puts a gauge
        prior back on the lowest node id. Numbers are written with full double precision.
        """
        poses = self.estimates()
        vertices = tuple(
            g2o.G2oVertex(node, tuple(row)) for node, row in zip(self.nodes(), poses, strict=True)
        )
        edges = tuple(
            g2o.G2oEdge(r.i, r.j, r.measurement, np.linalg.inv(r.covariance))
            for r in self._records.values()
            if r.kind is FactorKind.BETWEEN
        )
        g2o.write_g2o(path, g2o.G2oGraph(vertices, edges))

    def write_tum(self, path: str | Path, timestamps: Sequence[float] | None = None) -> None:
        """Write estimates as a TUM trajectory, one row per node in :meth:`nodes` order.

        ``timestamps`` (seconds), one per node; by default the node id.
        """
        nodes = self.nodes()
        stamps = [float(n) for n in nodes] if timestamps is None else timestamps
        tum.write_tum(path, self.estimates(), stamps)

    # ------------------------------------------------------------------ internals

    def _isam_params(self, factorization: str) -> gtsam.ISAM2Params:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self._config.relinearize_threshold)
        params.relinearizeSkip = self._config.relinearize_skip
        params.setFactorization(factorization)
        return params

    def _record(
        self, kind: FactorKind, i: int, j: int | None, pose: gtsam.Pose2, cov: np.ndarray
    ) -> FactorRecord:
        handle = self._next_handle
        self._next_handle += 1
        return FactorRecord(handle, kind, i, j, _xyt(pose), _read_only(cov))

    def _check_handle(self, handle: object) -> int:
        if isinstance(handle, bool) or not isinstance(handle, int | np.integer):
            raise BackendError(f"handle: expected an integer factor handle, got {handle!r}")
        if int(handle) not in self._records:
            raise BackendError(f"handle: no active factor with handle {handle}")
        return int(handle)

    def _require_node(self, node: int, field: str) -> int:
        if node not in self._nodes:
            raise BackendError(f"{field}: node {node} is not in the graph")
        return node

    def _check_constrained_without(self, handle: int) -> None:
        rest = [r for h, r in self._records.items() if h != handle]
        loose = _unconstrained(self._nodes, rest)
        if loose:
            raise BackendError(
                f"handle {handle}: removing this factor leaves node {min(loose)} unconstrained"
            )

    def _commit(
        self,
        records: list[FactorRecord],
        values: gtsam.Values,
        removed: list[int],
        new_nodes: Iterable[int] = (),
    ) -> None:
        self._joint_cache.clear()
        self._pose_cache.clear()
        new_nodes = list(new_nodes)
        factors = [_make_factor(r) for r in records]
        graph = gtsam.NonlinearFactorGraph()
        for factor in factors:
            graph.add(factor)
        try:
            result = self._isam.update(graph, values, [self._slots[h] for h in removed])
        except RuntimeError as exc:
            translated = _translate(exc)
            if translated is None:
                raise
            self._recover(records, factors, values, removed, new_nodes, translated)
            return
        slots = list(result.getNewFactorsIndices())
        for h in removed:
            del self._records[h], self._factors[h], self._slots[h]
        for record, factor, slot in zip(records, factors, slots, strict=True):
            self._records[record.handle] = record
            self._factors[record.handle] = factor
            self._slots[record.handle] = slot
        self._nodes.update(new_nodes)

    def _recover(
        self,
        records: list[FactorRecord],
        factors: list[gtsam.NonlinearFactor],
        values: gtsam.Values,
        removed: list[int],
        new_nodes: list[int],
        failure: _Indeterminate,
    ) -> None:
        """iSAM2 threw mid-update and is inconsistent: rebuild it from the records."""
        # The linearisation point still holds every old node's last good value.
        old_values = gtsam.Values()
        linpoint = self._isam.getLinearizationPoint()
        for node in self._nodes:
            old_values.insert(node, linpoint.atPose2(node))
        old = (dict(self._records), dict(self._factors), self._factorization)
        for h in removed:
            del self._records[h], self._factors[h]
        for record, factor in zip(records, factors, strict=True):
            self._records[record.handle] = record
            self._factors[record.handle] = factor
        all_values = gtsam.Values(old_values)
        all_values.insert(values)
        saved_nodes = set(self._nodes)
        self._nodes.update(new_nodes)
        if self._factorization != "QR":
            self._factorization = "QR"
            try:
                self._rebuild(all_values)
                return
            except _Indeterminate as exc:
                failure = exc
        self._records, self._factors, self._factorization = old
        self._nodes = saved_nodes
        if records:  # the failed call's handles are given back
            self._next_handle = records[0].handle
        self._rebuild(old_values)
        raise self._indeterminate_error(failure.node, "update")

    def _rebuild(self, values: gtsam.Values) -> None:
        """Make a fresh iSAM2 from the records at ``values`` and remap the slots."""
        self._joint_cache.clear()
        self._pose_cache.clear()
        isam = gtsam.ISAM2(self._isam_params(self._factorization))
        graph = self.factor_graph()
        try:
            result = isam.update(graph, values)
        except RuntimeError as exc:
            translated = _translate(exc)
            if translated is None:
                raise
            raise translated from None
        self._isam = isam
        self._slots = dict(zip(self._factors, result.getNewFactorsIndices(), strict=True))

    def _indeterminate_error(self, node: int | None, what: str) -> BackendError:
        where = "an unknown node" if node is None else f"node {node}"
        return BackendError(
            f"{what}: linear system is indeterminate near {where} (under-constrained or "
            "numerically ill-conditioned, also with QR factorisation); graph left unchanged"
        )

    def _as_backend_error(self, exc: RuntimeError, what: str) -> BackendError | RuntimeError:
        translated = _translate(exc)
        if translated is None:
            return exc
        return self._indeterminate_error(translated.node, what)


def _unconstrained(nodes: Iterable[int], records: Iterable[FactorRecord]) -> set[int]:
    """Nodes that no chain of between factors links to a node with a prior."""
    adjacency: dict[int, list[int]] = {n: [] for n in nodes}
    frontier: list[int] = []
    for r in records:
        if r.kind is FactorKind.PRIOR:
            frontier.append(r.i)
        else:
            adjacency.setdefault(r.i, []).append(r.j)
            adjacency.setdefault(r.j, []).append(r.i)
    seen = set(frontier)
    while frontier:
        node = frontier.pop()
        for nb in adjacency[node]:
            if nb not in seen:
                seen.add(nb)
                frontier.append(nb)
    return set(adjacency) - seen


__all__ = ["DEFAULT_GAUGE_COV", "OptimizationResult", "PoseGraph", "PoseGraphConfig"]
