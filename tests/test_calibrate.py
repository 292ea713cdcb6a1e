"""Tests of the PC-method and the UMBmark baseline (hsslam.calibrate).

Data: round trips simulated with the kinematics functions (the simulator's physics) on
HSE-like curved polylines of lognormal length (median 200 m), wheelbase 0.5 m. Random error
u = 0.1: k from the straight-edge formula ``sigma_pos^2 = k s / 2 + 2 k s^3 / (3 b^2)`` at the
median edge s = 200 m, b = 0.5 m (k = 1.875e-5 m).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsslam.calibrate import RoundTrip, pc_method, recalibrate, umbmark
from hsslam.calibrate.roundtrip import heading_pieces
from hsslam.calibrate.synthetic import (
    curved_edge,
    k_for_uncertainty,
    rnna_like_round_trips,
    simulate_round_trip,
)
from hsslam.calibrate.umbmark import simulate_umbmark_runs, umbmark_estimate
from hsslam.errors import CalibrationError
from hsslam.robot.kinematics import (
    SystematicError,
    encoder_readings,
    integrate,
    propagate,
    wheels_along_polyline,
)

B = 0.5
K = k_for_uncertainty(0.1, 200.0, B)
TRUE = SystematicError(E_d=1.02, E_b=1.05)
SEEDS = range(5)
#: Round trips of "one RNNA-like set": the edges of about six nodes of degree 3-4.
N_RNNA = 20


def test_k_preset_value() -> None:
    assert K == pytest.approx(1.875e-5, rel=1e-3)


def _u(sys_err: SystematicError) -> tuple[float, float]:
    c_r, c_l = sys_err.wheel_factors()
    return c_r / sys_err.E_b, c_l / sys_err.E_b


@settings(max_examples=30, deadline=None)
@given(
    length=st.floats(20.0, 400.0),
    seed=st.integers(0, 2**31 - 1),
    E_d=st.floats(0.95, 1.05),
    E_b=st.floats(0.9, 1.1),
)
def test_physical_heading_closures_without_noise(
    length: float, seed: int, E_d: float, E_b: float
) -> None:
    """Derived physical values: reversal +-pi, every mirror-matched drive piece 0, so the
    whole out-and-back loop (turn onto the edge excluded) closes at +-pi."""
    rng = np.random.default_rng(seed)
    true = SystematicError(E_d=E_d, E_b=E_b)
    trip = simulate_round_trip(curved_edge(length, rng), true, B, 0.0, 0.0, rng)
    rows = heading_pieces(trip, 0, B, pieces=8)
    u_r, u_l = _u(true)
    theta = (u_r * rows.sum_r - u_l * rows.sum_l) / B
    assert abs(abs(rows.target[0]) - np.pi) < 1e-12
    np.testing.assert_allclose(theta, rows.target, atol=1e-9)
    assert abs(abs(theta.sum()) - np.pi) < 1e-9
    # The reversal and at least one drive piece; cuts are skipped where both drives do not
    # roll straight around them (seen on 400 m edges: as few as one piece in 300 seeds).
    assert len(rows.target) >= 2


def test_noise_free_recovers_truth_exactly() -> None:
    rng = np.random.default_rng(0)
    trips = rnna_like_round_trips(N_RNNA, TRUE, B, 0.0, 0.0, rng)
    res = pc_method(trips, B)
    assert res.E_d == pytest.approx(1.02, abs=1e-9)
    assert res.E_b == pytest.approx(1.05, abs=1e-9)
    assert res.k_r < 1e-20


@pytest.mark.parametrize("true", [TRUE, SystematicError()], ids=["Ed1.02_Eb1.05", "none"])
def test_pc_method_accuracy_u01(true: SystematicError) -> None:
    """u = 0.1, one RNNA-like set of 20 round trips (about 8 km), 5 seeds: E_d within 0.2 %,
    E_b within 1 %, and each error within 4 of its reported standard errors."""
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        res = pc_method(rnna_like_round_trips(N_RNNA, true, B, K, K, rng), B)
        assert abs(res.E_d / true.E_d - 1) < 0.002
        assert abs(res.E_b / true.E_b - 1) < 0.01
        assert abs(res.E_d - true.E_d) < 4 * res.E_d_se
        assert abs(res.E_b - true.E_b) < 4 * res.E_b_se
        assert res.n_round_trips == N_RNNA


def test_pc_method_standard_errors_are_calibrated() -> None:
    """Over 40 seeds the standardised errors have a spread of about 1."""
    z = []
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        res = pc_method(rnna_like_round_trips(10, TRUE, B, K, K, rng), B)
        z.append([(res.E_d - 1.02) / res.E_d_se, (res.E_b - 1.05) / res.E_b_se])
    spread = np.std(np.array(z), axis=0)
    assert np.all((spread > 0.6) & (spread < 1.5)), spread


def test_whole_loop_closure_is_much_less_precise_for_E_b() -> None:
    """The design choice: the reversal as its own row beats the whole-loop heading closure."""
    err_pieces, err_loop = [], []
    for seed in SEEDS:
        trips = rnna_like_round_trips(N_RNNA, TRUE, B, K, K, np.random.default_rng(seed))
        err_pieces.append(pc_method(trips, B).E_b - 1.05)
        err_loop.append(pc_method(trips, B, rows_mode="loop").E_b - 1.05)
    rms_p, rms_l = np.sqrt(np.mean(np.square(err_pieces))), np.sqrt(np.mean(np.square(err_loop)))
    assert rms_p < 0.2 * rms_l


def test_k_from_50_edges() -> None:
    """k_R, k_L within 25 % from 50 round trips, 5 seeds (k_R = k_L = 1.875e-5 m)."""
    for seed in SEEDS:
        rng = np.random.default_rng(10 + seed)
        res = pc_method(rnna_like_round_trips(50, TRUE, B, K, K, rng), B)
        assert res.k_r == pytest.approx(K, rel=0.25)
        assert res.k_l == pytest.approx(K, rel=0.25)
        assert res.k_r_se == pytest.approx(res.k_r * np.sqrt(2 / (res.n_rows - 2)), rel=1e-9)


def test_only_the_sum_of_k_is_observable() -> None:
    """k_R = 2 k_L: the sum is recovered; the split needs the ratio, which the data cannot give
    (the round-trip heading variance is the same for k = (1, 0) and (0, 1))."""
    k_r, k_l = 1.5 * K, 0.75 * K
    rng = np.random.default_rng(3)
    trips = rnna_like_round_trips(50, TRUE, B, k_r, k_l, rng)
    res = pc_method(trips, B, k_ratio=2.0)
    assert res.k_r + res.k_l == pytest.approx(k_r + k_l, rel=0.25)
    assert res.k_r == pytest.approx(k_r, rel=0.25)
    assert res.k_l == pytest.approx(k_l, rel=0.25)
    loop = np.vstack([trips[0].forward, trips[0].backward])
    _, cov_r = propagate(loop[:, 0], loop[:, 1], B, 1.0, 0.0)
    _, cov_l = propagate(loop[:, 0], loop[:, 1], B, 0.0, 1.0)
    assert cov_r[2, 2] == pytest.approx(cov_l[2, 2], rel=0.03)


def test_scale_is_absorbed_into_E_b() -> None:
    true = SystematicError(E_d=1.02, E_b=1.05, scale=1.03)
    trips = rnna_like_round_trips(10, true, B, 0.0, 0.0, np.random.default_rng(4))
    assumed_one = pc_method(trips, B)
    assert assumed_one.E_d == pytest.approx(1.02, abs=1e-9)
    assert assumed_one.E_b == pytest.approx(1.05 / 1.03, abs=1e-9)  # absorbed
    assert assumed_one.scale == 1.0
    known = pc_method(trips, B, scale=1.03)
    assert known.E_b == pytest.approx(1.05, abs=1e-9)


def test_recalibrate_gives_true_motion_and_matching_covariance() -> None:
    rng = np.random.default_rng(5)
    res = pc_method(rnna_like_round_trips(5, TRUE, B, 0.0, 0.0, rng), B)
    poly = curved_edge(150.0, rng)
    d_r, d_l, _ = wheels_along_polyline(poly, TRUE.E_b * B, 0.3, 1.0)
    m_r, m_l = encoder_readings(d_r, d_l, TRUE, 0.0, 0.0, rng)
    nominal = integrate(m_r, m_l, B)[-1]
    odo, cov = recalibrate(np.stack([m_r, m_l], axis=1), res, B)
    truth = integrate(d_r, d_l, TRUE.E_b * B)[-1]
    assert np.hypot(*(nominal[:2] - truth[:2])) > 10.0  # uncalibrated odometry is far off
    np.testing.assert_allclose(odo[:2], truth[:2], atol=1e-6)
    assert abs(np.angle(np.exp(1j * (odo[2] - truth[2])))) < 1e-9
    # Covariance: with an assumed k, the same as propagating the true wheel distances with c k.
    res_k = type(res)(**{**res.__dict__, "k_r": K, "k_l": K})
    _, cov_k = recalibrate(np.stack([m_r, m_l], axis=1), res_k, B)
    c_r, c_l = TRUE.wheel_factors()
    _, expected = propagate(d_r, d_l, TRUE.E_b * B, K * c_r, K * c_l)
    np.testing.assert_allclose(cov_k, expected, rtol=1e-6)
    assert cov.shape == (3, 3)


def _trips(n: int = 5, seed: int = 6) -> list[RoundTrip]:
    return rnna_like_round_trips(n, TRUE, B, K, K, np.random.default_rng(seed))


def test_bad_input_different_edges_by_length() -> None:
    trips = _trips()
    other = _trips(1, seed=99)[0]
    trips[2] = RoundTrip(forward=trips[2].forward, backward=other.backward)
    lengths = [0.5 * trips[2].forward.sum(), 0.5 * other.backward.sum()]
    assert abs(lengths[0] - lengths[1]) > 0.2 * max(lengths)  # the two edges differ by > 20 %
    with pytest.raises(
        CalibrationError,
        match=r"round trip 2: fields 'forward' and 'backward' are not the same edge",
    ):
        pc_method(trips, B)


def test_bad_input_different_edges_of_equal_length() -> None:
    """A backward run of another edge of the same length (different bends) does not close."""
    trips = _trips(8)
    rng = np.random.default_rng(7)
    fwd_poly, other_poly = curved_edge(200.0, rng), curved_edge(200.0, rng)
    fwd = simulate_round_trip(fwd_poly, TRUE, B, K, K, rng)
    bwd = simulate_round_trip(other_poly, TRUE, B, K, K, rng)
    trips[5] = RoundTrip(forward=fwd.forward, backward=bwd.backward)
    with pytest.raises(
        CalibrationError,
        match=r"round trip 5: fields 'forward' and 'backward' do not retrace the same edge",
    ):
        pc_method(trips, B)


def test_bad_input_nan_empty_shape_count_reversal() -> None:
    trips = _trips()
    nan = trips[1].backward.copy()
    nan[7, 1] = np.nan
    with pytest.raises(
        CalibrationError, match=r"round trip 1: field 'backward' has a non-finite value at row 7"
    ):
        pc_method([*trips[:1], RoundTrip(trips[1].forward, nan), *trips[2:]], B)
    with pytest.raises(CalibrationError, match=r"round trip 3: field 'forward' is empty"):
        pc_method([*trips[:3], (np.empty((0, 2)), trips[3].backward), *trips[4:]], B)
    with pytest.raises(
        CalibrationError, match=r"round trip 0: field 'forward' must have shape \(N, 2\)"
    ):
        pc_method([(trips[0].forward[:, 0], trips[0].backward), *trips[1:]], B)
    with pytest.raises(CalibrationError, match="has 2 round trips, need at least 3"):
        pc_method(trips[:2], B)
    no_reversal = trips[4].backward[1:]  # the reversal is the first row
    with pytest.raises(
        CalibrationError, match=r"round trip 4: field 'backward' must start with a reversal"
    ):
        pc_method([*trips[:4], RoundTrip(trips[4].forward, no_reversal)], B)


def test_umbmark_noise_free_first_order_and_signs() -> None:
    """Small errors of both signs: the estimate recovers the deviation to first order (2 %)."""
    for E_d, E_b in [(1.001, 1.005), (0.999, 0.995), (1.001, 0.995), (0.999, 1.005)]:
        res = umbmark(SystematicError(E_d=E_d, E_b=E_b), 0.0, 0.0, B)
        assert res.E_d - 1 == pytest.approx(E_d - 1, rel=0.05)
        assert res.E_b - 1 == pytest.approx(E_b - 1, rel=0.05)
        cw, ccw = simulate_umbmark_runs(SystematicError(E_d=E_d, E_b=E_b), 0.0, 0.0, B, n=1)
        xy = umbmark_estimate(cw, ccw, 4.0, B, axes="xy")
        assert xy.E_d - 1 == pytest.approx(E_d - 1, rel=0.05)
        assert xy.E_b - 1 == pytest.approx(E_b - 1, rel=0.05)
        assert res.driven_length == 160.0


def test_umbmark_large_error_bias_and_iteration() -> None:
    classic = umbmark(TRUE, 0.0, 0.0, B)
    assert abs(classic.E_b - 1.05) > 0.005  # second-order bias of the one-shot correction
    iterated = umbmark(TRUE, 0.0, 0.0, B, iterations=6)
    assert iterated.E_d == pytest.approx(1.02, abs=1e-9)
    assert iterated.E_b == pytest.approx(1.05, abs=1e-9)


def test_pc_method_beats_umbmark_on_the_same_robot() -> None:
    """Same robot (E_d 1.02, E_b 1.05, u = 0.1): PC-method with 20 round trips vs UMBmark
    n = 5 (160 m), iterated so that its bias does not decide: PC is more accurate on both."""
    pc, um = [], []
    for seed in SEEDS:
        rng = np.random.default_rng(20 + seed)
        res = pc_method(rnna_like_round_trips(N_RNNA, TRUE, B, K, K, rng), B)
        pc.append([res.E_d - 1.02, res.E_b - 1.05])
        u = umbmark(TRUE, K, K, B, rng=rng, iterations=6)
        um.append([u.E_d - 1.02, u.E_b - 1.05])
    rms_pc = np.sqrt(np.mean(np.square(pc), axis=0))
    rms_um = np.sqrt(np.mean(np.square(um), axis=0))
    assert np.all(rms_pc < 0.5 * rms_um), (rms_pc, rms_um)


# --- On the simulator: RNNA-like round trips on the default HSE (3.7 km, ~240 nodes) -------


@pytest.fixture(scope="module")
def default_hse():
    from hsslam.gvg import extract_gvg
    from hsslam.world.hse import hse

    world = hse(seed=0)
    return world, extract_gvg(world)


def _sim_trips(default_hse, systematic, seed: int, n: int):
    from hsslam.calibrate.rnna_trips import rnna_round_trips
    from hsslam.robot import RobotParams, Simulator

    world, gvg = default_hse
    params = RobotParams.from_uncertainty(0.1, gvg, systematic=systematic, n_beams=8)
    return rnna_round_trips(Simulator(world, gvg, params, seed=seed), n), params


@pytest.mark.parametrize("systematic", [(1.02, 1.05), (1.0, 1.0)], ids=["Ed1.02_Eb1.05", "none"])
def test_pc_method_on_simulator_default_hse(default_hse, systematic) -> None:
    """u = 0.1 (RobotParams.from_uncertainty), the edges of one RNNA-like set of 20 round trips
    on the default HSE (about 11 km), 5 seeds: E_d within 0.2 %, E_b within 1 %."""
    E_d, E_b = systematic
    for seed in SEEDS:
        trips, params = _sim_trips(default_hse, systematic, seed, N_RNNA)
        res = pc_method(trips, params.wheelbase)
        assert res.n_round_trips == N_RNNA
        assert abs(res.E_d / E_d - 1) < 0.002
        assert abs(res.E_b / E_b - 1) < 0.01
        assert abs(res.E_b - E_b) < 4 * res.E_b_se


@pytest.mark.slow
def test_k_from_50_edges_on_simulator(default_hse) -> None:
    for seed in SEEDS:
        trips, params = _sim_trips(default_hse, (1.02, 1.05), 50 + seed, 50)
        res = pc_method(trips, params.wheelbase)
        assert res.k_r == pytest.approx(params.k_r, rel=0.25)
        assert res.k_l == pytest.approx(params.k_l, rel=0.25)


# --- Stops off the meet point -------------------------------------------------------------


def _jittered_round_trips(u: float, jitter: float, systematic=(1.0, 1.0), n: int = 40):
    """``n`` round trips (an edge out and straight back) of a robot on a 60-node world that
    stops ``jitter`` metres (1 sigma per axis) off the meet points."""
    import dataclasses

    from hsslam.pipeline import WorldSpec, world_piece
    from hsslam.robot import RobotParams, Simulator
    from hsslam.robot.faults import PerceptionFaults

    grid, piece = world_piece(WorldSpec(size_m=1500, nodes=60, seed=1, blocks="varied"))
    params = RobotParams.from_uncertainty(u, piece.gvg)
    params = dataclasses.replace(
        params,
        faults=PerceptionFaults(stop_jitter=jitter),
        systematic=dataclasses.replace(params.systematic, E_d=systematic[0], E_b=systematic[1]),
    )
    sim = Simulator(grid, piece.gvg, params, seed=2, start_node=piece.start_node)
    rng = np.random.default_rng(0)
    obs, trips = sim.observe(), []
    while len(trips) < n:
        out = sim.traverse(int(rng.integers(len(obs.edge_angles))))
        back = sim.traverse(out.arrival.arrival_index)
        obs = back.arrival
        trips.append(RoundTrip(out.encoders, back.encoders))
    return trips, params.wheelbase


def _fit_dropping(trips, wheelbase, **kwargs):
    """``pc_method`` dropping each round trip it names, as the SLAM's schedule does."""
    from hsslam.errors import RoundTripError

    trips = list(trips)
    while True:
        try:
            return pc_method(trips, wheelbase, min_round_trips=1, **kwargs), len(trips)
        except RoundTripError as exc:
            del trips[exc.index]


