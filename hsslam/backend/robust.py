"""Robust loop closures: let the optimiser decide which candidate closures are true.

The input is a pose graph of trusted factors (odometry, a gauge prior; gtsam ``Pose2``
variables under plain integer keys) and a list of candidate loop closures, each a
``gtsam.BetweenFactorPose2`` with a Gaussian noise model (its covariance, 3x3 in the tangent
space of the measured pose, metres and radians). :func:`optimize_robust` solves the graph
with one of four kernels and says which closures it keeps:

- ``dcs``: dynamic covariance scaling (Agarwal et al., ICRA 2013), gtsam's
  ``noiseModel.Robust`` with ``mEstimator.DCS(phi)`` on every closure, Levenberg-Marquardt.
  A closure's weight is gtsam's DCS weight ``s^2``, ``s = min(1, 2 phi / (phi + chi2))``.
- ``gnc``: graduated non-convexity with a truncated least-squares cost (Yang et al., RA-L
  2020), gtsam's ``GncLMOptimizer``, the trusted factors as known inliers and the inlier
  threshold at the chi-square bound. The weight is TLS's at the end of the graduation
  (``mu`` to infinity): 1 when the closure's residual at GNC's solution is within the bound,
  else 0. gtsam's GNC may stop on cost convergence with fractional weights (on an 800 m
  world a true closure was left at 0.008 with a residual of 19.1 against a bound of 30.7);
  its own weights would then drop a closure that its solution agrees with.
- ``switchable``: switchable constraints (Suenderhauf and Protzel, IROS 2012, the Vertigo
  formulation): one switch variable ``s`` per closure with the prior ``s ~ N(1, Xi)`` and the
  closure's error scaled by the linear switch function, cost ``s^2 chi2 + (1 - s)^2 / Xi``.
  gtsam has no switchable factor, so :func:`switchable_factor` is a ``gtsam.CustomFactor``.
  For fixed poses the optimal switch is ``1 / (1 + Xi chi2)`` (in (0, 1], so the linear
  switch needs no clamping); the weight is the switch value.
- ``pcm``: pairwise consistency maximisation (Mangelson et al., ICRA 2018): two closures are
  consistent when the cycle they make with the trusted graph closes within the chi-square
  bound (the cycle's Mahalanobis distance, with the joint marginal covariance of the four
  poses under the trusted factors and both closures' covariances); the largest set of
  pairwise consistent closures (a maximum clique, ``networkx.max_weight_clique``) is kept
  and solved by plain least squares. Weights are 1 (kept) or 0.

What "kept" means, the same for every kernel: a closure is kept when its weight at the
solution is at least the weight the kernel gives a residual at the chi-square bound
``chi2.ppf(p, 3)`` (``p = RobustSettings.p``, 0.99: 11.34). For DCS and switchable
constraints that is exactly "the closure's residual chi-square at the solution is within the
bound"; for GNC-TLS the bound is the inlier threshold, and the weights are 0/1; for PCM it is
membership of the clique.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import gtsam
import networkx as nx
import numpy as np
from scipy.stats import chi2 as _chi2

from hsslam.errors import BackendError


class RobustKernel(StrEnum):
    """How candidate closures are made robust (see the module docstring)."""

    DCS = "dcs"
    GNC = "gnc"
    SWITCHABLE = "switchable"
    PCM = "pcm"


@dataclass(frozen=True)
class RobustSettings:
    """Settings of :func:`optimize_robust`.

    Attributes
    ----------
    p
        Probability of the chi-square bound (3 degrees of freedom) that defines a kept
        closure, GNC's inlier threshold and PCM's pairwise consistency gate.
    dcs_phi
        DCS's ``phi`` (gtsam's ``c``). Agarwal et al. use 1.0; here 10. Why: started from
        odometry, a true closure's chi-square is about (drift / closure sigma)^2, and DCS
        scales it by ``(2 phi / (phi + chi2))^2`` in the first iteration, after which
        Levenberg-Marquardt stays in that basin. On the test loop (0.5-0.7 m of drift
        against 0.1 m closures: chi2 about 40) phi = 1 kept every true closure in 2 of 7
        scenes, phi = 3 in 7 (DCS), phi = 10 in 7 of 7 with both DCS and switchable
        constraints, and no false closure was kept at any phi.
    switch_sigma
        Standard deviation of the switch prior, ``sqrt(Xi)``. Suenderhauf and Protzel use
        1.0; here ``sqrt(0.1)``, the same as ``phi = 10`` (the optimal switch is
        ``phi' / (phi' + chi2)`` with ``phi' = 1 / Xi``, DCS's identity).
    max_iterations
        Levenberg-Marquardt iterations.
    pcm_odometry_check
        PCM: a closure must also agree with the trusted graph alone (the cycle it makes with
        the trusted path between its two poses, within the bound) to be in a set, as
        single-robot uses of PCM test. Without it a lone false closure is its own maximum
        clique (the first arrival on a small generated world was taken for the start).
    """

    p: float = 0.99
    dcs_phi: float = 10.0
    switch_sigma: float = 0.1**0.5
    max_iterations: int = 100
    pcm_odometry_check: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.p < 1.0:
            raise BackendError(f"robust: p must be in (0, 1), got {self.p}")
        if self.dcs_phi <= 0.0 or self.switch_sigma <= 0.0:
            raise BackendError(
                f"robust: dcs_phi and switch_sigma must be positive, got {self.dcs_phi}, "
                f"{self.switch_sigma}"
            )

    @property
    def bound(self) -> float:
        """The chi-square bound (3 degrees of freedom)."""
        return float(_chi2.ppf(self.p, 3))


@dataclass(frozen=True)
class RobustResult:
    """What :func:`optimize_robust` decided.

    Attributes
    ----------
    kernel
        The kernel used.
    weights
        Each closure's weight at the solution, in [0, 1], in the input order.
    kept
        Each closure's verdict (weight at least ``threshold``).
    threshold
        The weight of a residual at the chi-square bound (see the module docstring).
    residual_chi2
        Each closure's residual chi-square (twice its Gaussian error) at the solution.
    values
        The optimised poses (and, for switchable constraints, the switch variables).
    """

    kernel: RobustKernel
    weights: tuple[float, ...]
    kept: tuple[bool, ...]
    threshold: float
    residual_chi2: tuple[float, ...]
    values: gtsam.Values

    @property
    def kept_indices(self) -> list[int]:
        """Indices (input order) of the kept closures."""
        return [k for k, keep in enumerate(self.kept) if keep]

    def poses(self, keys: Sequence[int]) -> dict[int, np.ndarray]:
        """Key -> optimised ``(x, y, theta)`` (metres, radians, world frame)."""
        out = {}
        for key in keys:
            p = self.values.atPose2(key)
            out[int(key)] = np.array([p.x(), p.y(), p.theta()])
        return out


def switch_key(k: int) -> int:
    """The gtsam key of closure ``k``'s switch variable (symbol ``s``, far from plain
    integer pose keys)."""
    return int(gtsam.symbol("s", k))


def optimize_robust(
    trusted: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    closures: Sequence[gtsam.BetweenFactorPose2],
    kernel: RobustKernel | str,
    settings: RobustSettings | None = None,
    *,
    pair_cache: dict[tuple[int, int], bool] | None = None,
) -> RobustResult:
    """Solve ``trusted`` plus the candidate ``closures`` with ``kernel``.

    Parameters
    ----------
    trusted
        Factors that are never outliers (odometry and a gauge prior), on ``Pose2`` variables.
    initial
        Initial poses of every variable (e.g. odometry composed from the start).
    closures
        Candidate loop closures, each with a Gaussian noise model.
    kernel
        ``dcs``, ``gnc``, ``switchable`` or ``pcm``.
    settings
        Thresholds and kernel parameters (:class:`RobustSettings`).
    pair_cache
        PCM only: verdicts of closure pairs ``(k, l)`` (indices into ``closures``, ``k <
        l``) already tested, reused and extended (see :func:`consistent_set`).

    Returns
    -------
    RobustResult
        Weights, verdicts and the optimised poses.
    """
    kernel = RobustKernel(kernel)
    settings = settings or RobustSettings()
    closures = list(closures)
    try:
        if kernel is RobustKernel.PCM:
            weights, threshold, values = _solve_pcm(
                trusted, initial, closures, settings, pair_cache
            )
        else:
            solve = {
                RobustKernel.DCS: _solve_dcs,
                RobustKernel.GNC: _solve_gnc,
                RobustKernel.SWITCHABLE: _solve_switchable,
            }[kernel]
            weights, threshold, values = solve(trusted, initial, closures, settings)
    except RuntimeError as exc:
        raise BackendError(f"robust ({kernel.value}): gtsam failed: {exc}") from exc
    residuals = tuple(2.0 * float(c.error(values)) for c in closures)
    kept = tuple(w >= threshold for w in weights)
    return RobustResult(kernel, tuple(weights), kept, threshold, residuals, values)


def _lm(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, iters: int) -> gtsam.Values:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iters)
    return gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()


def _covariance(factor: gtsam.BetweenFactorPose2) -> np.ndarray:
    """The closure's 3x3 covariance (from its Gaussian noise model)."""
    return np.asarray(factor.noiseModel().covariance(), dtype=float)


