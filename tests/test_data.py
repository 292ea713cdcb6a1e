"""The shipped data: a small world and a run recorded in it (``data/README.md``).

The run log must replay, with today's SLAM, to the associations its recorded summary and
``associations.csv`` say; the map must load and have a connected GVG of the recorded size.
A failure of the replay test after a deliberate change of the SLAM means the data must be
re-recorded with the commands in ``data/README.md``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from hsslam.gvg import extract_gvg
from hsslam.logs import check_map_reference, read_run_log
from hsslam.pipeline import replay
from hsslam.world import load_map

from .helpers import ROOT

DATA = ROOT / "data"
MAP = DATA / "small_world" / "map.yaml"
RUN = DATA / "small_run"
#: data/README.md promises "a few hundred KB"; keep the whole folder under this.
SIZE_BUDGET_BYTES = 400_000


def _summary() -> dict:
    return json.loads((RUN / "summary.json").read_text())


def _associations(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("replay")
    return replay(RUN / "run.mcap", out=out, map_path=MAP, progress=False), out


def test_shipped_map_loads_and_its_gvg_is_connected():
    grid = load_map(MAP)
    assert grid.shape == (150, 150)
    assert grid.resolution == pytest.approx(2.0)
    gvg = extract_gvg(grid)
    assert gvg.is_connected()
    summary = _summary()
    assert len(gvg) == summary["gvg_nodes"] == 8
    assert len(gvg.edges) == summary["gvg_edges"] == 13


def test_shipped_log_is_complete_and_names_the_shipped_map():
    log = read_run_log(RUN / "run.mcap")
    assert not log.truncated
    assert log.header is not None and log.start is not None
    summary = _summary()
    assert len(log.traversals) == summary["arrivals"] == 32
    assert [t.step for t in log.traversals] == list(range(32))
    assert all(t.truth is not None for t in log.traversals)
    # A path relative to the log's own directory, which a replay resolves it against.
    assert log.header.world["path"] == "../small_world/map.yaml"
    check_map_reference(log.header.world, MAP)  # raises if the map is not the recorded one
    assert log.header.seed == summary["seed"] == 0
    assert log.header.extra["uncertainty"] == summary["uncertainty"] == 0.2


def test_replay_gives_the_recorded_associations(replayed):
    result, out = replayed
    summary = _summary()
    got = result.summary
    assert got["status"] == "complete"
    assert got["associations"] == summary["associations"]
    assert got["success_rate"] == summary["success_rate"] == 1.0
    assert got["map_correct"] is summary["map_correct"] is True
    assert got["mapped_nodes"] == summary["mapped_nodes"]
    assert got["arrivals"] == summary["arrivals"]
    assert _associations(out / "associations.csv") == _associations(RUN / "associations.csv")
    # The same factors give the same graph up to the optimiser's convergence (iSAM2 settings
    # change between versions): a wrong factor would move the nodes by tens of metres.
    assert got["node_ate_m"] == pytest.approx(summary["node_ate_m"], rel=0.1)


def test_readme_replay_example_resolves_the_map_against_the_log(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # anywhere: the map path is relative to the log
    result = replay(RUN / "run.mcap", out=Path("replay"), progress=False)
    assert result.summary["associations"] == _summary()["associations"]
    assert (tmp_path / "replay" / "summary.json").is_file()


def test_compressed_copy_keeps_every_record(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("compress_log", DATA / "compress_log.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    copy = tmp_path / "copy.mcap"
    assert module.compress_log(RUN / "run.mcap", copy) == 32
    a, b = read_run_log(RUN / "run.mcap"), read_run_log(copy)
    assert a.header.world == b.header.world and a.header.robot == b.header.robot
    for ta, tb in zip(a.traversals, b.traversals, strict=True):
        np.testing.assert_array_equal(ta.encoders, tb.encoders)
        np.testing.assert_array_equal(ta.arrival.scan.ranges, tb.arrival.scan.ranges)
        np.testing.assert_array_equal(ta.truth.end_pose, tb.truth.end_pose)


def test_data_folder_stays_small():
    total = sum(p.stat().st_size for p in DATA.rglob("*") if p.is_file())
    assert total < SIZE_BUDGET_BYTES
