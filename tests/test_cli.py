"""The command line: outputs, and one-line errors with non-zero exits."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hsslam.cli import main

from .helpers import ROOT, shared_map, two_piece_grid


def _run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_world_and_gvg_commands(tmp_path, capsys):
    code, out, _ = _run(
        capsys, "world", "hse", "--size-m", 800, "--nodes", 30, "--out", tmp_path / "w"
    )
    assert code == 0 and (tmp_path / "w" / "map.yaml").is_file()
    code, out, _ = _run(capsys, "gvg", tmp_path / "w" / "map.yaml", "--out", tmp_path / "g")
    assert code == 0
    assert "degree 3:" in out and "degree 4:" in out
    gvg = json.loads((tmp_path / "g" / "gvg.json").read_text())
    meet = [n for n in gvg["nodes"] if n["type"] == "meet"]
    assert len(meet) == 28  # the 800 m / 30-node layout's meet nodes (see test_hse.py)
    assert (tmp_path / "g" / "gvg.png").stat().st_size > 10_000


def test_world_kinds_on_the_command_line(tmp_path, capsys):
    from hsslam.world import hse, load_map

    args = ("world", "hse", "--size-m", 800, "--nodes", 30, "--seed", 3)
    code, _, _ = _run(capsys, *args, "--blocks", "identical", "--layout", "sparse",
                      "--out", tmp_path / "w")  # fmt: skip
    assert code == 0
    grid = load_map(tmp_path / "w" / "map.yaml")
    want = hse(size_m=800.0, nodes=30, seed=3, blocks="identical", layout="sparse")
    assert grid == want and grid != hse(size_m=800.0, nodes=30, seed=3)
    code, _, _ = _run(capsys, "gvg", tmp_path / "w" / "map.yaml", "--out", tmp_path / "g")
    gvg = json.loads((tmp_path / "g" / "gvg.json").read_text())
    boundary = [n for n in gvg["nodes"] if n["type"] == "boundary"]
    assert code == 0 and len(boundary) > 0.3 * len(gvg["nodes"])  # the tree's dead ends


def test_run_records_the_world_kinds(tmp_path, capsys):
    args = ("run", "--size-m", 800, "--nodes", 30, "--uncertainty", 0, "--no-progress")
    code, out, _ = _run(capsys, *args, "--blocks", "identical", "--out", tmp_path / "r")
    assert code == 0, out
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["world"]["blocks"] == "identical"
    assert summary["world"]["layout"] == "grid"
    code, _, _ = _run(
        capsys, "replay", tmp_path / "r" / "run.mcap", "--out", tmp_path / "p", "--no-progress"
    )
    assert code == 0
    again = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert again["world"] == summary["world"] and again["gvg_nodes"] == summary["gvg_nodes"]


def test_gvg_command_on_a_real_map(tmp_path, capsys):
    code, out, _ = _run(capsys, "gvg", shared_map("warehouse032"), "--out", tmp_path)
    assert code == 0 and "degree 4: 44" in out


def test_run_and_replay_commands(tmp_path, capsys):
    args = ("run", "--size-m", 800, "--nodes", 30, "--uncertainty", 0.05, "--no-progress")
    code, out, _ = _run(capsys, *args, "--out", tmp_path / "r")
    assert code == 0 and "success 100.0 %" in out and "map correct" in out
    # run's default world is the paper's kind: copies of one block
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["world"]["blocks"] == "identical"
    code, out, _ = _run(
        capsys, "replay", tmp_path / "r" / "run.mcap", "--out", tmp_path / "p", "--no-progress"
    )
    assert code == 0 and "success 100.0 %" in out
    first = (tmp_path / "r" / "associations.csv").read_text()
    assert (tmp_path / "p" / "associations.csv").read_text() == first


def test_run_and_replay_with_the_robust_associator(tmp_path, capsys):
    args = ("run", "--size-m", 800, "--nodes", 20, "--seed", 1, "--uncertainty", 0.1)
    robust = ("--associator", "robust", "--robust-kernel", "gnc", "--no-progress")
    code, out, _ = _run(capsys, *args, *robust, "--out", tmp_path / "r")
    assert code == 0 and "success 100.0 %" in out and "map correct" in out
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["config"]["association"]["associator"] == "robust"
    assert summary["robust"]["kernel"] == "gnc" and summary["robust"]["kept"] == 15
    # The replay takes the log's config and the options on top: DCS misses long loops.
    code, out, _ = _run(
        capsys,
        "replay",
        tmp_path / "r" / "run.mcap",
        "--robust-kernel",
        "dcs",
        "--out",
        tmp_path / "p",
        "--no-progress",
    )
    assert code == 0
    replayed = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert replayed["robust"]["kernel"] == "dcs"
    assert replayed["associations"]["missed_match"] > 0


@pytest.mark.parametrize(
    ("args", "code", "needle"),
    [
        (("run", "--associator", "ml", "--out", "X"), 1, "field 'association.associator'"),
        (
            ("run", "--robust-kernel", "huber", "--out", "X"),
            1,
            "field 'association.robust_kernel'",
        ),
        (("sweep", "--associator", "mlda,x", "--out", "X"), 1, "option '--associator'"),
        (("sweep", "--robust-kernel", "gnc,gnc", "--out", "X"), 1, "option '--robust-kernel'"),
        (("run", "--uncertainty", "-1", "--out", "X"), 1, "option '--uncertainty'"),
        (("run", "--uncertainty", "nan", "--out", "X"), 1, "option '--uncertainty'"),
        (("run", "--systematic", "1.02", "--out", "X"), 1, "option '--systematic'"),
        (("run", "--systematic", "a,b", "--out", "X"), 1, "option '--systematic'"),
        (("run", "--strategy", "bfs", "--out", "X"), 1, "field 'exploration.strategy'"),
        (("run", "--map", "missing.yaml", "--out", "X"), 1, "missing.yaml: map yaml not found"),
        (("run", "--nodes", "2", "--out", "X"), 1, "option 'nodes'"),
        (("run", "--nodes", "many", "--out", "X"), 2, "Invalid value for '--nodes'"),
        (("run", "--bogus"), 2, "No such option: --bogus"),
        (("run", "--blocks", "same", "--out", "X"), 1, "option '--blocks': must be varied or"),
        (("run", "--layout", "tree", "--out", "X"), 1, "option '--layout': must be grid or"),
        (("world", "hse", "--blocks", "x", "--out", "X"), 1, "option '--blocks'"),
        (("world", "hse", "--layout", "x", "--out", "X"), 1, "option '--layout'"),
        (("sweep", "--layout", "x", "--out", "X"), 1, "option '--layout'"),
        (("sweep", "--blocks", "x", "--out", "X"), 1, "option '--blocks'"),
        (("replay", "missing.mcap", "--out", "X"), 1, "missing.mcap"),
        (("gvg", "missing.yaml", "--out", "X"), 1, "missing.yaml"),
    ],
)
def test_bad_input_gives_one_line_and_non_zero_exit(
    tmp_path, capsys, monkeypatch, args, code, needle
):
    monkeypatch.chdir(tmp_path)
    got, _out, err = _run(capsys, *args)
    assert got == code
    assert needle in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_config_file_and_garbage_log(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("gamma_o: 7\n")
    code, _, err = _run(capsys, "run", "--config", bad, "--out", tmp_path / "o")
    assert code == 1 and f"{bad}: field 'association.gamma_o'" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00not an mcap file at all" * 10)
    code, _, err = _run(capsys, "replay", junk, "--out", tmp_path / "o")
    assert code == 1 and "junk.mcap" in err and len(err.strip().splitlines()) == 1


def test_console_script_exit_status(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "hsslam", "run", "--uncertainty", "-2", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 1
    assert proc.stderr.startswith("hsslam: error: option '--uncertainty'")


@pytest.fixture(scope="module")
def two_map(tmp_path_factory):
    from hsslam.world import save_map

    return save_map(two_piece_grid(), tmp_path_factory.mktemp("two") / "map.yaml")


def test_run_maps_the_largest_piece_or_the_one_at_start(two_map, tmp_path, capsys):
    args = ("run", "--map", two_map, "--uncertainty", 0.05, "--no-progress")
    code, out, _ = _run(capsys, *args, "--out", tmp_path / "a")
    assert code == 0 and "map correct" in out
    assert "mapped GVG piece 1 of 2 by size (5 nodes" in out and "4 GVG nodes outside" in out
    piece = json.loads((tmp_path / "a" / "summary.json").read_text())["world"]["piece"]
    assert (piece["rank"], piece["nodes"], piece["left_out_nodes"]) == (0, 5, 4)
    code, out, _ = _run(capsys, *args, "--start", "80,30", "--out", tmp_path / "b")
    assert code == 0 and "map correct" in out and "mapped GVG piece 2 of 2" in out
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["gvg_nodes"] == 4 and s["map_correct"] is True
    assert (s["world"]["piece"]["rank"], s["world"]["start"]) == (1, [80.0, 30.0])


@pytest.mark.parametrize(
    ("start", "needle"),
    [
        ("180,20", "'start' (180, 20) m is 86.3 m from the nearest GVG node (4)"),
        ("-5,20", "'start' (-5, 20) m is outside the map"),
        ("80", "option '--start': expected X,Y"),
        ("a,b", "option '--start': expected X,Y"),
    ],
)
def test_a_start_off_the_gvg_is_one_line_and_exit_1(two_map, tmp_path, capsys, start, needle):
    code, _, err = _run(capsys, "run", "--map", two_map, "--start", start, "--out", tmp_path)
    assert code == 1
    assert err.startswith("hsslam: error: ") and needle in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_version_option(capsys):
    from hsslam import __version__

    code, out, err = _run(capsys, "--version")
    assert code == 0 and out == f"hsslam {__version__}\n" and err == ""
    proc = subprocess.run(
        [sys.executable, "-m", "hsslam", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stdout.strip() == f"hsslam {__version__}"


SMALL_RUN = ("replay", ROOT / "data" / "small_run" / "run.mcap", "--map", ROOT / "data" /
             "small_world" / "map.yaml")  # fmt: skip


@pytest.mark.parametrize(
    ("flags", "want", "unwanted"),
    [
        ((), [], ["hsslam: INFO", "hsslam: DEBUG"]),
        (("-v",), ["hsslam: INFO: replay of", "PC-method calibration from 3 round trips"],
         ["DEBUG"]),
        (("-vv",), ["hsslam: DEBUG: hsslam.pipeline: step 0: new at map node 1",
                    "hsslam: DEBUG: hsslam.calibrate.pc_method: pc_method: 3 round trips"], []),
        (("-q",), [], ["hsslam:"]),
    ],
)  # fmt: skip
def test_verbosity_options_log_through_logging(tmp_path, capsys, flags, want, unwanted):
    import logging

    code, out, err = _run(capsys, *flags, *SMALL_RUN, "--out", tmp_path)
    assert code == 0 and "8 nodes mapped of 8" in out
    for text in want:
        assert text in err
    for text in unwanted:
        assert text not in err
    if flags == ("-q",):
        assert err == ""
    # The command leaves the library's logger as it found it.
    log = logging.getLogger("hsslam")
    assert log.level == logging.NOTSET
    assert all(type(h) is logging.NullHandler for h in log.handlers)