def _with(trusted: gtsam.NonlinearFactorGraph) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(trusted)
    return graph


def _solve_dcs(trusted, initial, closures, settings):
    graph = _with(trusted)
    dcs = gtsam.noiseModel.mEstimator.DCS.Create(settings.dcs_phi)
    for c in closures:
        noise = gtsam.noiseModel.Robust.Create(dcs, c.noiseModel())
        graph.add(gtsam.BetweenFactorPose2(c.keys()[0], c.keys()[1], c.measured(), noise))
    values = _lm(graph, initial, settings.max_iterations)
    weights = [dcs.weight(float(np.sqrt(2.0 * c.error(values)))) for c in closures]
    return weights, dcs.weight(float(np.sqrt(settings.bound))), values


def _solve_gnc(trusted, initial, closures, settings):
    graph = _with(trusted)
    for c in closures:
        graph.add(c)
    params = gtsam.GncLMParams(gtsam.LevenbergMarquardtParams())
    params.setLossType(gtsam.GncLossType.TLS)
    params.setKnownInliers(list(range(trusted.size())))
    optimizer = gtsam.GncLMOptimizer(graph, initial, params)
    optimizer.setInlierCostThresholdsAtProbability(settings.p)
    values = optimizer.optimize()
    bound = settings.bound
    return [1.0 if 2.0 * c.error(values) <= bound else 0.0 for c in closures], 0.5, values


