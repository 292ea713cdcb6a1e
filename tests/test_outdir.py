"""``--out``: checked before any work, refused in one line, written atomically (issue 13)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import hsslam.eval.sweep
import hsslam.pipeline
import hsslam.world
from hsslam.cli import main
from hsslam.errors import HSSLAMError, OutputError
from hsslam.outdir import check_out, staged

from .helpers import ROOT

SMALL_RUN = ("run", "--size-m", 800, "--nodes", 30, "--no-progress")
MAP = ROOT / "data" / "small_world" / "map.yaml"
LOG = ROOT / "data" / "small_run" / "run.mcap"

COMMANDS = {
    "run": SMALL_RUN,
    "replay": ("replay", LOG, "--no-progress"),
    "gvg": ("gvg", MAP),
    "world": ("world", "hse", "--size-m", 800, "--nodes", 30),
    "sweep": ("sweep", "--size-m", 800, "--nodes", 30, "--seeds", 1, "--no-progress"),
}


def _cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _snapshot(root: Path) -> dict[str, object]:
    """Every entry under ``root`` (not following links): file bytes, link targets, modes."""
    out: dict[str, object] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            key = str(p.relative_to(root))
            if p.is_symlink():
                out[key] = ("link", os.readlink(p))
            elif p.is_file():
                out[key] = ("file", p.read_bytes(), p.stat().st_mode)
            else:
                out[key] = ("dir", p.stat().st_mode)
    return out


@pytest.fixture
def no_work(monkeypatch):
    """Make every command's first piece of work fail loudly: an --out refused before it
    never gets there."""

    def started(*args, **kwargs):
        raise AssertionError("the work started before --out was checked")

    monkeypatch.setattr(hsslam.pipeline, "world_piece", started)
    monkeypatch.setattr(hsslam.pipeline, "read_run_log", started)
    monkeypatch.setattr(hsslam.world, "load_map", started)
    monkeypatch.setattr(hsslam.world, "hse", started)
    monkeypatch.setattr(hsslam.eval.sweep, "run_sweep", started)


def _make_file(base: Path) -> Path:
    (base / "f").write_text("mine\n")
    return base / "f"


def _make_read_only(base: Path) -> Path:
    (base / "ro").mkdir()
    (base / "ro").chmod(0o555)
    return base / "ro"


def _make_read_only_parent(base: Path) -> Path:
    (base / "rop").mkdir()
    (base / "rop").chmod(0o555)
    return base / "rop" / "out"


def _make_foreign(base: Path) -> Path:
    (base / "mine").mkdir()
    (base / "mine" / "notes.txt").write_text("mine\n")
    return base / "mine"


def _make_subdir(base: Path) -> Path:
    (base / "sub" / "inner").mkdir(parents=True)
    return base / "sub"


def _make_symlink_inside(base: Path) -> Path:
    (base / "sl").mkdir()
    (base / "victim").write_text("do not overwrite\n")
    (base / "sl" / "summary.json").symlink_to(base / "victim")
    return base / "sl"


def _make_symlink_out(base: Path) -> Path:
    (base / "real").mkdir()
    (base / "link").symlink_to(base / "real")
    return base / "link"


def _make_half_run(base: Path) -> Path:
    """An old failed run: a log and no summary."""
    (base / "half").mkdir()
    (base / "half" / "run.mcap").write_bytes(b"\x89MCAP0\r\n")
    return base / "half"


CASES = {
    "file": (_make_file, "exists and is not a directory"),
    "read-only": (_make_read_only, "is a directory that is not writable"),
    "read-only parent": (_make_read_only_parent, "its parent '{base}/rop' is not writable"),
    "foreign files": (_make_foreign, "holds 'notes.txt', which 'hsslam {kind}' does not write"),
    "subdirectory": (_make_subdir, "holds 'inner', which is not a regular file"),
    "symlink inside": (_make_symlink_inside, "holds a symbolic link 'summary.json'"),
    "symlink out": (_make_symlink_out, "is a symbolic link; give the directory itself"),
    "half run": (_make_half_run, None),
}

KIND = {"run": "run", "replay": "run", "gvg": "gvg", "world": "world", "sweep": "sweep"}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_bad_out_is_refused_before_the_work(tmp_path, capsys, no_work, command, case):
    make, why = CASES[case]
    out = make(tmp_path)
    kind = KIND[command]
    if why is None:  # a run.mcap alone: a run's name, but no finished result of any kind
        why = (
            "holds no summary.json: not a finished 'hsslam run' result"
            if kind == "run"
            else f"holds 'run.mcap', which 'hsslam {kind}' does not write"
        )
    before = _snapshot(tmp_path)
    code, stdout, err = _cli(capsys, *COMMANDS[command], "--out", out)
    assert code == 1 and stdout == ""
    want = f"hsslam: error: {out}: --out: {why.format(base=tmp_path, kind=kind)}"
    assert err.startswith(want), err
    assert err.count("\n") == 1 and len(err) <= 300 and "Traceback" not in err
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("out", [".", "/", "a/.."])
def test_an_out_without_a_name_is_refused(tmp_path, capsys, no_work, monkeypatch, out):
    monkeypatch.chdir(tmp_path)
    code, _, err = _cli(capsys, "gvg", MAP, "--out", out)
    assert code == 1
    assert (
        err == f"hsslam: error: {out}: --out: give the directory by its name (it is "
        "replaced as a whole)\n"
    )


def test_a_run_result_is_no_sweep_or_gvg_result(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "summary.json").write_text("{}")
    check_out(tmp_path / "r", "run")
    for kind in ("sweep", "gvg", "world"):
        with pytest.raises(OutputError, match=r"holds 'summary\.json', which 'hsslam"):
            check_out(tmp_path / "r", kind)


def test_replay_refuses_the_directory_of_its_log(tmp_path, capsys, no_work):
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    for name in ("run.mcap", "summary.json"):
        (run_dir / name).write_bytes((ROOT / "data" / "small_run" / name).read_bytes())
    before = _snapshot(tmp_path)
    code, _, err = _cli(capsys, "replay", run_dir / "run.mcap", "--out", run_dir)
    assert code == 1
    assert err == (
        f"hsslam: error: {run_dir}: --out: is the directory of the run log being replayed; "
        "choose another\n"
    )
    assert _snapshot(tmp_path) == before


def test_an_earlier_result_is_replaced_as_a_whole(tmp_path, capsys):
    out = tmp_path / "w"
    code, _, _ = _cli(capsys, *COMMANDS["world"], "--seed", 1, "--out", out)
    assert code == 0
    first = _snapshot(out)
    code, _, _ = _cli(capsys, *COMMANDS["world"], "--seed", 2, "--out", out)
    assert code == 0
    second = _snapshot(out)
    assert set(second) == {"map.yaml", "map.pgm"} and second != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w"]  # no temporary left
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_an_empty_directory_and_a_new_path_are_taken(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for out in (tmp_path / "empty", tmp_path / "a" / "b" / "new"):
        code, _, err = _cli(capsys, "gvg", MAP, "--out", out)
        assert code == 0, err
        assert sorted(p.name for p in out.iterdir()) == ["gvg.json", "gvg.png"]


def test_a_failed_run_leaves_the_earlier_result_and_keeps_its_log(tmp_path, capsys, monkeypatch):
    out = tmp_path / "r"
    code, _, _ = _cli(capsys, *SMALL_RUN, "--out", out)
    assert code == 0
    before = _snapshot(tmp_path)

    from hsslam.robot import Simulator

    real = Simulator.traverse
    calls = []

    def breaks_down(self, slot):
        calls.append(slot)
        if len(calls) > 20:
            raise HSSLAMError("the robot broke down")
        return real(self, slot)

    monkeypatch.setattr(Simulator, "traverse", breaks_down)
    code, _, err = _cli(capsys, *SMALL_RUN, "--seed", 1, "--out", out)
    assert (code, err) == (1, "hsslam: error: the robot broke down\n")
    after = _snapshot(tmp_path)
    assert {k: v for k, v in after.items() if not k.startswith("r.failed")} == before
    assert sorted(p.name for p in (tmp_path / "r.failed").iterdir()) == ["run.mcap"]
    monkeypatch.setattr(Simulator, "traverse", real)
    code, _, err = _cli(capsys, "replay", tmp_path / "r.failed" / "run.mcap",
                             "--out", tmp_path / "p", "--no-progress")  # fmt: skip
    assert code == 0, err
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert summary["arrivals"] == 20 and summary["seed"] == 1


def test_a_failure_before_anything_is_written_leaves_nothing(tmp_path):
    with pytest.raises(HSSLAMError, match="nothing yet"), staged(tmp_path / "o", "run"):
        raise HSSLAMError("nothing yet")
    assert list(tmp_path.iterdir()) == []


def test_a_killed_run_leaves_a_log_that_replays(tmp_path):
    """SIGKILL half-way: the log in the temporary directory replays to its last record."""
    out = tmp_path / "big"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = ["run", "--size-m", "2000", "--nodes", "100", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "hsslam", *args], env=env)
    try:
        deadline = time.monotonic() + 120
        log = None
        while time.monotonic() < deadline and proc.poll() is None:
            logs = list(tmp_path.glob(".big.tmp-*/run.mcap"))
            if logs and logs[0].stat().st_size > 200_000:
                log = logs[0]
                break
            time.sleep(0.05)
        assert log is not None, "the run ended or never wrote its log"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert not out.exists()  # never a half result in --out
    replay = ["replay", str(log), "--no-progress", "--out", str(tmp_path / "p")]
    replayed = subprocess.run(
        [sys.executable, "-m", "hsslam", *replay],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert replayed.returncode == 0, replayed.stderr
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    from hsslam.logs import read_run_log

    complete = read_run_log(log).traversals  # every record before the cut
    assert len(complete) > 10 and summary["arrivals"] == len(complete)
    assert summary["truncated_log"] is True or summary["status"] == "complete"
