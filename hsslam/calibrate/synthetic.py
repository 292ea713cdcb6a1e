"""Simulated round trips on HSE-like curved edges, for tests and benchmarks.

Same physics as the simulator (:func:`hsslam.robot.kinematics.wheels_along_polyline` then
:func:`~hsslam.robot.kinematics.encoder_readings`): the forward run turns in place onto the
edge and drives the polyline; the backward run starts with the reversal (turn in place onto
the reversed polyline, physically +-pi) and drives it back. This stands in for edges of the
default HSE until the calibration is run on simulator traversals.
"""

from __future__ import annotations

import numpy as np

from hsslam.calibrate.roundtrip import RoundTrip
from hsslam.robot.kinematics import SystematicError, encoder_readings, wheels_along_polyline


def k_for_uncertainty(u: float, length: float, wheelbase: float) -> float:
    """Chong-Kleeman ``k`` (metres) with a 1-sigma end position error of ``u * length`` on a
    straight edge: ``sigma_pos^2 = k s / 2 + 2 k s^3 / (3 b^2)`` (first order, k_R = k_L)."""
    s, b = length, wheelbase
    return (u * s) ** 2 / (s / 2.0 + 2.0 * s**3 / (3.0 * b**2))


def curved_edge(
    length: float, rng: np.random.Generator, segment: float = 6.0, bend: float = 0.12
) -> np.ndarray:
    """A wobbly, bending polyline of about ``length`` metres (world frame, starts at 0, 0).

    Segments of ``U(0.5, 1.5) * segment`` metres; heading changes ``N(0, bend)`` radians at
    each vertex plus an occasional corner of up to 60 degrees (GVG edges bend around blocks).
    """
    n = max(2, int(np.ceil(length / segment)))
    seg = rng.uniform(0.5, 1.5, n)
    seg *= length / seg.sum()
    turns = rng.normal(0.0, bend, n)
    corners = rng.random(n) < 0.05
    turns[corners] += rng.uniform(-np.pi / 3, np.pi / 3, corners.sum())
    heading = rng.uniform(-np.pi, np.pi) + np.cumsum(turns)
    steps = np.stack([seg * np.cos(heading), seg * np.sin(heading)], axis=1)
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def simulate_round_trip(
    polyline: np.ndarray,
    systematic: SystematicError,
    wheelbase_nominal: float,
    k_r: float,
    k_l: float,
    rng: np.random.Generator,
    step: float = 1.0,
    start_heading: float | None = None,
) -> RoundTrip:
    """Encoder readings of driving ``polyline`` out and straight back (see module docstring).

    ``start_heading`` (world, radians) is the heading before the turn onto the edge; random if
    ``None``. The actual wheelbase is ``systematic.E_b * wheelbase_nominal``.
    """
    b = systematic.E_b * wheelbase_nominal
    h0 = rng.uniform(-np.pi, np.pi) if start_heading is None else start_heading
    r1, l1, poses = wheels_along_polyline(polyline, b, h0, step)
    r2, l2, _ = wheels_along_polyline(polyline[::-1], b, float(poses[-1, 2]), step)
    fwd = np.stack(encoder_readings(r1, l1, systematic, k_r, k_l, rng), axis=1)
    bwd = np.stack(encoder_readings(r2, l2, systematic, k_r, k_l, rng), axis=1)
    return RoundTrip(forward=fwd, backward=bwd)


def edge_lengths(
    n: int, median: float, rng: np.random.Generator, spread: float = 0.4
) -> np.ndarray:
    """``n`` lognormal edge lengths (metres) with the given median, clipped to [0.25, 3] x median."""
    return np.clip(median * np.exp(rng.normal(0.0, spread, n)), 0.25 * median, 3.0 * median)


def rnna_like_round_trips(
    n: int,
    systematic: SystematicError,
    wheelbase_nominal: float,
    k_r: float,
    k_l: float,
    rng: np.random.Generator,
    median_length: float = 200.0,
    step: float = 1.0,
) -> list[RoundTrip]:
    """``n`` round trips of independent curved edges with lognormal lengths."""
    lengths = edge_lengths(n, median_length, rng)
    return [
        simulate_round_trip(curved_edge(s, rng), systematic, wheelbase_nominal, k_r, k_l, rng, step)
        for s in lengths
    ]
