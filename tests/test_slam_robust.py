"""The robust associator (hsslam.slam.robust) end to end on a small generated world."""

from __future__ import annotations

import dataclasses
import json

import pytest

from hsslam.config import SLAMConfig
from hsslam.errors import ConfigError
from hsslam.logs import read_run_log
from hsslam.pipeline import WorldSpec, replay, run, slam_for
from hsslam.robot import RobotParams

# 23 GVG nodes, 37 associations; MLDA maps it right at u = 0.1, seed 1.
SMALL = WorldSpec(size_m=800.0, nodes=20, seed=1)


def robust(kernel: str, **more) -> SLAMConfig:
    return SLAMConfig().with_overrides(associator="robust", robust_kernel=kernel, **more)


@pytest.fixture(scope="module")
def gnc_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust")
    return run(SMALL, uncertainty=0.1, seed=1, config=robust("gnc"), out=out, progress=False)


def test_gnc_maps_the_small_world(gnc_run):
    s = gnc_run.summary
    assert s["map_correct"]
    assert s["associations"] == {"correct": 37, "false_match": 0, "missed_match": 0, "ambiguous": 0}
    r = s["robust"]
    assert r["kernel"] == "gnc"
    assert r["kept"] == r["kept_at_arrival"] == 15  # 23 nodes, 37 edges: 15 loops closed
    assert r["flips"] == 0
    assert r["closures"] >= r["kept"]
    assert r["optimisations"] == 38  # one per association, one at the end
    assert s["hypotheses"]["max_alive"] == 1


def test_pcm_takes_a_false_closure_that_agrees_with_the_odometry():
    """With no scan test, PCM keeps a wrong candidate that is consistent with the odometry
    (within MLDA's gate) and with every kept closure: step 82 (true node 19, unmapped) is
    taken for the map node of true node 14."""
    result = run(SMALL, uncertainty=0.1, seed=1, config=robust("pcm"), out=None, progress=False)
    s = result.summary
    assert not s["map_correct"]
    assert s["associations"]["false_match"] >= 1
    assert result.metrics.first_error is not None


def test_dcs_from_the_previous_solution_misses_a_long_loop():
    """DCS re-optimises from the latest solution, where a long loop's true closure has a
    chi-square in the hundreds (step 69: 729 against a 2 m tie) and is scaled away: it
    becomes a new node, and the map breaks (what issue 16 asks to see)."""
    result = run(SMALL, uncertainty=0.1, seed=1, config=robust("dcs"), out=None, progress=False)
    s = result.summary
    assert not s["map_correct"]
    assert s["associations"]["false_match"] == 0
    assert s["associations"]["missed_match"] > 0


def test_arrivals_record_the_robust_layers(gnc_run):
    exploring = [a for a in gnc_run.slam.arrivals if a.through_unexplored]
    assert exploring and all("robust" in a.candidates and "kept" in a.candidates for a in exploring)
    assert all(a.candidates["robust"] <= 3 for a in exploring)
    matches = [a for a in exploring if a.outcome == "match"]
    assert all(a.candidates["kept"] >= 1 for a in matches)


def test_replay_gives_the_same_associations(gnc_run, tmp_path):
    again = replay(gnc_run.out / "run.mcap", out=tmp_path / "again", progress=False)
    assert [a.map_node for a in again.slam.arrivals] == [a.map_node for a in gnc_run.slam.arrivals]
    assert json.loads((tmp_path / "again" / "summary.json").read_text())["robust"]["kept"] == 15


def test_the_robust_associator_never_reads_ground_truth(gnc_run):
    log = read_run_log(gnc_run.out / "run.mcap")
    params = RobotParams.from_dict(dict(log.header.robot))
    slam = slam_for(params, robust("gnc"), gnc_run.grid.resolution)
    slam.start(log.start)
    for t in log.traversals:
        slam.process(dataclasses.replace(t, truth=None))
    assert [a.map_node for a in slam.arrivals] == [a.map_node for a in gnc_run.slam.arrivals]


def test_mlda_runs_have_no_robust_section(tmp_path):
    result = run(SMALL, uncertainty=0.1, seed=1, out=None, progress=False)
    assert "robust" not in result.summary
    assert result.summary["config"]["association"]["associator"] == "mlda"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("associator", "rvb"),
        ("robust_kernel", "cauchy"),
        ("robust_candidates", 0),
        ("robust_tie_sigma", 0.0),
    ],
)
def test_bad_robust_settings_name_the_field(field, value):
    with pytest.raises(ConfigError, match=f"association.{field}"):
        SLAMConfig().with_overrides(**{field: value})
