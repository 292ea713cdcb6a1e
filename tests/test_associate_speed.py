"""Equivalence tests of the fast association code against straightforward references.

The fast paths (all cyclic shifts of all candidates in one numpy evaluation, the stored-scan
cache of the scan test, the joint-marginal cache of the pose graph) must not change a single
association decision, so they are compared with the one-at-a-time versions for exact
equality, not within a tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from hsslam.associate import (
    Candidate,
    FunctionOdometryTest,
    NodeSignature,
    angle_tolerance,
    deterministic_alignments,
    mlda,
    scan_test,
)
from hsslam.associate import scan as scan_mod
from hsslam.associate.deterministic import alignments_per_candidate, fit_shift
from hsslam.associate.records import Alignment, wrap
from hsslam.backend import PoseGraph
from hsslam.backend.gate import chi2_sf
from hsslam.errors import BackendError
from hsslam.robot.records import Observation, Scan

EMPTY_SCAN = Scan(np.full(8, np.inf), -math.pi, math.pi / 4, 30.0)
TOL = angle_tolerance(0.02)


def reference_alignments(
    obs: Observation, sig: NodeSignature, angle_tol: float, entry_slots=None
) -> list[Alignment]:
    """The deterministic layer written as the plain loop over shifts it stands for."""
    if obs.degree != sig.degree or obs.node_type != sig.node_type or obs.degree == 0:
        return []
    edges = np.asarray(obs.edge_angles, dtype=float)
    allowed = None if entry_slots is None else {int(s) for s in entry_slots}
    found = []
    for shift in range(obs.degree):
        a = fit_shift(edges, sig.slot_angles, shift)
        if a.residual > angle_tol:
            continue
        if allowed is not None and a.slot_of[obs.arrival_index] not in allowed:
            continue
        found.append(a)
    return sorted(found, key=lambda a: a.residual)


def sorted_angles(draw, deg: int) -> np.ndarray:
    while True:
        raw = draw(
            st.lists(
                st.floats(-math.pi, math.pi, exclude_max=True),
                min_size=deg,
                max_size=deg,
                unique=True,
            )
        )
        arr = np.sort(np.asarray(raw, dtype=float))
        if deg < 2 or np.all(np.diff(arr) > 0.0):
            return arr


@st.composite
def world_case(draw):
    """An observation and candidates that are rotated, noisy copies of it (so that many
    alignments pass, some near the tolerance) plus unrelated nodes of mixed degree and type."""
    deg = draw(st.integers(1, 6))
    node_type = "boundary" if deg == 1 and draw(st.booleans()) else "meet"
    edges = sorted_angles(draw, deg)
    arrival = draw(st.integers(0, deg - 1))
    obs = Observation(deg, node_type, edges, arrival, EMPTY_SCAN)
    cands = []
    for _ in range(draw(st.integers(0, 12))):
        kind = draw(st.sampled_from(["copy", "random", "other_type"]))
        if kind == "copy":
            rot = draw(st.floats(-math.pi, math.pi))
            noise = np.array(
                draw(st.lists(st.floats(-2 * TOL, 2 * TOL), min_size=deg, max_size=deg))
            )
            slots = np.sort(np.asarray(wrap(edges + rot + noise), dtype=float))
            if deg > 1 and not np.all(np.diff(slots) > 0.0):
                continue
            sig = NodeSignature(slots, node_type, EMPTY_SCAN)
        elif kind == "random":
            d = draw(st.integers(1, 6))
            sig = NodeSignature(sorted_angles(draw, d), node_type, EMPTY_SCAN)
        else:
            sig = NodeSignature(
                edges, "meet" if node_type == "boundary" else "boundary", EMPTY_SCAN
            )
        entry = draw(st.one_of(st.none(), st.lists(st.integers(0, 6), max_size=4)))
        cands.append((sig, None if entry is None else tuple(entry)))
    tol = draw(st.sampled_from([TOL, 0.5 * TOL, math.pi, 0.0]))
    return obs, cands, tol


@settings(max_examples=400, deadline=None)
@given(world_case())
def test_vectorised_deterministic_layer_equals_the_loop(case):
    obs, cands, tol = case
    expected = [reference_alignments(obs, sig, tol, entry) for sig, entry in cands]
    assert alignments_per_candidate(obs, cands, tol) == expected
    for (sig, entry), want in zip(cands, expected, strict=True):
        got = deterministic_alignments(obs, sig, tol, entry)
        # Alignment equality compares floats exactly: the same headings to the last bit.
        assert got == want


def test_symmetric_plus_keeps_shift_order_among_equal_residuals():
    plus = np.array([-math.pi, -math.pi / 2, 0.0, math.pi / 2])
    obs = Observation(4, "meet", plus, 1, EMPTY_SCAN)
    got = alignments_per_candidate(obs, [(NodeSignature(plus, "meet", EMPTY_SCAN), None)], TOL)
    want = reference_alignments(obs, NodeSignature(plus, "meet", EMPTY_SCAN), TOL)
    assert [a.slot_of for a in got[0]] == [a.slot_of for a in want]
    assert len(got[0]) == 4
    assert [a.heading for a in got[0]] == [a.heading for a in want]


def test_candidate_records_are_accepted_as_they_are():
    # mlda passes Candidate records through; their field order is (node, signature, entry).
    sig = NodeSignature(np.array([-2.0, 0.5]), "meet", EMPTY_SCAN)
    cand = Candidate(7, sig, (0,))
    obs = Observation(2, "meet", np.array([-2.0, 0.5]), 0, EMPTY_SCAN)
    got = alignments_per_candidate(obs, [(cand.signature, cand.entry_slots)], TOL)
    assert got == [reference_alignments(obs, sig, TOL, (0,))]
    assert got[0][0].entry_slot(0) == 0


# ------------------------------------------------------------------------------ scan cache


def corridor_scan(rng: np.random.Generator, heading: float, n_beams: int = 360) -> Scan:
    """A plus crossing of two 4 m streets, scanned from near the node (ray marching)."""
    inc = 2 * math.pi / n_beams
    beams = -math.pi + inc * np.arange(n_beams)
    t = np.arange(0.005, 30.0, 0.02)
    ang = heading + beams[:, None]
    x, y = rng.normal(0, 0.1) + t * np.cos(ang), rng.normal(0, 0.1) + t * np.sin(ang)
    free = (np.abs(y) < 2.0) | (np.abs(x) < 2.0)
    ranges = np.where(free.all(axis=1), np.inf, t[np.argmin(free, axis=1)])
    ranges = np.where(np.isfinite(ranges), ranges + rng.normal(0, 0.05, n_beams), ranges)
    return Scan(ranges, -math.pi, inc, 30.0)


def test_cached_stored_scan_gives_the_uncached_result():
    rng = np.random.default_rng(11)
    stored = corridor_scan(rng, 0.0)
    headings = (0.3, 1.9, -2.4)
    arrivals = [corridor_scan(rng, h) for h in headings]
    fresh = []
    for a, h in zip(arrivals, headings, strict=True):
        scan_mod._STORED_CACHE.clear()  # every call prepares the stored scan from scratch
        fresh.append(scan_test(a, h + 0.01, stored, 0.05))
    cached = [scan_test(a, h + 0.01, stored, 0.05) for a, h in zip(arrivals, headings, strict=True)]
    assert len(scan_mod._STORED_CACHE) == 1
    # Exactly the same statistics and offsets, not merely close ones.
    assert cached == fresh
    assert all(t.p_value > 1e-3 for t in cached)


def test_stored_scan_changed_in_place_is_prepared_again():
    rng = np.random.default_rng(12)
    stored = corridor_scan(rng, 0.0)
    arrival = corridor_scan(rng, 0.7)
    before = scan_test(arrival, 0.7, stored, 0.05)
    stored.ranges[:] = np.where(np.isfinite(stored.ranges), 0.5 * stored.ranges, np.inf)
    after = scan_test(arrival, 0.7, stored, 0.05)
    scan_mod._STORED_CACHE.clear()
    assert after == scan_test(arrival, 0.7, stored, 0.05)
    # Half the ranges is another place: the p-value collapses.
    assert before.p_value > 1e-3
    assert after.p_value < 1e-6


# ------------------------------------------------------------------------------ joint marginal


def small_loop() -> PoseGraph:
    g = PoseGraph()
    g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-6)
    step = np.diag([0.04, 0.04, 1e-3])
    for k in range(1, 6):
        g.add_node(k, k - 1, (10.0, 0.0, math.pi / 3), step)
    return g


def test_joint_marginal_cache_is_exact_and_emptied_by_an_update():
    g = small_loop()
    first = g.joint_marginal(5, 1)
    again = g.joint_marginal(5, 1)
    assert np.array_equal(first, again)
    again[0, 0] = -1.0  # a caller's copy: the cache must not see it
    assert g.joint_marginal(5, 1)[0, 0] == first[0, 0]
    # The other order is its own query (gtsam's result differs from the swapped blocks in the
    # last bits, so the cache keeps ordered pairs apart).
    swapped = g.joint_marginal(1, 5)
    np.testing.assert_allclose(swapped[:3, :3], first[3:, 3:], rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(swapped[:3, 3:], first[3:, :3], rtol=1e-12, atol=1e-18)
    # A closure shrinks the uncertainty: a stale cache would return the old matrix.
    g.add_between(5, 0, (10.0, 0.0, math.pi / 3), np.diag([0.04, 0.04, 1e-3]))
    closed = g.joint_marginal(5, 1)
    assert closed[0, 0] < 0.8 * first[0, 0]
    fresh = PoseGraph()
    fresh.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-6)
    for r in g.factors()[1:]:
        if r.j not in fresh:
            fresh.add_node(r.j, r.i, r.measurement, r.covariance)
        else:
            fresh.add_between(r.i, r.j, r.measurement, r.covariance)
    np.testing.assert_allclose(fresh.joint_marginal(5, 1), closed, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------------------ p-values


@settings(max_examples=300, deadline=None)
@given(
    x=st.one_of(st.floats(-10.0, 2000.0), st.sampled_from([0.0, -0.0, math.inf])),
    dof=st.one_of(st.just(3.0), st.floats(1.0, 2000.0)),
)
def test_chi2_sf_is_scipys_to_the_bit(x, dof):
    got = chi2_sf(x, dof)
    assert got == float(chi2.sf(x, dof))
    assert 0.0 <= got <= 1.0


def test_joint_marginals_of_many_candidates_match_the_pair_queries():
    g = small_loop()
    g.add_between(5, 0, (10.0, 0.0, math.pi / 3), np.diag([0.04, 0.04, 1e-3]))
    many = g.joint_marginals(3, [0, 5, 1, 5, 3])
    assert sorted(many) == [0, 1, 5]  # distinct, without the query node itself
    for j, joint in many.items():
        np.testing.assert_allclose(joint, g.joint_marginal(3, j), rtol=1e-9, atol=1e-15)
    assert g.joint_marginals(3, [3]) == {}


def test_mlda_calls_prefetch_once_with_the_deterministic_survivors():
    plus = np.array([-math.pi, -math.pi / 2, 0.0, math.pi / 2])
    tee = np.array([-math.pi, 0.0, math.pi / 2])
    obs = Observation(4, "meet", plus, 0, EMPTY_SCAN)
    cands = [
        Candidate(9, NodeSignature(plus, "meet", EMPTY_SCAN), (0, 1)),
        Candidate(4, NodeSignature(tee, "meet", EMPTY_SCAN), None),  # degree 3: filtered
        Candidate(2, NodeSignature(plus, "meet", EMPTY_SCAN), None),
    ]

    def odometry(node: int, alignment: Alignment) -> tuple[float, float]:
        d2 = 1.0 + node + abs(alignment.heading)
        return d2, float(chi2.sf(d2, 3))

    class Recording:
        """An OdometryTest (structurally) that records its prefetch calls and tests."""

        def __init__(self) -> None:
            self.calls: list[tuple[str, object]] = []

        def prefetch(self, nodes):
            self.calls.append(("prefetch", list(nodes)))

        def __call__(self, node, alignment):
            self.calls.append(("test", node))
            d2, p = odometry(node, alignment)
            return d2, p, math.nan

    recording = Recording()
    kw = {
        "angle_tol": TOL,
        "sigma_range": 0.05,
        "gamma_o": 1e-6,
        "gamma_s": 1e-3,
        "use_scan": False,
    }
    plain = mlda(obs, cands, FunctionOdometryTest(odometry), **kw)
    fetched = mlda(obs, cands, recording, **kw)
    assert recording.calls[0] == ("prefetch", [2, 9])
    assert [c for c in recording.calls if c[0] == "prefetch"] == [("prefetch", [2, 9])]
    assert {n for kind, n in recording.calls[1:]} == {2, 9}
    assert fetched == plain
    # No deterministic survivor: nothing to prefetch, nothing tested.
    empty = Recording()
    assert mlda(obs, cands[1:2], empty, **kw).kind == "new" and empty.calls == []
    # Node 9 enters through slot 0 or 1 (2 shifts), node 2 through any (4 shifts).
    assert plain.counts["deterministic"] == 6


def test_joint_marginals_in_chunks_match_the_pair_queries(monkeypatch):
    import hsslam.backend.pose_graph as pg

    monkeypatch.setattr(pg, "MAX_JOINT_KEYS", 2)
    g = small_loop()
    many = g.joint_marginals(0, [5, 4, 3, 2, 1])
    assert sorted(many) == [1, 2, 3, 4, 5]
    for j, joint in many.items():
        np.testing.assert_allclose(joint, g.joint_marginal(0, j), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("max_keys", [2, 3, 128])
def test_pair_marginals_match_the_pair_queries_in_any_grouping(monkeypatch, max_keys):
    """Many pairs from few queries (the exclusion's coincidence terms): each pair's 6x6 is
    its own query's, ordered as asked, whatever the grouping of keys."""
    import hsslam.backend.pose_graph as pg

    monkeypatch.setattr(pg, "MAX_JOINT_KEYS", max_keys)
    g = small_loop()
    g.add_between(5, 0, (10.0, 0.0, math.pi / 3), np.diag([0.04, 0.04, 1e-3]))
    pairs = [(0, 5), (3, 1), (2, 4), (5, 0), (1, 2)]
    many = g.pair_marginals(pairs)
    assert list(many) == pairs
    for (i, j), joint in many.items():
        np.testing.assert_allclose(joint, g.joint_marginal(i, j), rtol=1e-9, atol=1e-15)
    assert g.pair_marginals([]) == {}
    with pytest.raises(BackendError, match="two distinct nodes"):
        g.pair_marginals([(2, 2)])
