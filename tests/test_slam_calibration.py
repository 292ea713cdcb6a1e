"""The PC-method's schedule in the SLAM: a round trip it cannot use is dropped, counted and
the run goes on (issue 13: calibration must not end a run)."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest

from hsslam.calibrate import RoundTrip, pc_method
from hsslam.calibrate.synthetic import (
    curved_edge,
    k_for_uncertainty,
    rnna_like_round_trips,
    simulate_round_trip,
)
from hsslam.cli import main
from hsslam.config import SLAMConfig
from hsslam.errors import CalibrationError, RoundTripError
from hsslam.odometry import OdometryModel
from hsslam.robot.kinematics import SystematicError
from hsslam.slam.calibration import CalibrationSchedule

TRUE = SystematicError(E_d=1.02, E_b=1.05)
B = 0.5
K = k_for_uncertainty(0.1, 200.0, B)


def _trips(n: int, seed: int) -> list[RoundTrip]:
    return rnna_like_round_trips(n, TRUE, B, K, K, np.random.default_rng(seed))


def _traversals(trips: list[RoundTrip]) -> list[SimpleNamespace]:
    """Out-and-back traversal records (what the schedule reads of them) for ``trips``."""
    out = []
    for i, trip in enumerate(trips):
        for k, enc in enumerate((trip.forward, trip.backward)):
            out.append(
                SimpleNamespace(
                    step=2 * i + k,
                    slot=0,
                    encoders=enc,
                    length=float(np.abs(enc).sum() / 2),
                    # The come-back leaves through the index it arrived by; the next
                    # out-run does not (so that it starts a new pair).
                    arrival=SimpleNamespace(arrival_index=0 if k == 0 else 1),
                )
            )
    return out


def _odometry() -> OdometryModel:
    return OdometryModel(wheelbase=B, systematic=SystematicError(), k_r=K, k_l=K)


def test_a_fault_of_one_round_trip_names_it():
    trips = _trips(8, seed=6)
    rng = np.random.default_rng(7)
    fwd = simulate_round_trip(curved_edge(200.0, rng), TRUE, B, K, K, rng)
    bwd = simulate_round_trip(curved_edge(200.0, rng), TRUE, B, K, K, rng)
    trips[5] = RoundTrip(forward=fwd.forward, backward=bwd.backward)
    with pytest.raises(RoundTripError, match="round trip 5: ") as info:
        pc_method(trips, B)
    assert (info.value.index, info.value.reason) == (5, "outlier")
    trips[2] = RoundTrip(trips[2].forward, trips[2].backward[1:])  # no reversal
    with pytest.raises(RoundTripError) as info:
        pc_method(trips, B)
    assert (info.value.index, info.value.reason) == (2, "reversal")


def test_an_unusable_come_back_is_dropped_when_seen():
    trips = _trips(4, seed=5)
    trips[1] = RoundTrip(trips[1].forward, trips[1].backward[1:])  # its reversal cut off
    schedule = CalibrationSchedule(SLAMConfig(), B)
    due = [schedule.observe(t) for t in _traversals(trips)]
    assert len(schedule.round_trips) == 3
    assert [(d.step, d.reason, d.round_trip) for d in schedule.drops] == [(3, "reversal", True)]
    assert "must start with a reversal" in schedule.drops[0].message
    assert due[-1] is True  # the third usable round trip is the minimum: calibrate now


def test_an_outlier_is_dropped_and_the_fit_goes_on():
    trips = _trips(8, seed=6)
    rng = np.random.default_rng(7)
    fwd = simulate_round_trip(curved_edge(200.0, rng), TRUE, B, K, K, rng)
    bwd = simulate_round_trip(curved_edge(200.0, rng), TRUE, B, K, K, rng)
    trips[5] = RoundTrip(forward=fwd.forward, backward=bwd.backward)
    schedule = CalibrationSchedule(SLAMConfig(), B)
    for t in _traversals(trips):
        schedule.observe(t)
    assert len(schedule.round_trips) == 8  # the outlier passes the per-trip checks
    model = schedule.recalibrate(_odometry(), step=16)
    assert model is not None and len(schedule.round_trips) == 7
    assert [(d.step, d.reason) for d in schedule.drops] == [(11, "outlier")]
    assert abs(model.systematic.E_d - TRUE.E_d) < 0.01
    assert abs(model.systematic.E_b - TRUE.E_b) < 0.01
    assert schedule.calibrations[-1].round_trips == 7


def test_a_fit_that_fails_keeps_the_model_in_use(monkeypatch):
    import hsslam.slam.calibration as calibration

    def fails(*args, **kwargs):
        raise CalibrationError("pc_method: the heading data give no positive wheel factors")

    monkeypatch.setattr(calibration, "pc_method", fails)
    schedule = CalibrationSchedule(SLAMConfig(), B)
    for t in _traversals(_trips(4, seed=5)):
        schedule.observe(t)
    assert schedule.recalibrate(_odometry(), step=8) is None
    assert [(d.step, d.reason, d.round_trip) for d in schedule.drops] == [(8, "fit", False)]
    assert "no positive wheel factors" in schedule.drops[0].message
    assert schedule.calibrations == [] and len(schedule.round_trips) == 4


def test_an_estimate_that_is_no_robot_keeps_the_model_in_use(monkeypatch):
    import hsslam.slam.calibration as calibration

    monkeypatch.setattr(
        calibration, "pc_method", lambda *a, **k: SimpleNamespace(E_d=-1.0, E_b=1.0, k_r=K, k_l=K)
    )
    schedule = CalibrationSchedule(SLAMConfig(), B)
    for t in _traversals(_trips(3, seed=5)):
        schedule.observe(t)
    assert schedule.recalibrate(_odometry(), step=6) is None
    assert [(d.step, d.reason) for d in schedule.drops] == [(6, "estimate")]
    assert "'E_d' must be positive, got -1.0" in schedule.drops[0].message


def _cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


SMALL = ("--size-m", 800, "--nodes", 30, "--no-progress")


@pytest.mark.parametrize("systematic", ["1,1.5", "2,2"])
def test_a_robot_the_pc_method_cannot_calibrate_runs_and_replays(tmp_path, capsys, systematic):
    """Wheelbase 1.5 or 2 times the nominal one: the come-backs read as turns of about 1.5 pi
    or more, not reversals; each is dropped and the run ends (complete or diverged), and its
    log replays to the same decisions."""
    code, _, err = _cli(capsys, "run", *SMALL, "--systematic", systematic,
                          "--out", tmp_path / "r")  # fmt: skip
    assert code == 0, err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    cal = summary["calibration"]
    assert cal["dropped_round_trips"] > 10 and cal["failed_calibrations"] == 0
    assert cal["reasons"] == {"reversal": cal["dropped_round_trips"]}
    assert "must start with a reversal" in cal["drops"][0]["message"]
    # At E_b = 1.5 some come-backs read just under 1.5 pi and are kept: they calibrate.
    assert all(abs(c["E_b"] - float(systematic.split(",")[1])) < 0.05
               for c in summary["calibrations"])  # fmt: skip
    assert (summary["calibrations"] == []) == (systematic == "2,2")
    assert summary["status"] == "complete" or summary["status"].startswith("diverged")
    code, _, err = _cli(capsys, "replay", tmp_path / "r" / "run.mcap", "--out", tmp_path / "p",
                        "--no-progress")  # fmt: skip
    assert code == 0, err
    again = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert again["calibration"] == cal
    with (
        open(tmp_path / "r" / "associations.csv") as f,
        open(tmp_path / "p" / "associations.csv") as g,
    ):
        assert list(csv.reader(f)) == list(csv.reader(g))


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--uncertainty", "50", "option '--uncertainty': 50.0: must be in [0, 1)"),
        ("--uncertainty", "1", "option '--uncertainty': 1.0: must be in [0, 1)"),
        ("--systematic", "1000,0.001", "option '--systematic': (1000.0, 0.001): must be E_d,E_b"),
        ("--systematic", "2.01,1", "option '--systematic': (2.01, 1.0): must be E_d,E_b each in"),
        ("--systematic", "1,0.49", "option '--systematic': (1.0, 0.49): must be E_d,E_b each in"),
    ],
)
def test_run_settings_out_of_bounds_are_refused(tmp_path, capsys, option, value, message):
    code, out, err = _cli(capsys, "run", *SMALL, option, value, "--out", tmp_path / "r")
    assert code == 1 and out == ""
    assert err.startswith(f"hsslam: error: {message}") and err.count("\n") == 1
    assert len(err) <= 300
    assert not (tmp_path / "r").exists()