def switchable_factor(closure: gtsam.BetweenFactorPose2, switch: int) -> gtsam.CustomFactor:
    """The switchable version of ``closure`` (Suenderhauf and Protzel 2012): error
    ``s * Logmap(z^-1 * x_i^-1 * x_j)`` whitened by the closure's noise, ``s`` the vector
    variable under key ``switch`` (linear switch function)."""
    i, j = closure.keys()[0], closure.keys()[1]
    z = closure.measured()

    def error(this: gtsam.CustomFactor, v: gtsam.Values, jac: list[np.ndarray] | None):
        xi, xj = v.atPose2(i), v.atPose2(j)
        s = float(v.atVector(switch)[0])
        h1, h2 = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
        pred = xi.between(xj, h1, h2)
        hz, hp = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
        d = z.between(pred, hz, hp)
        hl = np.zeros((3, 3), order="F")
        e = gtsam.Pose2.Logmap(d, hl)
        if jac is not None:
            jac[0] = s * hl @ hp @ h1
            jac[1] = s * hl @ hp @ h2
            jac[2] = e.reshape(3, 1)
        return s * e

    return gtsam.CustomFactor(closure.noiseModel(), [i, j, switch], error)


def _solve_switchable(trusted, initial, closures, settings):
    graph = _with(trusted)
    values = gtsam.Values(initial)
    prior = gtsam.noiseModel.Isotropic.Sigma(1, settings.switch_sigma)
    for k, c in enumerate(closures):
        key = switch_key(k)
        values.insert(key, np.array([1.0]))
        graph.add(gtsam.PriorFactorVector(key, np.array([1.0]), prior))
        graph.add(switchable_factor(c, key))
    values = _lm(graph, values, settings.max_iterations)
    weights = [
        float(np.clip(values.atVector(switch_key(k))[0], 0.0, 1.0)) for k in range(len(closures))
    ]
    xi = settings.switch_sigma**2
    return weights, 1.0 / (1.0 + xi * settings.bound), values


def _solve_pcm(trusted, initial, closures, settings, pair_cache=None):
    clique = consistent_set(trusted, initial, closures, settings, pair_cache=pair_cache)
    graph = _with(trusted)
    for k in clique:
        graph.add(closures[k])
    values = _lm(graph, initial, settings.max_iterations)
    chosen = set(clique)
    return [1.0 if k in chosen else 0.0 for k in range(len(closures))], 0.5, values


