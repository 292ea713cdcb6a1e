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
