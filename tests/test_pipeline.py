"""The outputs of a run: TUM trajectories that evo reads and scores as hsslam does."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hsslam.eval.metrics import se2_alignment_rmse
from hsslam.pipeline import WorldSpec, run

from .helpers import ROOT

MAP = ROOT / "data" / "small_world" / "map.yaml"


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("run")
    result = run(WorldSpec(map=MAP), uncertainty=0.2, seed=0, out=out, progress=False)
    return result, out


def _tum(path: Path) -> np.ndarray:
    rows = np.loadtxt(path, ndmin=2)
    assert rows.shape[1] == 8
    return rows


def test_ground_truth_tum_has_the_estimates_stamps_in_simulated_seconds(small_run):
    result, out = small_run
    est, gt = _tum(out / "trajectory.tum"), _tum(out / "trajectory_gt.tum")
    arrivals = result.summary["arrivals"]
    assert len(est) == len(gt) == arrivals + 1  # the start, then every arrival
    assert np.array_equal(est[:, 0], gt[:, 0])
    assert est[0, 0] == 0.0 and np.all(np.diff(est[:, 0]) > 0)
    speed = result.summary["robot"]["speed_m_s"]
    assert speed == 1.0  # RobotParams' default
    assert est[-1, 0] == pytest.approx(result.summary["travel_length_m"] / speed, rel=1e-12)
    # The truth rows sit on the true GVG nodes, the start first.
    truth_nodes = [result.traversals[0].truth.from_node]
    truth_nodes += [t.truth.to_node for t in result.traversals]
    xy = np.array([result.gvg.node(n).xy for n in truth_nodes])
    assert np.allclose(gt[:, 1:3], xy, atol=1e-9) and np.all(gt[:, 3] == 0.0)
    # Unit quaternions about z with the true headings.
    heading = 2 * np.arctan2(gt[:, 6], gt[:, 7])
    want = [result.traversals[0].truth.start_pose[2]]
    want += [t.truth.end_pose[2] for t in result.traversals]
    assert np.allclose(np.angle(np.exp(1j * (heading - np.array(want)))), 0.0, atol=1e-9)


def test_tum_pair_gives_node_ate(small_run):
    result, out = small_run
    est, gt = _tum(out / "trajectory.tum"), _tum(out / "trajectory_gt.tum")
    got = se2_alignment_rmse(est[:, 1:3], gt[:, 1:3])
    assert got == pytest.approx(result.summary["node_ate_m"], rel=1e-9)
    assert result.summary["node_ate_m"] > 0.5  # a real error at u = 0.2, not a trivial zero


def _evo_ape() -> str:
    pytest.importorskip("evo")
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    exe = shutil.which("evo_ape", path=search)
    if exe is None:
        pytest.skip("evo is importable but its evo_ape command is not on PATH")
    return exe


def test_evo_ape_rmse_equals_node_ate(small_run, tmp_path):
    exe = _evo_ape()
    result, out = small_run
    zipped = tmp_path / "ape.zip"
    # evo writes its settings under $HOME on first use: keep that in the test's directory.
    env = {**os.environ, "HOME": str(tmp_path), "MPLBACKEND": "Agg"}
    cmd = [exe, "tum", "trajectory_gt.tum", "trajectory.tum", "--align"]
    proc = subprocess.run(
        [*cmd, "--save_results", str(zipped), "--no_warnings"],
        cwd=out,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    with zipfile.ZipFile(zipped) as z:
        stats = json.loads(z.read("stats.json"))
    node_ate = result.summary["node_ate_m"]
    assert stats["rmse"] == pytest.approx(node_ate, rel=1e-6)
    written = json.loads((out / "summary.json").read_text())["node_ate_m"]
    assert stats["rmse"] == pytest.approx(written, rel=1e-6)


def strip_truth(src: Path, dst: Path) -> int:
    """Copy the run log ``src`` to ``dst`` without its /hsslam/truth channel (as a real
    robot's recorder would write it), with the mcap library; returns the messages dropped."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    dropped = 0
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        writer = Writer(g)
        writer.start(profile=reader.get_header().profile, library="hsslam tests")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == "/hsslam/truth":
                dropped += 1
                continue
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id],
                    dict(channel.metadata),
                )  # fmt: skip
            writer.add_message(
                channel_ids[channel.id], message.log_time, message.data, message.publish_time,
                message.sequence,
            )  # fmt: skip
        writer.finish()
    return dropped


def test_a_log_without_truth_replays_with_exit_0(tmp_path, capsys):
    from hsslam.cli import main
    from hsslam.logs import read_run_log

    log = tmp_path / "no_truth.mcap"
    assert strip_truth(ROOT / "data" / "small_run" / "run.mcap", log) == 32
    read = read_run_log(log)
    assert len(read.traversals) == 32 and all(t.truth is None for t in read.traversals)
    out = tmp_path / "replay"
    code = main(["replay", str(log), "--map", str(MAP), "--out", str(out), "--no-progress"])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert "no ground truth (the log has no ground truth records" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ground_truth"] is False
    assert (
        summary["ground_truth_note"] == "the log has no ground truth records (topic /hsslam/truth)"
    )
    for key in ("associations", "success_rate", "map_correct", "node_ate_m", "travel_length_m"):
        assert summary[key] is None, key
    # The SLAM's own figures are the ones of the same log with truth (it never reads truth).
    recorded = json.loads((ROOT / "data" / "small_run" / "summary.json").read_text())
    assert summary["mapped_nodes"] == recorded["mapped_nodes"] == 8
    assert summary["arrivals"] == 32
    assert summary["odometric_travel_m"] == pytest.approx(recorded["odometric_travel_m"])
    for name in ("graph.g2o", "trajectory.tum", "map.png", "associations.csv", "config.yaml"):
        assert (out / name).stat().st_size > 0, name
    assert not (out / "trajectory_gt.tum").exists()
    est = _tum(out / "trajectory.tum")
    assert len(est) == 33
    assert est[-1, 0] == pytest.approx(summary["odometric_travel_m"] / 1.0, rel=1e-9)
    rows = (out / "associations.csv").read_text().splitlines()
    assert len(rows) == 33 and all(r.split(",")[4] == "" for r in rows[1:])


def test_a_log_with_some_truth_missing_is_not_evaluated():
    import dataclasses

    from hsslam.logs import read_run_log
    from hsslam.pipeline import _missing_truth

    traversals = read_run_log(ROOT / "data" / "small_run" / "run.mcap").traversals
    assert _missing_truth(traversals) is None
    part = [dataclasses.replace(t, truth=None) if t.step >= 5 else t for t in traversals]
    assert _missing_truth(part) == (
        "27 of 32 traversals have no ground truth record (the first at step 5)"
    )