def test_a_jittered_round_trip_trimmed_at_its_ends_closes_exactly_without_noise():
    """Noise-free odometry, stops 1 m (1 sigma per axis) off the meet points: with the ends
    trimmed the far-end manoeuvre turns exactly +-pi and every piece 0; the plain split's
    reversal (the turn in place the backward run starts with) is off by the detour."""
    from hsslam.errors import RoundTripError

    trips, b = _jittered_round_trips(0.0, 1.0, n=30)
    margin = 3.0 * np.sqrt(2.0)
    exact, plain_off = 0, 0
    for trip in trips:
        try:
            h = heading_pieces(trip, 0, b, 8, end_margin=margin)
        except RoundTripError:
            continue
        angle = (h.sum_r - h.sum_l) / b
        np.testing.assert_allclose(angle, h.target, atol=1e-9)
        assert abs(h.target[0]) == pytest.approx(np.pi)
        exact += 1
        try:
            p = heading_pieces(trip, 0, b, 8)
            plain_off += abs(((p.sum_r - p.sum_l) / b)[0] - p.target[0]) > 0.05
        except RoundTripError:
            plain_off += 1
    assert exact >= 25
    assert plain_off >= 20


def test_the_pc_method_with_trimmed_ends_recovers_the_systematic_error_under_stop_jitter():
    """u = 0.2, a true E_d 1.02 and E_b 1.05, stops 0.5 m off the meet points, 40 round
    trips: trimmed (``end_margin`` of ``association.stop_sigma``'s 3 sigma) every trip is
    used and E_b comes within 0.03 (measured 1.069); the plain split keeps 3 and gives 1.010."""
    trips, b = _jittered_round_trips(0.2, 0.5, systematic=(1.02, 1.05))
    trimmed, kept = _fit_dropping(trips, b, end_margin=3.0 * np.sqrt(2.0) * 0.5)
    assert kept == 40
    assert trimmed.E_d == pytest.approx(1.02, abs=0.002)
    assert trimmed.E_b == pytest.approx(1.05, abs=0.03)
    plain, kept_plain = _fit_dropping(trips, b)
    assert kept_plain < 10 and abs(plain.E_b - 1.05) > 0.03


def test_a_stretch_in_which_the_wheels_did_not_turn_is_no_heading_row(monkeypatch) -> None:
    """A round trip's piece left empty (a cut at a trimmed end) has zero variance; it is
    left out, so the estimate is the one without it and no weight is infinite."""
    import importlib
    import warnings

    pm = importlib.import_module("hsslam.calibrate.pc_method")  # (the package exports the function)

    trips = _trips()
    plain = pc_method(trips, B)
    real = pm.heading_pieces

    def with_an_empty_row(*args, **kwargs):
        p = real(*args, **kwargs)
        z = np.zeros(1)
        return dataclasses.replace(
            p,
            sum_r=np.concatenate([p.sum_r, z]),
            sum_l=np.concatenate([p.sum_l, z]),
            abs_r=np.concatenate([p.abs_r, z]),
            abs_l=np.concatenate([p.abs_l, z]),
            target=np.concatenate([p.target, z]),
        )

    monkeypatch.setattr(pm, "heading_pieces", with_an_empty_row)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        padded = pc_method(trips, B)
    assert padded.E_d == pytest.approx(plain.E_d, rel=1e-12)
    assert padded.E_b == pytest.approx(plain.E_b, rel=1e-12)
