"""The new-place test: place density, the look-alike rate, and its effect in MLDA."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import beta

from hsslam.associate import Candidate, FunctionOdometryTest, mlda
from hsslam.associate.novelty import (
    FAR_D2,
    REPEAT_MIN_TESTS,
    UNIFORM_WEIGHT,
    EdgePrior,
    NewPlaceModel,
    RepeatModel,
    edge_frame,
    place_density,
)

from .test_associate import GAMMA, PLUS_SLOTS, TOL, WORLDS, cast, observe, signature, stored_scan


@given(
    k=st.integers(2, 12),
    m=st.integers(2, 12),
    spacing=st.floats(0.5, 300.0),
    theta=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
)
def test_density_of_a_lattice_is_the_grown_rectangle(k, m, spacing, theta, shift):
    """k x m nodes at ``spacing``: a (k-1)s x (m-1)s rectangle grown by s/2 (area plus
    perimeter times s/2 plus a disk of radius s/2), whatever the rotation and translation."""
    ij = np.array([(i, j) for i in range(k) for j in range(m)], dtype=float) * spacing
    c, s = math.cos(theta), math.sin(theta)
    xy = ij @ np.array([[c, s], [-s, c]]) + np.array(shift)
    w, h, r = (k - 1) * spacing, (m - 1) * spacing, spacing / 2
    want = k * m / (w * h + 2 * (w + h) * r + math.pi * r * r) / (2 * math.pi)
    assert place_density(xy, spacing) == pytest.approx(want, rel=1e-6)


def test_density_of_collinear_nodes_and_degenerate_input():
    xy = np.array([[0.0, 0.0], [4.0, 0.0], [8.0, 0.0]])
    # A segment of length 8 grown by 2: 2 * 8 * 2 + pi * 2^2.
    assert place_density(xy, 4.0) == pytest.approx(3 / (32 + 4 * math.pi) / (2 * math.pi))
    assert place_density(xy[:2], 4.0) is None
    assert place_density(xy, 0.0) is None and place_density(xy, math.nan) is None


@given(n=st.integers(1, 200))
def test_look_alike_rate_is_a_lower_bound(n):
    model = NewPlaceModel(min_tests=10)
    model.record([False] * n)
    assert model.look_alike == 0.0 and model.ready == (n >= 10)
    assert model.log_threshold(1e-3) == -math.inf and not model.active
    every = NewPlaceModel()
    every.record([True] * n)
    assert every.active == (n >= 10)
    # All n passed: the 90 % lower bound solves p^n = 0.1.
    assert every.look_alike == pytest.approx(0.1 ** (1 / n), rel=1e-9)
    # None passed: the 90 % upper bound solves (1 - p)^n = 0.1; all passed: it is 1.
    assert model.look_alike_upper == pytest.approx(1.0 - 0.1 ** (1 / n), rel=1e-9)
    assert every.look_alike_upper == 1.0 and NewPlaceModel().look_alike_upper == 1.0
    # Scans count as unique once (1 - p)^n = 0.1 puts p at most 3 %: n >= 76 with no pass.
    assert model.unique == (n >= 76) and not every.unique
    # One pass: unique from 129 tests on (the upper bound solves a beta quantile), so a
    # rare accident among many tests does not make places look alike.
    model.record([True])
    assert model.unique == (n + 1 >= 129)
    assert model.unique == (model.look_alike_upper <= 0.03)


def test_look_alike_rate_of_a_warehouse_like_sample():
    model = NewPlaceModel()
    model.record([True] * 25 + [False] * 75)
    f = model.look_alike
    assert f == pytest.approx(beta.ppf(0.1, 25, 76))
    assert 0.18 < f < 0.25  # below the sample's 0.25, as a lower bound must be
    assert model.log_threshold(0.01) == pytest.approx(math.log(0.01 * f))


@given(passes=st.integers(1, 300), fails=st.integers(0, 300))
def test_look_alike_mean_is_the_jeffreys_posterior_mean(passes, fails):
    """``look_alike_mean`` is the mean of Beta(passes + 1/2, fails + 1/2) and lies between the
    two one-sided 90 % bounds (a pass seen, so the lower one is positive)."""
    model = NewPlaceModel()
    model.record([True] * passes + [False] * fails)
    mean = model.look_alike_mean
    assert mean == pytest.approx(beta.mean(passes + 0.5, fails + 0.5), rel=1e-12)
    assert model.look_alike < mean < model.look_alike_upper or fails == 0


def test_the_score_takes_the_look_alike_mean_when_asked():
    """One pass in 20 tests: the lower bound is 0.0053, the mean 1.5 / 21 = 0.071; a passing
    known move earns ``-log f`` of the configured estimate (5.2 against 2.6 nats)."""
    from hsslam.config import SLAMConfig
    from hsslam.slam.association import Association
    from hsslam.slam.frontend import ArrivalFrontend

    rng = np.random.default_rng(3)
    obs, sig = _plus_case(rng)
    earned = {}
    for rule in ("lower", "mean"):
        config = SLAMConfig().with_overrides(association={"look_alike_score": rule})
        model = NewPlaceModel()
        model.record([True] + [False] * 19)
        association = Association(config, ArrivalFrontend(0.02), 0.05, model)
        earned[rule] = association.known_scan(obs, sig, 0.0)
    assert model.look_alike == pytest.approx(beta.ppf(0.1, 1, 20))
    assert earned["lower"] == pytest.approx(-math.log(beta.ppf(0.1, 1, 20)))
    assert earned["mean"] == pytest.approx(-math.log(1.5 / 21.0))
    assert earned["lower"] - earned["mean"] == pytest.approx(2.61, abs=0.01)


def _plus_case(rng):
    scan = cast(WORLDS["plus"], np.array([0.0, 0.0, 2.0]), rng, 0.05)
    obs, _ = observe(PLUS_SLOTS, 2.0, arrival_slot=3, scan=scan)
    return obs, signature(PLUS_SLOTS, scan=stored_scan(WORLDS["plus"], rng))


def test_new_place_test_removes_a_match_a_look_alike_explains_better():
    """Two identical pluses: node 6 where the odometry puts the robot (log-likelihood 2),
    node 7 elsewhere but close enough for the gate (log-likelihood -6)."""
    obs, sig = _plus_case(np.random.default_rng(21))

    @FunctionOdometryTest
    def odo(node, alignment):
        if abs(math.remainder(alignment.heading - 2.0, 2 * math.pi)) > 0.1:
            return 1e3, 0.0, -500.0
        return {6: (0.5, 0.9, 2.0), 7: (16.0, 1e-3, -6.0)}[node]

    kw = {"angle_tol": TOL, "sigma_range": 0.05, **GAMMA}
    cands = [Candidate(6, sig), Candidate(7, sig)]
    assert mlda(obs, cands, odo, **kw).kind == "ambiguous"
    d = mlda(obs, cands, odo, log_new_place=-3.0, **kw)
    assert d.kind == "match" and d.match[0] == 6
    assert d.counts["scan"] == 2 and d.counts["place"] == 1
    # Only node 7: the new place is likelier, so the arrival is a new node.
    d = mlda(obs, cands[1:], odo, log_new_place=-3.0, **kw)
    assert d.kind == "new" and d.counts["scan"] == 1 and d.counts["place"] == 0
    # An odometry test without a log-likelihood is never removed by it.
    two = FunctionOdometryTest(lambda n, a: odo.fn(n, a)[:2])
    d = mlda(obs, cands[1:], two, log_new_place=-3.0, **kw)
    assert d.kind != "new"


def test_far_hypotheses_are_scan_tested_and_reported():
    """Only nodes whose every alignment the odometry puts beyond FAR_D2 are certainly other
    places: the three wrong headings of the matched plus are that plus turned, not another
    place, and are not counted; a second plus far away in every alignment is tested once,
    under its likeliest alignment, and its scan passes (the two look alike)."""
    rng = np.random.default_rng(22)
    obs, sig = _plus_case(rng)

    @FunctionOdometryTest
    def odo(node, alignment):
        off = abs(math.remainder(alignment.heading - 2.0, 2 * math.pi))
        if node == 6:
            return (0.5, 0.9, 0.0) if off < 0.1 else (FAR_D2 + 1.0, 0.0, -60.0)
        return (FAR_D2 + 1.0 + 100.0 * off, 0.0, -60.0)  # node 7: far in every heading

    kw = {"angle_tol": TOL, "sigma_range": 0.05, **GAMMA}
    d = mlda(obs, [Candidate(6, sig)], odo, far_scan_tests=2, **kw)
    assert d.kind == "match" and d.far_scan == ()
    both = [Candidate(6, sig), Candidate(7, sig)]
    d = mlda(obs, both, odo, far_scan_tests=5, **kw)
    assert d.kind == "match" and d.far_scan == (True,)
    (alike,) = d.far_alike  # the passing far test, with its alignment, for the repeat rate
    assert alike.node == 7 and alike.d2 > FAR_D2 and len(alike.alignment.slot_of) == 4
    assert mlda(obs, both, odo, **kw).far_scan == ()
    assert mlda(obs, both, odo, **kw).far_alike == ()
    assert mlda(obs, both, odo, far_scan_tests=3, use_scan=False, **kw).far_scan == ()


# --- the edge prior: where a traversal to a new place ends ----------------------------------


@given(
    edge=st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-3.1, 3.1)),
    direction=st.floats(-math.pi, math.pi),
)
def test_edge_frame_takes_out_the_turn_before_the_edge(edge, direction):
    """The robot turns on the spot by ``direction`` and drives an edge of shape ``edge``:
    its odometry is ``Pose2(0, 0, direction) * edge``, and :func:`edge_frame` gives the
    shape back."""
    import gtsam

    odo = gtsam.Pose2(0.0, 0.0, direction).compose(gtsam.Pose2(*edge))
    got = edge_frame(np.array([odo.x(), odo.y(), odo.theta()]), direction)
    assert got[:2] == pytest.approx(edge[:2], abs=1e-6)
    assert math.remainder(got[2] - edge[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def _silverman(x):
    q75, q25 = np.percentile(x, [75, 25], axis=0)
    h = 0.9 * np.minimum(x.std(axis=0, ddof=1), (q75 - q25) / 1.34) * len(x) ** -0.2
    return np.diag(h * h)


def test_edge_prior_of_gaussian_edges_is_the_convolved_gaussian():
    """Edges drawn from ``N(mu, P)``: the kernel density at ``mu`` estimates
    ``N(mu; mu, P + 2C + H)`` (a Gaussian convolved with Gaussian kernels). With the
    traversal's covariance ``C = P / 2`` the estimate's relative sampling error over 4,000
    draws is about 1.5 %; far from every edge the density is far below."""
    rng = np.random.default_rng(3)
    mu, p = np.array([200.0, 5.0, 0.1]), np.diag([4.0, 3.0, 0.05]) ** 2
    c = p / 2
    prior = EdgePrior()
    x = rng.multivariate_normal(mu, p, 4000)
    for sample in x:
        prior.record(sample)
    total = p + 2 * c + _silverman(x)
    want = -0.5 * np.linalg.slogdet(2 * math.pi * total)[1]
    assert prior.log_density(mu, c) == pytest.approx(want, abs=0.05)
    assert prior.log_density(mu + np.array([40.0, 0.0, 0.0]), c) < want - 20


def test_edge_prior_wraps_the_heading_and_waits_for_samples():
    prior = EdgePrior(min_samples=20)
    c = np.diag([1.0, 1.0, 0.01])
    for k in range(19):
        prior.record(np.array([100.0 + k % 3, 0.0, math.pi - 0.01]))
    assert prior.log_density(np.array([100.0, 0.0, 0.0]), c) is None
    prior.record(np.array([101.0, 0.0, math.pi - 0.01]))
    across = prior.log_density(np.array([101.0, 0.0, -math.pi + 0.01]), c)
    same = prior.log_density(np.array([101.0, 0.0, math.pi - 0.03]), c)
    assert across == pytest.approx(same, abs=1e-9)  # both 0.02 rad from the samples


def test_edge_prior_mixture_with_the_place_density():
    assert EdgePrior.mix(None, -13.0) == -13.0
    got = EdgePrior.mix(-4.0, -13.0)
    want = math.log((1 - UNIFORM_WEIGHT) * math.exp(-4.0) + UNIFORM_WEIGHT * math.exp(-13.0))
    assert got == pytest.approx(want, rel=1e-12)
    assert EdgePrior.mix(-400.0, -13.0) == pytest.approx(math.log(UNIFORM_WEIGHT) - 13.0)


def test_scan_cache_gives_the_same_decision_without_testing_again(monkeypatch):
    """Two map hypotheses testing the same nodes for one arrival: the second runs no scan
    test and decides the same; another arrival's scan, or another stored scan object with
    equal content, is not served from the cache."""
    import sys

    from hsslam.associate.mlda import ScanCache

    mlda_module = sys.modules["hsslam.associate.mlda"]  # the package exports the function

    rng = np.random.default_rng(23)
    obs, sig = _plus_case(rng)
    odo = FunctionOdometryTest(lambda n, a: (0.5, 0.9, 2.0))  # every heading passes the gate
    kw = {"angle_tol": TOL, "sigma_range": 0.05, **GAMMA}
    cands = [Candidate(6, sig), Candidate(7, sig)]
    calls = []
    real = mlda_module.scan_probability
    monkeypatch.setattr(
        mlda_module, "scan_probability", lambda *a, **k: calls.append(a) or real(*a, **k)
    )
    plain = mlda(obs, cands, odo, **kw)
    n_plain = len(calls)
    cache = ScanCache()
    first = mlda(obs, cands, odo, scan_cache=cache, **kw)
    # Nodes 6 and 7 share one stored scan: each heading is tested once, not once per node.
    assert len(calls) - n_plain == n_plain // 2
    again = len(calls)
    second = mlda(obs, cands, odo, scan_cache=cache, **kw)
    assert len(calls) == again
    assert [h.p_scan for h in plain.scanned] == [h.p_scan for h in first.scanned]
    assert [h.p_scan for h in second.scanned] == [h.p_scan for h in first.scanned]
    copy = type(sig.scan)(
        sig.scan.ranges.copy(), sig.scan.angle_min, sig.scan.angle_increment, sig.scan.max_range
    )
    assert cache.get(obs.scan, (copy, first.scanned[0].alignment.heading)) is None
    other, _ = _plus_case(rng)
    assert cache.get(other.scan, (sig.scan, first.scanned[0].alignment.heading)) is None


@given(
    d=st.floats(0.5, 12.0),
    heading=st.floats(-math.pi, math.pi),
    sigma=st.floats(0.5, 5.0),
    radius=st.floats(1.0, 20.0),
)
def test_vacancy_of_one_nearby_node_is_the_windowed_disk(d, heading, sigma, radius):
    """A node known to the micron ``d`` metres beyond where the odometry (isotropic sigma)
    puts the arrival, at any heading of its own: ``P = w^2 / (sigma^2 + w^2) exp(-d^2 / 2
    (sigma^2 + w^2))`` with ``w^2 = radius^2 / 2``, and the factor is ``1 - P``; a node beyond
    ``reach`` is not asked."""
    import gtsam

    from hsslam.associate.novelty import MIN_VACANCY, log_vacancy
    from hsslam.backend import PoseGraph

    g = PoseGraph()
    g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-12)
    g.add_node(1, 0, (10.0 + d, 0.0, heading), np.eye(3) * 1e-12)
    z, cov = gtsam.Pose2(10.0, 0.0, 0.0), np.diag([sigma**2, sigma**2, 1e-4])
    w2 = radius**2 / 2
    p = w2 / (sigma**2 + w2) * math.exp(-0.5 * d**2 / (sigma**2 + w2))
    want = math.log(max(1 - p, MIN_VACANCY))
    assert log_vacancy(g, 0, z, cov, radius, reach=d + 1.0) == pytest.approx(want, abs=1e-6)
    assert log_vacancy(g, 0, z, cov, radius, reach=d * 0.99) == 0.0


def test_vacancy_where_a_mapped_node_stands_is_the_floor():
    import gtsam

    from hsslam.associate.novelty import MIN_VACANCY, log_vacancy
    from hsslam.backend import PoseGraph

    g = PoseGraph()
    g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-12)
    g.add_node(1, 0, (10.0, 0.0, 0.0), np.eye(3) * 1e-12)
    g.add_node(2, 1, (10.0, 0.0, 0.0), np.eye(3) * 1e-12)  # 20 m out: a second, far factor
    z = gtsam.Pose2(10.0, 0.0, 0.0)
    got = log_vacancy(g, 0, z, np.diag([1e-6, 1e-6, 1e-6]), 5.0, reach=15.0)
    # Node 1 stands there (the floor); node 2, 10 m on, is inside the Gaussian window's
    # tail: exp(-10^2 / (2 * 12.5)).
    assert got == pytest.approx(math.log(MIN_VACANCY) + math.log(1 - math.exp(-4.0)), abs=1e-4)


def test_the_look_alike_rate_is_in_doubt_until_one_way_is_shown():
    """No test yet, or a few without a pass: in doubt (shown_alike 0). 76 without a pass:
    unique (shown_alike 0, no longer in doubt). A pass among few tests: places look alike
    (shown_alike the lower bound)."""
    model = NewPlaceModel()
    assert model.in_doubt and model.shown_alike == 0.0
    model.record([False] * 75)
    assert model.in_doubt and model.shown_alike == 0.0
    model.record([False])
    assert model.unique and not model.in_doubt and model.shown_alike == 0.0
    alike = NewPlaceModel()
    alike.record([True] + [False] * 9)
    assert not alike.in_doubt and not alike.unique
    assert alike.shown_alike == alike.look_alike > 0.0


# --- the repeat rate: the world repeating around a look-alike -------------------------------


def test_repeat_rate_is_a_lower_bound_once_enough_tests():
    """0 before REPEAT_MIN_TESTS tests and without a pass; then the one-sided 90 %
    Clopper-Pearson lower bound (all of n passed: 0.1 ** (1 / n))."""
    model = RepeatModel()
    for _ in range(REPEAT_MIN_TESTS - 1):
        model.record(True)
    assert model.rate == 0.0 and model.credit(0.1) == 0.0
    model.record(True)
    assert model.rate == pytest.approx(0.1 ** (1 / REPEAT_MIN_TESTS), rel=1e-9)
    model.record(False)
    assert model.rate == pytest.approx(beta.ppf(0.1, 5, 2), rel=1e-9)
    never = RepeatModel()
    for _ in range(50):
        never.record(False)
    assert never.rate == 0.0 and never.credit(0.05) == 0.0


@given(passes=st.integers(1, 200), fails=st.integers(0, 200), f=st.floats(1e-4, 0.999))
def test_repeat_credit_lies_between_nothing_and_a_match(passes, fails, f):
    """``log((1 - rho) + rho / f)``: 0 at rho 0, ``-log f`` (a match's scan term) at rho 1,
    and in between for any rho; nothing for f outside (0, 1)."""
    model = RepeatModel(tests=passes + fails, passes=passes)
    rho = model.rate
    credit = model.credit(f)
    assert credit == pytest.approx(math.log((1 - rho) + rho / f), rel=1e-9, abs=1e-12)
    assert -1e-12 <= credit <= -math.log(f) + 1e-12
    assert model.credit(0.0) == 0.0 and model.credit(1.0) == 0.0


# --- the exclusion: two map nodes cannot be one place ---------------------------------------


@given(
    d=st.floats(0.0, 30.0),
    sigma=st.floats(0.05, 20.0),
    heading=st.floats(-3.0, 3.0),
    radius=st.floats(0.5, 10.0),
)
def test_coincidence_of_two_nodes_is_the_windowed_disk(d, sigma, heading, radius):
    """Node 1 is ``d`` metres from node 0 (estimate), their relative position uncertain by an
    isotropic ``sigma`` (the factor between them), at any heading of its own: ``P = w^2 /
    (sigma^2 + w^2) exp(-d^2 / 2 (sigma^2 + w^2))``, ``w^2 = radius^2 / 2``, the term
    ``log(1 - P)`` (at least ``log MIN_VACANCY``), as :func:`log_vacancy` charges an arrival."""
    from hsslam.associate.novelty import MIN_VACANCY, coincidence_terms
    from hsslam.backend import PoseGraph

    g = PoseGraph()
    g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-12)
    g.add_node(1, 0, (d, 0.0, heading), np.diag([sigma**2, sigma**2, 1e-4]))
    w2 = radius**2 / 2
    p = w2 / (sigma**2 + w2) * math.exp(-0.5 * d**2 / (sigma**2 + w2))
    want = math.log(max(1 - p, MIN_VACANCY))
    got = coincidence_terms(g, [(0, 1)], radius)
    assert got.keys() == {(0, 1)}
    assert got[(0, 1)] == pytest.approx(want, abs=1e-6, rel=1e-6)


@given(
    xy=st.lists(st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0)), min_size=2, max_size=12),
    within=st.floats(0.5, 40.0),
)
def test_close_pairs_are_the_pairs_within_the_distance(xy, within):
    """Against a brute-force count of every pair (ids ordered, each pair once)."""
    from hsslam.associate.novelty import close_pairs
    from hsslam.backend import PoseGraph

    g = PoseGraph()
    g.add_first(0, (*xy[0], 0.0), np.eye(3) * 1e-12)
    for k, (x, y) in enumerate(xy[1:], start=1):
        g.add_node(k, 0, (x - xy[0][0], y - xy[0][1], 0.0), np.eye(3) * 1e-6)
    est = g.estimates()
    ids = list(g.nodes())
    want = {
        (min(ids[a], ids[b]), max(ids[a], ids[b]))
        for a in range(len(ids))
        for b in range(a + 1, len(ids))
        if math.hypot(*(est[a, :2] - est[b, :2])) < within
        and abs(math.hypot(*(est[a, :2] - est[b, :2])) - within) > 1e-6
    }
    got = {
        p
        for p in close_pairs(g, within)
        if abs(math.dist(est[ids.index(p[0]), :2], est[ids.index(p[1]), :2]) - within) > 1e-6
    }
    assert got == want


def test_a_duplicate_tied_to_its_place_is_charged_once():
    """A hypothesis whose node 2 duplicates node 1 (one place, 0.2 m apart): first their
    relative position is uncertain by 50 m (a long loop's error), and the re-evaluation
    charges next to nothing; a closure ties node 2 to node 1, and it charges the pair's term
    under the new posterior, some 7 nats; asked again, nothing more (the score holds the
    ledger's sum)."""
    from hsslam.associate.novelty import coincidence_terms
    from hsslam.backend import PoseGraphConfig
    from hsslam.config import SLAMConfig
    from hsslam.explore import make_strategy
    from hsslam.slam.association import Association
    from hsslam.slam.frontend import ArrivalFrontend
    from hsslam.slam.hypothesis import MapHypothesis

    config = SLAMConfig().with_overrides(association={"exclusion": True})
    association = Association(config, ArrivalFrontend(0.02), 0.05, NewPlaceModel())
    h = MapHypothesis.empty(PoseGraphConfig(), make_strategy("rnna"))
    h.graph.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-12)
    h.graph.add_node(1, 0, (15.0, 0.0, 0.0), np.eye(3) * 1e-4)
    h.graph.add_node(2, 0, (15.2, 0.0, 0.0), np.diag([2500.0, 2500.0, 1e-2]))
    for k in range(3, 9):  # places 20 m apart
        h.graph.add_node(k, 0, (0.0, 20.0 * k, 0.0), np.eye(3) * 1e-4)
    for _ in range(9):
        h.belief.add_node(np.array([0.0, math.pi]), "meet")
    for k in range(5):  # five edges of 10 m: the vacancy's radius is 5 m
        h.belief.link(k, 0, k + 1, 1, 10.0)
    loose = association.exclusion_delta(h)
    assert -0.01 < loose < 0.0 and set(h.exclusion) == {(1, 2)}
    h.graph.add_between(1, 2, (0.2, 0.0, 0.0), np.eye(3) * 1e-4)
    tied = association.exclusion_delta(h)
    want = coincidence_terms(h.graph, [(1, 2)], 5.0)[(1, 2)]
    assert loose + tied == pytest.approx(want, abs=1e-9) and want < -5.0
    assert h.exclusion == {(1, 2): pytest.approx(want)}
    assert association.exclusion_delta(h) == pytest.approx(0.0, abs=1e-9)


# --- a copy's odometry: the same edge shape ---------------------------------------------------


@given(
    passes=st.integers(5, 200),
    fails=st.integers(0, 200),
    f=st.floats(1e-3, 0.9),
    log_r=st.floats(-20.0, 20.0),
)
def test_repeat_credit_with_the_copys_odometry(passes, fails, f, log_r):
    """``log((1 - rho) + rho r / f)``; ``r = 1`` is the scan's credit alone."""
    model = RepeatModel(tests=passes + fails, passes=passes)
    rho = model.rate
    got = model.credit(f, log_r)
    if rho <= 0.0:
        assert got == 0.0
        return
    assert got == pytest.approx(math.log((1 - rho) + rho * math.exp(log_r) / f), rel=1e-9, abs=1e-9)
    assert model.credit(f, 0.0) == pytest.approx(math.log((1 - rho) + rho / f), rel=1e-12)


@given(
    dx=st.floats(-2.0, 2.0),
    dy=st.floats(-2.0, 2.0),
    dth=st.floats(-3.0, 3.0),
    sx=st.floats(0.05, 3.0),
    sth=st.floats(0.01, 0.5),
)
def test_same_edge_density_is_the_gaussian_of_the_difference(dx, dy, dth, sx, sth):
    """Against scipy's multivariate normal of the difference (heading wrapped), both
    covariances summed."""
    from scipy.stats import multivariate_normal

    from hsslam.associate.novelty import log_same_edge

    a = np.array([10.0 + dx, dy, dth])
    b = np.array([10.0, 0.0, 0.0])
    ca, cb = np.diag([sx**2, 0.5 * sx**2, sth**2]), np.diag([0.3, 0.2, 0.01])
    d = a - b
    d[2] = math.remainder(d[2], 2 * math.pi)
    want = multivariate_normal(np.zeros(3), ca + cb).logpdf(d)
    assert log_same_edge(a, ca, b, cb) == pytest.approx(want, rel=1e-9, abs=1e-9)


@given(direction=st.floats(-math.pi, math.pi), x=st.floats(1.0, 50.0), y=st.floats(-5.0, 5.0))
def test_edge_covariance_is_edge_frames_jacobian(direction, x, y):
    """``edge_covariance`` is ``J C J^T`` with ``J`` the (numeric) Jacobian of
    :func:`edge_frame`: a random covariance's samples, mapped, have that covariance."""
    from hsslam.associate.novelty import edge_covariance

    odo = np.array([x, y, 0.3])
    eps = 1e-6
    jac = np.column_stack(
        [
            (edge_frame(odo + eps * e, direction) - edge_frame(odo, direction)) / eps
            for e in np.eye(3)
        ]
    )
    cov = np.array([[2.0, 0.3, 0.1], [0.3, 1.0, -0.05], [0.1, -0.05, 0.04]])
    assert np.allclose(edge_covariance(cov, direction), jac @ cov @ jac.T, atol=1e-5)