def consistent_set(
    trusted: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    closures: Sequence[gtsam.BetweenFactorPose2],
    settings: RobustSettings | None = None,
    *,
    pair_cache: dict[tuple[int, int], bool] | None = None,
) -> list[int]:
    """PCM's choice: indices of the largest set of pairwise consistent closures (sorted).

    Two closures ``k = (a, b)`` and ``l = (c, d)`` are consistent when the cycle
    ``z_k^-1 * (x_a^-1 x_c) * z_l * (x_d^-1 x_b)`` closes: its Mahalanobis distance, with the
    poses' joint covariance under ``trusted`` alone and the two closures' covariances
    (first order, numerical Jacobians), is within the chi-square bound. With
    ``settings.pcm_odometry_check`` (the default) a closure must also be consistent with the
    trusted graph alone (its residual against the trusted solution within the bound, with
    the same covariances); Mangelson et al. test pairs only (their closures join the
    graphs of two robots, which no trusted path connects).

    ``pair_cache`` (closure index pairs ``(k, l)``, ``k < l``, to verdicts) makes it
    incremental: a pair in it is not tested again, and every pair tested is put in it. A
    verdict is then the one made against the trusted graph of its time (as incremental PCM
    does); the caller clears the cache when old factors change."""
    settings = settings or RobustSettings()
    if not closures:
        return []
    cache = {} if pair_cache is None else pair_cache
    check = settings.pcm_odometry_check
    usable = [k for k, c in enumerate(closures) if c.keys()[0] != c.keys()[1]]
    todo = [(k, m) for n, k in enumerate(usable) for m in usable[n + 1 :] if (k, m) not in cache]
    if check:
        todo += [(k, k) for k in usable if (k, k) not in cache]
    if todo:
        odo = _lm(_with(trusted), initial, settings.max_iterations)
        tested = sorted({k for pair in todo for k in pair})
        keys = sorted({int(key) for k in tested for key in closures[k].keys()})
        marginals = gtsam.Marginals(_with(trusted), odo)
        joint = marginals.jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix()
        block = {key: n for n, key in enumerate(keys)}
        pose = {key: odo.atPose2(key) for key in keys}
        bound = settings.bound
        for k, m in todo:
            if k == m:
                cache[(k, k)] = _single_d2(closures[k], pose, joint, block) <= bound
            else:
                cache[(k, m)] = _pair_d2(closures[k], closures[m], pose, joint, block) <= bound
    if check:
        usable = [k for k in usable if cache[(k, k)]]
    g = nx.Graph()
    g.add_nodes_from(usable)
    g.add_edges_from((k, m) for n, k in enumerate(usable) for m in usable[n + 1 :] if cache[(k, m)])
    clique, _ = nx.max_weight_clique(g, weight=None)
    return sorted(clique)


def _sub_cov(joint: np.ndarray, block: dict[int, int], keys: list[int]) -> np.ndarray:
    idx = np.concatenate([np.arange(3 * block[k], 3 * block[k] + 3) for k in keys])
    return joint[np.ix_(idx, idx)]


def _numeric_d2(f, args: list[gtsam.Pose2], cov: np.ndarray) -> float:
    """``e^T (J cov J^T)^-1 e`` of ``e = f(*args)`` (3-vector), ``J`` by central differences
    under right perturbations of every argument."""
    e = f(*args)
    eps = 1e-6
    cols = []
    for n, a in enumerate(args):
        for d in range(3):
            step = np.zeros(3)
            step[d] = eps
            plus = list(args)
            minus = list(args)
            plus[n] = a.retract(step)
            minus[n] = a.retract(-step)
            cols.append((f(*plus) - f(*minus)) / (2 * eps))
    jac = np.column_stack(cols)
    s = jac @ cov @ jac.T
    return float(e @ np.linalg.solve(s, e))


def _single_d2(c, pose, joint, block) -> float:
    """The closure's Mahalanobis distance against the trusted solution."""
    a, b = int(c.keys()[0]), int(c.keys()[1])

    def err(xa, xb, z):
        return gtsam.Pose2.Logmap(z.between(xa.between(xb)))

    cov = np.zeros((9, 9))
    cov[:6, :6] = _sub_cov(joint, block, [a, b])
    cov[6:, 6:] = _covariance(c)
    return _numeric_d2(err, [pose[a], pose[b], c.measured()], cov)


def _pair_d2(ck, cl, pose, joint, block) -> float:
    a, b = int(ck.keys()[0]), int(ck.keys()[1])
    c, d = int(cl.keys()[0]), int(cl.keys()[1])
    keys = list(dict.fromkeys([a, b, c, d]))
    at = {k: n for n, k in enumerate(keys)}
    m = len(keys)

    def err(*args):
        xs, zk, zl = args[:m], args[m], args[m + 1]
        xa, xb, xc, xd = xs[at[a]], xs[at[b]], xs[at[c]], xs[at[d]]
        cycle = zk.inverse().compose(xa.between(xc)).compose(zl).compose(xd.between(xb))
        return gtsam.Pose2.Logmap(cycle)

    cov = np.zeros((3 * m + 6, 3 * m + 6))
    cov[: 3 * m, : 3 * m] = _sub_cov(joint, block, keys)
    cov[3 * m : 3 * m + 3, 3 * m : 3 * m + 3] = _covariance(ck)
    cov[3 * m + 3 :, 3 * m + 3 :] = _covariance(cl)
    return _numeric_d2(err, [*(pose[k] for k in keys), ck.measured(), cl.measured()], cov)


__all__ = [
    "RobustKernel",
    "RobustResult",
    "RobustSettings",
    "consistent_set",
    "optimize_robust",
    "switch_key",
    "switchable_factor",
]
