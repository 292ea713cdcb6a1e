"""Tests of hsslam.eval.report: the frozen run report and the summary.json made from it."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from hsslam.eval.report import RunReport, StepTimes, jsonable
from hsslam.pipeline import WorldSpec, replay, run

from .helpers import ROOT
from .test_pipeline import strip_truth

MAP = ROOT / "data" / "small_world" / "map.yaml"
LOG = ROOT / "data" / "small_run" / "run.mcap"

#: summary.json's top-level keys in file order, as the pipeline wrote them before the report
#: was typed (live run). Add keys at need; never rename or drop one.
LIVE_KEYS = [
    "gvg_nodes", "gvg_edges", "mapped_nodes", "arrivals", "associations", "success_rate",
    "map_correct", "first_error_association", "clean_fraction", "travel_length_m",
    "odometric_travel_m", "max_open_nodes", "open_nodes_after_new", "node_ate_m",
    "map_node_ate_m", "wall_time_s", "step_time_ms", "rejected_closures", "new_place_test",
    "hypotheses", "calibrations", "calibration", "odometry_model", "config", "uncertainty",
    "seed", "systematic", "world", "status", "truncated_log", "robot", "versions",
    "ground_truth", "perception_faults", "injected_false_closures",
]  # fmt: skip
#: A replay's: ``replay_of`` first of the setup keys, ``seed`` before ``uncertainty``.
REPLAY_KEYS = [
    *LIVE_KEYS[: LIVE_KEYS.index("uncertainty")],
    "replay_of", "seed", "uncertainty",
    *LIVE_KEYS[LIVE_KEYS.index("systematic") :],
]  # fmt: skip
NESTED_KEYS = {
    "associations": ["correct", "false_match", "missed_match", "ambiguous"],
    "step_time_ms": ["median", "p95"],
    "new_place_test": [
        "far_scan_tests", "far_scan_passes", "look_alike", "rejections", "repeat_tests",
        "repeat_passes", "repeat_rate",
    ],
    "hypotheses": ["max_alive", "forks", "commits", "pruned", "revivals", "reserved", "restored"],
    "calibration": ["dropped_round_trips", "failed_calibrations", "reasons", "drops"],
    "odometry_model": ["E_d", "E_b", "k_r", "k_l"],
    "perception_faults": ["rates", "drawn", "known_moves_wrong", "unobserved_nodes",
        "map_correct_observed",
    ],
    "injected_false_closures": [
        "injected", "detected", "undone", "arrivals_to_detect", "detected_by", "steps",
        "map_nodes", "wrong_by_truth",
    ],
}  # fmt: skip
PIECE_KEYS = ["rank", "pieces", "nodes", "edges", "left_out_nodes", "start_node", "start_xy"]
MAP_WORLD_KEYS = ["kind", "path", "sha256", "image_sha256", "piece"]
CALIBRATION_KEYS = ["step", "round_trips", "E_d", "E_b", "k_r", "k_l"]
VERSION_KEYS = ["hsslam", "python", "numpy", "scipy", "networkx", "gtsam"]


@pytest.fixture(scope="module")
def live() -> RunReport:
    # A systematic error, so that the PC-method calibrates and `calibrations` has entries.
    return run(
        WorldSpec(map=MAP), uncertainty=0.2, seed=0, systematic=(1.02, 1.05), out=None,
        progress=False,
    )  # fmt: skip


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> RunReport:
    return replay(LOG, out=tmp_path_factory.mktemp("replay") / "out", progress=False)


@pytest.fixture(scope="module")
def untruthful(tmp_path_factory: pytest.TempPathFactory) -> RunReport:
    tmp = tmp_path_factory.mktemp("no_truth")
    strip_truth(LOG, tmp / "run.mcap")
    return replay(tmp / "run.mcap", out=tmp / "out", map_path=MAP, progress=False)


def _check_nested(summary: dict) -> None:
    for key, want in NESTED_KEYS.items():
        if summary[key] is not None:  # associations: None without ground truth
            assert list(summary[key]) == want, key
    assert list(summary["world"]["piece"]) == PIECE_KEYS
    assert list(summary["versions"]) == VERSION_KEYS
    for c in summary["calibrations"]:
        assert list(c) == CALIBRATION_KEYS


def test_summary_keys_of_a_live_run_are_the_frozen_list(live):
    s = live.summary
    assert list(s) == LIVE_KEYS
    _check_nested(s)
    assert list(s["world"]) == MAP_WORLD_KEYS
    assert len(s["calibrations"]) >= 1  # the nested keys above were checked on a real entry


def test_every_key_of_the_recorded_summary_is_still_written(live):
    """data/small_run/summary.json was written by an older version: keys were added since,
    none renamed or dropped, and the nested ones it has are still there."""
    recorded = json.loads((ROOT / "data" / "small_run" / "summary.json").read_text())
    s = live.summary
    assert set(recorded) <= set(s)
    assert [k for k in LIVE_KEYS if k in recorded] == list(recorded)  # same order
    for key, value in recorded.items():
        if isinstance(value, dict) and key != "config":
            assert set(value) <= set(s[key]), key


def test_summary_keys_of_a_replay_are_the_frozen_list(replayed):
    s = replayed.summary
    assert list(s) == REPLAY_KEYS
    _check_nested(s)
    assert s["replay_of"] == str(LOG) and s["truncated_log"] is False


def test_summary_keys_without_ground_truth_add_the_note(untruthful):
    s = untruthful.summary
    assert list(s) == [*REPLAY_KEYS, "ground_truth_note"]
    _check_nested(s)
    assert s["ground_truth"] is False and untruthful.ground_truth is False
    assert s["ground_truth_note"] == untruthful.ground_truth_note
    for key in ("associations", "success_rate", "map_correct", "first_error_association",
                "clean_fraction", "travel_length_m", "node_ate_m", "map_node_ate_m"):  # fmt: skip
        assert s[key] is None, key
    assert untruthful.metrics is None and untruthful.travel_length_m is None


def test_summary_json_is_the_reports_summary(replayed):
    on_disk = json.loads((replayed.out / "summary.json").read_text())
    assert (replayed.out / "summary.json").read_text() == replayed.summary_json()
    assert on_disk == jsonable(replayed.to_summary())
    # The timing fields are the report's (what a comparison of two runs leaves out).
    assert on_disk["wall_time_s"] == replayed.wall_time_s > 0.0
    assert on_disk["step_time_ms"]["median"] == replayed.step_time_ms.median > 0.0


def test_typed_fields_hold_what_the_summary_says(live):
    s, r = live.summary, live.slam_report
    m = live.metrics
    assert m is not None and live.ground_truth and s["ground_truth"] is True
    assert s["gvg_nodes"] == live.gvg_nodes == len(live.gvg) == 8
    assert s["gvg_edges"] == live.gvg_edges == 13
    assert s["arrivals"] == live.arrivals == len(live.traversals) == len(live.truths) > 13
    assert s["mapped_nodes"] == r.mapped_nodes == 8
    assert s["map_correct"] is m.map_correct is True
    assert s["success_rate"] == m.success_rate == 1.0
    assert s["associations"]["correct"] == m.associations.correct == 13
    assert s["first_error_association"] is m.first_error is None
    assert s["travel_length_m"] == live.travel_length_m > s["odometric_travel_m"] * 0.9
    assert s["max_open_nodes"] == r.max_open_nodes == max(s["open_nodes_after_new"])
    assert s["hypotheses"]["max_alive"] == r.hypotheses.max_alive >= 1
    assert [c["step"] for c in s["calibrations"]] == [c.step for c in r.calibrations]
    assert s["odometry_model"]["E_b"] == r.odometry.systematic.E_b != 1.0  # calibrated
    assert s["systematic"] == [1.02, 1.05] and live.setup.systematic == (1.02, 1.05)
    assert s["robot"] == live.setup.robot.to_dict()
    assert s["world"]["piece"]["start_node"] == live.setup.piece.start_node
    assert s["config"] == live.config.model_dump(mode="json")
    assert s["status"] == live.status == "complete" and live.out is None


def test_the_report_is_frozen_and_its_summary_a_copy(live):
    with pytest.raises(dataclasses.FrozenInstanceError):
        live.status = "changed"  # type: ignore[misc]
    s = live.summary
    s["mapped_nodes"] = -1
    s["associations"]["correct"] = -1
    assert live.summary["mapped_nodes"] == 8 and live.summary["associations"]["correct"] == 13


def test_run_result_is_the_reports_old_name():
    from hsslam.pipeline import RunResult

    assert RunResult is RunReport


def test_step_times_of_no_arrivals_are_nan():
    empty = StepTimes.of(())
    assert math.isnan(empty.median) and math.isnan(empty.p95)
    times = StepTimes.of((0.001, 0.002, 0.003))
    assert times.median == pytest.approx(2.0) and times.p95 == pytest.approx(2.9)


def test_the_sweep_record_reads_the_report(live):
    from hsslam.config import SLAMConfig
    from hsslam.eval.sweep_spec import RunSpec
    from hsslam.eval.sweep_table import SweepError, record_from_report

    spec = RunSpec(str(MAP), 0.0, 0, None, "rnna", 0.2, (1.02, 1.05), 0, 0, 0,
                   SLAMConfig().model_dump_json())  # fmt: skip
    rec = record_from_report(spec, live)
    s = live.summary
    assert (rec.gvg_nodes, rec.gvg_edges, rec.mapped_nodes, rec.arrivals) == (
        s["gvg_nodes"], s["gvg_edges"], s["mapped_nodes"], s["arrivals"],
    )  # fmt: skip
    assert (rec.correct, rec.false_match, rec.missed_match, rec.ambiguous) == tuple(
        s["associations"].values()
    )
    assert rec.map_correct is True and rec.first_error == -1 and rec.status == "complete"
    assert rec.travel_length_m == s["travel_length_m"]
    assert rec.node_ate_m == s["node_ate_m"]
    assert rec.calibrations == len(s["calibrations"]) >= 1
    assert rec.est_E_b == s["odometry_model"]["E_b"]
    assert rec.open_nodes() == s["open_nodes_after_new"]
    assert json.loads(rec.versions) == s["versions"]
    assert rec.step_time_median_ms == s["step_time_ms"]["median"]
    h = s["hypotheses"]
    assert (rec.hypotheses_max_alive, rec.hypotheses_forks, rec.hypotheses_commits) == (
        h["max_alive"], h["forks"], h["commits"],
    )  # fmt: skip
    assert rec.hypotheses_bound == h["pruned"].get("bound", 0)
    assert rec.hypotheses_revivals == h["revivals"] and rec.hypotheses_max_alive >= 1
    assert (rec.injected, rec.injected_detected, rec.injected_undone) == (0, 0, 0)
    no_truth = dataclasses.replace(live, metrics=None, travel_length_m=None,
                                   ground_truth_note="none here")  # fmt: skip
    with pytest.raises(SweepError, match="no ground truth \\(none here\\)"):
        record_from_report(spec, no_truth)


def test_the_map_title_reads_the_report(live, untruthful):
    from hsslam.plot.run import _title

    assert _title(live, 2.0).startswith(
        "HS-SLAM: 8 of 8 nodes mapped, 100.0 % correct, map correct"
    )
    assert _title(untruthful, 2.0).startswith("HS-SLAM: 8 nodes mapped, no ground truth")
    assert _title(None, 2.0).startswith("HS-SLAM run\n")
