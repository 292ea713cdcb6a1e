"""MLDA's new-place test: is a match likelier than an unmapped place that looks the same?

The odometry and scan layers test each hypothesis "the arrival is node ``c``" on its own: a
p-value above a threshold. They never ask how likely the alternative is, that the robot stands
at a place not mapped yet. Where scans tell places apart that does not matter: a wrong node
fails the scan test. In a lattice of identical racks it does: a new crossing 4 m from a mapped
one passes the scan test against it, and a gate of ``d2 < 30.7`` (``gamma_o = 1e-6``) reaches
4 m as soon as the position is known to 0.75 m (warehouse032 at u = 0.05: the first wrong
association, at arrival 306, was such a case, ``d2 = 11.4`` with a 1.2 m position sigma).

Model. Under "node ``c``" the odometry innovation has the density ``N(e; 0, S)`` of the gate.
Under "a new place", the arrival pose can be anywhere the world has nodes, with density
``lambda`` (nodes per square metre, heading uniform: ``/ 2 pi``), *and* its scan must pass the
test against ``c``'s stored scan by chance, which happens with probability ``f``. So a
hypothesis that passed both layers is kept only when

    log N(e; 0, S) > log(lambda * f).

``lambda`` is the mapped nodes over the area they cover (their convex hull grown by half the
median mapped edge length, :func:`place_density`). ``f`` is learned as the robot goes: in each
arrival MLDA scan-tests a few hypotheses that the odometry rules out beyond doubt (``d2 >``
:data:`FAR_D2`: certainly other places) and :class:`NewPlaceModel` counts how many pass. The
test uses a one-sided 90 % lower confidence bound of ``f``, which is 0 until one such test has
passed: it may only reject a match where look-alikes are shown to be common. (With a posterior
mean instead, DFS on the default world lost a true closure after a long loop, at ``d2 ~ 20``
with a covariance of hundreds of metres, while ``f`` was still guessed from a few tests.)

Measured (seed 0): on the default world at u = 0.2 (RNNA) 0 of 1128 far tests passed, so the
test never fired and the run is the one without it; on warehouse032 at u = 0.05, 82 of 360
passed (``f`` = 0.20), the test removed 2 hypotheses and all 164 associations were right,
against a false match at association 124 without it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import gtsam
import numpy as np
from scipy.spatial import cKDTree

from hsslam.associate.odometry import gaussian_log_likelihood
from hsslam.backend import GateResult, PoseGraph, mahalanobis_gate

#: A hypothesis whose odometry ``d2`` exceeds this is a certainly different place
#: (p < 1e-20): its scan test measures how often other places look the same.
FAR_D2 = 100.0


#: The upper bound of the look-alike rate ``f`` below which scans count as unique
#: (:attr:`NewPlaceModel.unique`): 76 scan tests against certainly different places without
#: a pass, 129 with one, 176 with two. A world whose places look alike at ``f`` 0.07 (the
#: least measured on the identical-block world, 0.07-0.15) shows no pass in 76 tests with
#: probability 0.4 %; the varied-block world, where a pass is a rare accident (0 or 1 in
#: 1,000 tests a run), stays unique through it.
UNIQUE_SCANS = 0.03


@dataclass
class NewPlaceModel:
    """Counts of scan tests against certainly different places, and what they imply."""

    min_tests: int = 10
    tests: int = 0
    passes: int = 0

    def record(self, passed: Iterable[bool]) -> None:
        """Add the outcomes of scan tests against certainly different places."""
        for p in passed:
            self.tests += 1
            self.passes += bool(p)

    @property
    def ready(self) -> bool:
        """Enough tests for :attr:`look_alike`."""
        return self.tests >= self.min_tests

    @property
    def active(self) -> bool:
        """:attr:`ready`, some such test has passed and scans are not shown :attr:`unique`
        (else the test can reject nothing, so there is nothing to compute)."""
        return self.ready and self.passes > 0 and not self.unique

    @property
    def look_alike(self) -> float:
        """``f``: the probability that another place passes the scan test, as the one-sided
        90 % Clopper-Pearson *lower* bound (0 while no such test has passed): the test may
        only reject matches where look-alikes are shown to be common, never on a guess."""
        return _lower_bound(self.passes, self.tests)

    @property
    def look_alike_mean(self) -> float:
        """``f``'s posterior mean under Jeffreys' prior, ``(passes + 1/2) / (tests + 1)``:
        the predictive probability that the next place certainly different passes the test
        (what a passing scan's likelihood ratio ``1 / f`` needs; ``look_alike_score:
        mean``)."""
        return (self.passes + 0.5) / (self.tests + 1.0)

    @property
    def unique(self) -> bool:
        """Whether scans are shown to be unique: so few tests against certainly different
        places have passed, in so many, that the upper bound of ``f`` is at most
        :data:`UNIQUE_SCANS` (no pass in 76 tests, one in 129, ...). Then a scan that passes
        against a mapped node is that node (see
        :meth:`hsslam.slam.stepper.HypothesisStepper.advance` and
        :meth:`hsslam.slam.association.Association.interpretations`).

        Why a bound and not "no pass at all". One accidental pass in a thousand (the varied
        world, u = 0.2, sweep seed index 0: a pass at the 1,010th test) made ``f``'s lower
        bound 1e-4 and the world one whose places look alike: every match from then on kept
        "a new place" and its failed-scan rivals beside it (the run forked 103 times, seed
        index 1 1,073, and took 2-7 times as long), for a rate that says scans are unique."""
        return self.look_alike_upper <= UNIQUE_SCANS

    @property
    def in_doubt(self) -> bool:
        """Neither shown: no look-alike seen (``f``'s lower bound 0) and scans not shown
        :attr:`unique`; the first arrivals, while too few tests stand behind either. Once
        either is shown it stays so (more tests without a pass only lower the upper bound;
        a pass makes the lower bound positive)."""
        return self.passes == 0 and not self.unique

    @property
    def shown_alike(self) -> float:
        """``f``'s lower bound where places are shown to look alike, else 0 (scans shown
        unique, or no look-alike seen yet): what makes a failed scan evidence rather than a
        veto."""
        return 0.0 if self.unique else self.look_alike

    @property
    def look_alike_upper(self) -> float:
        """The one-sided 90 % Clopper-Pearson *upper* bound of ``f`` (1 before any test):
        how common look-alikes may still be, given the tests so far."""
        if self.passes >= self.tests:
            return 1.0
        return _beta_ppf(0.9, self.passes + 1, self.tests - self.passes)

    def log_threshold(self, density: float) -> float:
        """``log(lambda * f)`` for a place density ``lambda`` (per m^2 per radian); ``-inf``
        (nothing rejected) while ``f`` is 0."""
        f = self.look_alike
        return math.log(density) + math.log(f) if f > 0.0 else -math.inf


#: Chain tests (:class:`RepeatModel`) before the repeat rate is used: with fewer, a lower
#: bound says little (5 passes of 5 bound the rate above 0.63).
REPEAT_MIN_TESTS = 5


@dataclass
class RepeatModel:
    """How often the world repeats around a look-alike: the probability ``rho`` that where a
    place looks like another, the place reached from it through an edge looks like the
    other's neighbour through the corresponding edge.

    Why. A match's scan earns ``-log f`` against "a new place" (``f`` the look-alike rate),
    on the premise that a new place passes a mapped node's test only by chance. Where blocks
    are copies, that chance is not independent from place to place: once the robot stands
    at a copy of a mapped crossing, the next crossing is the copy of that crossing's
    neighbour and passes its test too. A hypothesis that took the copy for the mapped
    crossing then drives the mapped node's edges as known moves, each earning ``-log f``,
    where the true one maps new places that earn nothing: identical blocks, u = 0.2, sweep
    seed index 1, the truth fell 9.7 nats behind in 18 arrivals after a look-alike 1.6 km
    away was taken (``f`` = 0.065, 2.7 nats a known move) and was pruned; u = 0.3, seed
    index 3, 18 nats in 7 arrivals after a match one block off. With ``rho``, a new place
    whose scan passes the test against the look-alike's neighbour (a *continuation*,
    :meth:`hsslam.slam.association.Association.continuation`) has probability ``(1 - rho)
    f + rho`` of doing so, against about 1 for the same place: it earns :meth:`credit`,
    ``log((1 - rho) + rho / f)``, on the scale where a match earns ``-log f``. Where the
    world does not repeat (``rho`` 0) that is 0, as before; where it repeats exactly, the
    new place and the known move earn the same, and the odometry decides.

    Model. Counted like ``f``, from places certainly different: when a far scan test passes
    (arrival ``A`` looks like node ``X``, odometry ``d2`` > :data:`FAR_D2`) and the robot
    next leaves ``A`` through an edge whose counterpart at ``X`` is mapped (to ``X'``), the
    next arrival is scan-tested against ``X'`` at the heading its entry fixes; ``rho`` is the
    one-sided 90 % lower bound of the pass rate (0 before :data:`REPEAT_MIN_TESTS` tests):
    credit only where repetition is shown.
    """

    min_tests: int = REPEAT_MIN_TESTS
    tests: int = 0
    passes: int = 0

    def record(self, passed: bool) -> None:
        """Add one chain test's outcome."""
        self.tests += 1
        self.passes += bool(passed)

    @property
    def rate(self) -> float:
        """``rho``: the 90 % lower bound of the pass rate, 0 before ``min_tests`` tests or
        without a pass."""
        return 0.0 if self.tests < self.min_tests else _lower_bound(self.passes, self.tests)

    def credit(self, f: float, log_odometry_ratio: float = 0.0) -> float:
        """``log((1 - rho) + rho r / f)``: what a continuation's passing scan earns a new place
        on the scale where a match earns ``-log f`` (0 for ``f`` not in (0, 1) or ``rho``
        0), with ``log r`` (``log_odometry_ratio``) the log ratio of the copy's odometry
        density to the new place's (0: the scan alone, ``association.repeat_odometry``
        off)."""
        rho = self.rate
        if rho <= 0.0 or not 0.0 < f < 1.0:
            return 0.0
        # exp(700) is near the float limit; a copy that much likelier is certain anyway.
        r = math.exp(min(log_odometry_ratio, 700.0))
        return math.log1p(rho * (r / f - 1.0))


def edge_covariance(cov: np.ndarray, direction: float) -> np.ndarray:
    """A traversal's odometry covariance (robot frame at departure) in the frame of the
    departure edge (:func:`edge_frame`'s rotation)."""
    c, s = math.cos(direction), math.sin(direction)
    rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot @ np.asarray(cov, dtype=float) @ rot.T


def log_same_edge(
    edge: np.ndarray, cov: np.ndarray, other: np.ndarray, other_cov: np.ndarray
) -> float:
    """``log N(edge - other; 0, cov + other_cov)`` (heading difference wrapped): the density of
    an edge-frame odometry under "the same edge shape as ``other``" (per m^2 per radian)."""
    d = np.asarray(edge, dtype=float) - np.asarray(other, dtype=float)
    d[2] = _wrap(d[2])
    s = np.asarray(cov, dtype=float) + np.asarray(other_cov, dtype=float)
    return gaussian_log_likelihood(float(d @ np.linalg.solve(s, d)), s)


def _lower_bound(passes: int, tests: int) -> float:
    """The one-sided 90 % Clopper-Pearson lower bound of a pass rate (0 without a pass)."""
    return 0.0 if passes == 0 else _beta_ppf(0.1, passes, tests - passes + 1)


@functools.lru_cache(maxsize=256)
def _beta_ppf(q: float, a: int, b: int) -> float:
    """``scipy.stats.beta.ppf``, remembered: the bounds are read by every live hypothesis at
    every arrival (some 50 reads a step with 16 alive, 90 us each) and change only when a test
    is recorded."""
    from scipy.stats import beta

    return float(beta.ppf(q, a, b))


def place_density(xy: np.ndarray, spacing: float) -> float | None:
    """Nodes per square metre per radian of heading: ``len(xy)`` over the area of the convex
    hull of ``xy`` grown by ``spacing / 2`` (a Minkowski sum with a disk: hull area plus
    perimeter times the radius plus the disk), over ``2 pi``. ``None`` for fewer than three
    points or a non-positive spacing."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(pts) < 3 or not (math.isfinite(spacing) and spacing > 0.0):
        return None
    r = 0.5 * spacing
    try:
        hull = ConvexHull(pts)
        area, perimeter = float(hull.volume), float(hull.area)
    except QhullError:  # collinear nodes: a segment of twice the spread
        spread = float(np.ptp(pts @ np.linalg.svd(pts - pts.mean(0))[2][0]))
        area, perimeter = 0.0, 2.0 * spread
    return len(pts) / (area + perimeter * r + math.pi * r * r) / (2.0 * math.pi)


#: Weight of the place density ``lambda`` in :class:`EdgePrior`'s mixture: an edge unlike
#: every edge driven so far (a new corridor shape) keeps at least a tenth of its old score.
UNIFORM_WEIGHT = 0.1


def edge_frame(odo: np.ndarray, direction: float) -> np.ndarray:
    """A traversal's odometry ``(x, y, theta)`` (robot frame at departure) in the frame of
    the departure edge, whose direction is ``direction`` (radians, robot frame): the turn on
    the spot before the robot drives off is taken out, so the result is the edge's shape."""
    c, s = math.cos(direction), math.sin(direction)
    x, y, th = (float(v) for v in odo)
    return np.array([c * x + s * y, -s * x + c * y, _wrap(th - direction)])


@dataclass
class EdgePrior:
    """Where a traversal of an unexplored edge ends when it reaches a new place: the
    predictive density of its odometry, learned from the traversals driven so far.

    Why. Scored against a match's ``N(e; 0, S)``, the uniform density ``lambda`` of places
    says "a new place could be anywhere in the map"; but the robot reached it along one edge,
    and edges have typical shapes (a lattice's are one pitch long and straight). Against the
    uniform density every new place paid about ``log lambda`` (-13 nats on the identical-block
    world) while a hypothesis that had merged it with a look-alike (a copy one block over)
    paid a known move's few nats, so a wrong merge gained some 10 nats with each later
    arrival, and the true hypothesis was pruned (identical blocks u = 0.02, two seeds of
    ten). The predictive density of an edge's odometry is the probability the data asks for.

    Model. A kernel density over the edge-frame odometry of every traversal so far
    (:func:`edge_frame`), each kernel ``N(x_i, 2 C + H)``: ``C`` the traversal's odometry
    covariance (the sample and the query are both noisy) and ``H`` Silverman's per-axis
    bandwidth (``0.9 min(sd, IQR / 1.34) n^-1/5``), mixed with the uniform density ``lambda``
    with weight :data:`UNIFORM_WEIGHT`. Every hypothesis sees the same traversals, so the
    density is shared. ``None`` until ``min_samples`` traversals were recorded.
    """

    min_samples: int = 20
    _samples: list[np.ndarray] = field(default_factory=list, repr=False)

    def __len__(self) -> int:
        return len(self._samples)

    def record(self, edge_odo: np.ndarray) -> None:
        """Add one traversal's edge-frame odometry."""
        self._samples.append(np.asarray(edge_odo, dtype=float))

    def log_density(self, edge_odo: np.ndarray, cov: np.ndarray) -> float | None:
        """``log p(odometry)`` of an edge-frame odometry with covariance ``cov`` (per m^2 per
        radian, as ``log lambda``), without the uniform part; ``None`` while too few."""
        if len(self._samples) < self.min_samples:
            return None
        from scipy.special import logsumexp

        x = np.asarray(self._samples)
        q75, q25 = np.percentile(x, [75, 25], axis=0)
        spread = np.minimum(x.std(axis=0, ddof=1), (q75 - q25) / 1.34)
        h = 0.9 * spread * len(x) ** -0.2
        kernel = 2.0 * np.asarray(cov, dtype=float) + np.diag(h * h)
        d = np.asarray(edge_odo, dtype=float) - x
        d[:, 2] = _wrap(d[:, 2])
        q = np.einsum("ni,ij,nj->n", d, np.linalg.inv(kernel), d)
        sign, logdet = np.linalg.slogdet(2.0 * math.pi * kernel)
        if sign <= 0:
            return None
        return float(logsumexp(-0.5 * q - 0.5 * logdet) - math.log(len(x)))

    @staticmethod
    def mix(log_edge: float | None, log_lambda: float) -> float:
        """``log((1 - w) p_edge + w lambda)``, or ``log lambda`` without an edge density."""
        if log_edge is None:
            return log_lambda
        w = UNIFORM_WEIGHT
        return float(np.logaddexp(math.log1p(-w) + log_edge, math.log(w) + log_lambda))


#: A vacancy factor is never below this: the model of places as disks is rough, and one
#: arrival should not cost a hypothesis more than about 9 nats through it.
MIN_VACANCY = 1e-4


def log_vacancy(
    graph: PoseGraph,
    depart: int,
    z: gtsam.Pose2,
    z_cov: np.ndarray,
    radius: float,
    reach: float,
) -> float:
    """``log P(no mapped place is where the arrival is)``: the factor that a new place pays
    for standing where the map already has one.

    A new place reached along an edge is not just anywhere its edge could end: it is not
    where a mapped place is (two places closer than ``radius`` are one). For each mapped
    node whose estimate lies within ``reach`` of the arrival's, the probability that it is
    within ``radius`` of the arrival is taken with a Gaussian window of width ``w = radius /
    sqrt 2`` for the disk: ``P_n = 2 pi w^2 N(e_n; 0, S_n + w^2 I)`` (at most 1), with
    ``e_n``, ``S_n`` the position innovation of "the arrival is node n" and its covariance
    (joint marginals, whatever n's heading); the factor is the product of ``1 - P_n``, each
    at least :data:`MIN_VACANCY`.

    Why. With a predictive density of the edge alone, a hypothesis that took a true revisit
    for a new place paid nothing for it later: every move from the duplicate into the mapped
    region was "a new place" at an edge's typical odometry, as likely as the true
    hypothesis' known moves (identical blocks, u = 0.02: the duplicate outlived the truth).
    The duplicate's new places stand on mapped ones, which this factor charges.
    """
    xi = graph.estimate(depart)
    here = xi.compose(z)
    ids = np.asarray(graph.nodes())
    est = graph.estimates()
    near = ids[np.hypot(est[:, 0] - here.x(), est[:, 1] - here.y()) < reach]
    near = [int(n) for n in near if n != depart]
    if not near:
        return 0.0
    joints = graph.joint_marginals(depart, near)
    w2 = 0.5 * radius * radius
    total = 0.0
    for n in near:
        xn = graph.estimate(n)
        # The arrival's position with n's relative heading: the innovation is then a pure
        # translation (Logmap exact), and a disk does not care about heading.
        zn = gtsam.Pose2(z.x(), z.y(), xi.between(xn).theta())
        total += _log_apart(mahalanobis_gate(xi, xn, joints[n], zn, z_cov), w2)
    return total


def _log_apart(gate: GateResult, w2: float) -> float:
    """``log(1 - P)``, at least ``log MIN_VACANCY``, with ``P = 2 pi w^2 N(e; 0, S + w^2 I)``
    the probability that a gate's position innovation ``e`` (covariance ``S``) is within
    the disk of the window ``w^2`` (:func:`log_vacancy`, :func:`coincidence_terms`)."""
    e = gate.innovation[:2]
    s = gate.innovation_covariance[:2, :2] + w2 * np.eye(2)
    p = w2 / math.sqrt(float(np.linalg.det(s))) * math.exp(-0.5 * float(e @ np.linalg.solve(s, e)))
    return math.log(max(1.0 - p, MIN_VACANCY))


#: A measurement of "the same pose", for :func:`coincidence_terms`'s gate (the joint
#: marginal carries the uncertainty).
_POINT = np.diag([1e-9, 1e-9, 1e-9])


def coincidence_terms(
    graph: PoseGraph, pairs: Iterable[tuple[int, int]], radius: float
) -> dict[tuple[int, int], float]:
    """``log(1 - P(i and j stand on one place))`` for each pair of map nodes, under the
    graph's current posterior: :func:`log_vacancy`'s term for one mapped node, with the
    relative position of ``j`` in ``i``'s frame (its joint marginal) in place of an
    arrival's. Two places closer than ``radius`` are one; each term is at least
    ``log MIN_VACANCY``.

    Why. The vacancy of a new place is charged once, when the place is made, under what the
    map knew then: where a duplicate of a true revisit is made after a long loop, its
    position relative to the mapped place is uncertain by the loop's error, and the charge
    is a few hundredths of a nat. The duplicate's later loops tie it to the mapped region,
    and under that posterior the two nodes stand on one place, which no map of distinct
    places allows. Re-evaluated after each closure (``association.exclusion``), the term
    falls to ``log MIN_VACANCY`` (-9.2 nats) for each such pair, while a map whose nodes are
    places apart pays nothing."""
    w2 = 0.5 * radius * radius
    out: dict[tuple[int, int], float] = {}
    joints = graph.pair_marginals(pairs)
    for (i, j), joint in joints.items():
        xi, xj = graph.estimate(i), graph.estimate(j)
        # j's position with its own relative heading: the innovation is a pure translation.
        # The gate is called directly (its arguments are the graph's own, already valid):
        # the same numbers as ``graph.mahalanobis_gate`` without its argument checks.
        delta = gtsam.Pose2(0.0, 0.0, xi.between(xj).theta())
        gate = mahalanobis_gate(xi, xj, joint, delta, _POINT)
        out[(i, j)] = _log_apart(gate, w2)
    return out


def close_pairs(graph: PoseGraph, within: float) -> set[tuple[int, int]]:
    """The pairs ``(i, j)``, ``i < j``, of map nodes whose position estimates are closer than
    ``within`` (metres)."""
    ids = np.asarray(graph.nodes())
    if len(ids) < 2:
        return set()
    est = graph.estimates()
    pairs = cKDTree(est[:, :2]).query_pairs(within)
    return {(int(min(ids[a], ids[b])), int(max(ids[a], ids[b]))) for a, b in pairs}


def _wrap(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


__all__ = [
    "FAR_D2",
    "MIN_VACANCY",
    "REPEAT_MIN_TESTS",
    "UNIFORM_WEIGHT",
    "EdgePrior",
    "NewPlaceModel",
    "RepeatModel",
    "close_pairs",
    "coincidence_terms",
    "edge_covariance",
    "edge_frame",
    "log_same_edge",
    "log_vacancy",
    "place_density",
]
