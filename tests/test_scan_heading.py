"""The scan test's heading start (:func:`hsslam.associate.scan.heading_start`): a correlative
search over the heading prior before Gauss-Newton, so that a heading error inside the prior
does not leave the fit in a wrong local minimum (the module docstring of
:mod:`hsslam.associate.scan`, "Start")."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.associate.scan import (
    HEADING_STEPS,
    HEADING_WINDOW,
    heading_start,
    profile_distances,
    scan_test,
)
from hsslam.gvg import extract_gvg
from hsslam.robot.records import Scan
from hsslam.robot.sensor import RayCaster, take_scan
from hsslam.world import hse, load_map

from .helpers import shared_map

SIGMA_HEADING = 0.05
N_BEAMS = 360


def _profile(coeffs: list[float], phi: np.ndarray) -> np.ndarray:
    """A smooth range profile: 12 m plus harmonics ``k = 1, 2, ...`` of amplitudes ``coeffs``."""
    r = np.full_like(phi, 12.0)
    for k, a in enumerate(coeffs, start=1):
        r += a * np.cos(k * phi + 0.7 * k)
    return r


@settings(max_examples=60, deadline=None)
@given(
    coeffs=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=6).filter(
        lambda c: max(abs(a) for a in c) > 0.5
    ),
    step=st.integers(-9, 9),
    heading=st.floats(-math.pi, math.pi),
)
def test_heading_start_recovers_a_rotation_inside_the_window(coeffs, step, heading):
    """The stored scan sees the profile ``r(phi)`` in the node frame; the arrival stands at
    heading ``heading + offset`` and sees ``r(heading + offset + a)`` at robot angle ``a``.
    Told ``heading``, the search returns ``offset`` (a grid point) to within half a grid
    step."""
    grid = SIGMA_HEADING / HEADING_STEPS
    offset = step * grid
    angles = -math.pi + 2.0 * math.pi / N_BEAMS * np.arange(N_BEAMS)
    stored = _profile(coeffs, angles)
    arrival = _profile(coeffs, heading + offset + angles)
    found = heading_start(arrival, angles, stored, angles, heading, SIGMA_HEADING)
    assert abs(found - offset) <= 0.5 * grid + 1e-12
    assert abs(found) <= HEADING_WINDOW * SIGMA_HEADING + 1e-12


def test_heading_start_keeps_zero_where_the_profile_says_nothing():
    """A round room looks the same at every heading: the search keeps the told heading."""
    angles = -math.pi + 2.0 * math.pi / N_BEAMS * np.arange(N_BEAMS)
    ranges = np.full(N_BEAMS, 5.0)
    assert heading_start(ranges, angles, ranges, angles, 0.3, SIGMA_HEADING) == 0.0


@pytest.fixture(scope="module")
def warehouse():
    grid = load_map(shared_map("warehouse032"))
    gvg = extract_gvg(grid)
    nodes = [gvg.node(i) for i in gvg.node_ids]
    crossings = np.array([n.xy for n in nodes if n.degree == 4])
    tees = np.array([n.xy for n in nodes if n.degree == 3])
    return RayCaster(grid), crossings, tees


def _scans(caster, xy, theta_stored, theta_arrival, rng):
    stored = take_scan(caster, np.array([*xy, theta_stored]), N_BEAMS, 80.0, 0.05, rng)
    arrival = take_scan(caster, np.array([*xy, theta_arrival]), N_BEAMS, 80.0, 0.05, rng)
    return stored, arrival


def test_same_place_passes_under_heading_errors_in_a_rack_warehouse(warehouse):
    """warehouse032's crossings of long aisles, the same stop seen twice facing along two of
    its aisles (1 degree beams, 5 cm range noise), tested at headings that err by up to 2 sigma_heading: every test passes
    with the search; without it the fit is caught in a wrong minimum at some errors (the
    failure traced on a u = 0.02 run, where a true known move failed at p = 0)."""
    caster, crossings, _ = warehouse
    rng = np.random.default_rng(11)
    errors = np.linspace(-2.0 * SIGMA_HEADING, 2.0 * SIGMA_HEADING, 17)
    p_with, p_without = [], []
    for xy in crossings[::4]:
        # The robot stops facing along the aisle it came by: beams run down the aisles.
        theta_s = float(rng.integers(4)) * math.pi / 2
        theta_a = theta_s + float(rng.choice([0.5, 1.0, -0.5])) * math.pi
        stored, arrival = _scans(caster, xy, theta_s, theta_a, rng)
        for e in errors:
            h = theta_a - theta_s + e
            args = (arrival, h, stored, 0.05)
            p_with.append(scan_test(*args, sigma_heading=SIGMA_HEADING).p_value)
            p_without.append(
                scan_test(*args, sigma_heading=SIGMA_HEADING, heading_search=False).p_value
            )
    p_with, p_without = np.array(p_with), np.array(p_without)
    assert p_with.size == len(errors) * len(crossings[::4]) >= 150
    assert p_with.min() > 0.05
    # The case the search exists for: without it some of the same tests fail outright.
    assert np.count_nonzero(p_without < 1e-3) >= 1


def test_the_search_does_not_make_a_t_junction_pass_for_a_crossing(warehouse):
    """A T junction of the warehouse's border against crossings, at every heading error the
    other test tries: the search finds no heading inside the prior at which the T's scan
    passes for a crossing's (the closed fourth arm is free space seen against a wall)."""
    caster, crossings, tees = warehouse
    rng = np.random.default_rng(5)
    for xy_t, xy_c in zip(tees[:6], crossings[:: len(crossings) // 6], strict=False):
        stored = take_scan(caster, np.array([*xy_c, 0.0]), N_BEAMS, 80.0, 0.05, rng)
        arrival = take_scan(caster, np.array([*xy_t, 0.0]), N_BEAMS, 80.0, 0.05, rng)
        for e in (-0.05, 0.0, 0.05):
            assert scan_test(arrival, e, stored, 0.05).p_value < 1e-3


def test_partial_scans_start_at_the_told_heading():
    """The search needs full turns (a profile is read around the circle); a half-turn scan
    is fitted from the told heading, as before the search existed."""
    n = 180
    angles = -math.pi / 2 + math.pi / n * np.arange(n)
    ranges = 4.0 + np.cos(3 * angles)
    half = Scan(ranges, -math.pi / 2, math.pi / n, 30.0)
    a = scan_test(half, 0.02, half, 0.05)
    b = scan_test(half, 0.02, half, 0.05, heading_search=False)
    assert a.statistic == b.statistic
    assert a.offset == b.offset


def test_an_accepting_test_gives_the_full_verdict_sooner(warehouse):
    """``accept=0.5`` stops at the first round that passes clearly: the verdict ``p <=
    gamma_s`` is the full test's on the same stop (a pass) and on a T against a crossing (a
    failure: every round runs, so the result is the full test's exactly)."""
    caster, crossings, tees = warehouse
    rng = np.random.default_rng(3)
    for xy in crossings[:: max(1, len(crossings) // 8)]:
        stored, arrival = _scans(caster, xy, 0.0, math.pi / 2, rng)
        for e in (-0.05, 0.0, 0.03):
            full = scan_test(arrival, math.pi / 2 + e, stored, 0.05)
            quick = scan_test(arrival, math.pi / 2 + e, stored, 0.05, accept=0.5)
            assert full.p_value > 0.5 and quick.p_value > 0.5
    stored = take_scan(caster, np.array([*crossings[0], 0.0]), N_BEAMS, 80.0, 0.05, rng)
    arrival = take_scan(caster, np.array([*tees[0], 0.0]), N_BEAMS, 80.0, 0.05, rng)
    full = scan_test(arrival, 0.0, stored, 0.05)
    quick = scan_test(arrival, 0.0, stored, 0.05, accept=0.5)
    assert full.p_value < 1e-3
    assert (quick.p_value, quick.statistic, quick.offset) == (
        full.p_value,
        full.statistic,
        full.offset,
    )


@pytest.fixture(scope="module")
def varied_crossings():
    grid = hse(size_m=1500.0, nodes=60, seed=4)
    gvg = extract_gvg(grid)
    nodes = [gvg.node(i) for i in gvg.node_ids]
    return RayCaster(grid), np.array([n.xy for n in nodes if n.degree == 4])


def test_the_true_alignment_has_the_nearest_profile_where_scans_are_unique(varied_crossings):
    """The recognition scan-tests only the alignment whose heading brings the range profiles
    closest (:func:`~hsslam.associate.scan.profile_distances`). Rough-walled crossings of the
    varied world, each seen twice from headings a quarter-turn multiple apart (plus an error
    of up to 2 sigma_heading, 1 degree beams, 5 cm noise): among the four headings of a +
    crossing's alignments the true one is the nearest every time, the next at least 1.5 times as far, and a
    half-turn scan gives no distance."""
    caster, crossings = varied_crossings
    rng = np.random.default_rng(3)
    assert len(crossings) >= 10
    margins = []
    for xy in crossings:
        theta_s = float(rng.uniform(-math.pi, math.pi))
        turn = int(rng.integers(4))
        theta_a = theta_s + turn * math.pi / 2 + float(rng.uniform(-0.1, 0.1))
        stored, arrival = _scans(caster, xy, theta_s, theta_a, rng)
        told = theta_a - theta_s + float(rng.normal(0.0, SIGMA_HEADING))
        d = profile_distances(arrival, [told + (j - turn) * math.pi / 2 for j in range(4)], stored)
        assert int(np.argmin(d)) == turn
        others = [d[j] for j in range(4) if j != turn]
        margins.append(min(others) / d[turn])
    assert min(margins) > 1.5  # (2.2 at least here, 4.1 the median of 23)
    half = Scan(np.full(180, 4.0), -math.pi / 2, math.pi / 180, 30.0)
    assert profile_distances(half, [0.0], half) is None
