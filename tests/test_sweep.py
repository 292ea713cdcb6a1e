"""Monte Carlo sweeps: seeds keyed by the grid, identical tables on every executor, a sweep
killed with SIGKILL and restarted, crash-safe table I/O, bad input, the sweep figures."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from hsslam.config import SLAMConfig
from hsslam.errors import ConfigError
from hsslam.eval import SweepError, SweepRecord, SweepSpec, read_table, run_one, run_sweep
from hsslam.eval.sweep_spec import (
    parse_associators,
    parse_float_list,
    parse_strategies,
    parse_systematics,
    run_key,
)
from hsslam.eval.sweep_stats import aggregate
from hsslam.eval.sweep_table import (
    COLUMNS,
    TIMING_COLUMNS,
    TableAppender,
    comparable,
    format_row,
)
from hsslam.plot import plot_sweep
from hsslam.world import hse_layout

from .helpers import ROOT, two_piece_grid

# A tiny world (23 GVG nodes, about a second a run) and a grid of 8 runs. RNNA and its
# compact variant: DFS on these worlds can take minutes once an association goes wrong.
WORLD = {"size_m": 700.0, "nodes": 20}
SPEC = SweepSpec(strategies=("rnna", "rnna_compact"), uncertainties=(0.02, 0.1), seeds=2, **WORLD)
CLI_GRID = [
    "--uncertainty",
    "0.02,0.1",
    "--strategy",
    "rnna,rnna_compact",
    "--seeds",
    "2",
    "--size-m",
    "700",
    "--nodes",
    "20",
]


def _table_bytes_without_timing(path: Path) -> bytes:
    """The table's bytes with the timing columns (the last three) cut off every line."""
    keep = len(COLUMNS) - len(TIMING_COLUMNS)
    assert COLUMNS[keep:] == TIMING_COLUMNS
    lines = path.read_text().splitlines()
    return "\n".join(line.rsplit(",", len(TIMING_COLUMNS))[0] for line in lines).encode()


@pytest.fixture(scope="module")
def serial_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    result = run_sweep(SPEC, out, progress=False)
    return result, out


# --- the grid and its seeds ---------------------------------------------------------------


def test_grid_is_the_product_in_canonical_order():
    runs = SPEC.runs()
    assert len(runs) == 2 * 2 * 2
    assert len({r.key for r in runs}) == 8
    assert [r.strategy for r in runs[:4]] == ["rnna"] * 4
    assert [(r.uncertainty, r.seed_index) for r in runs[:4]] == [
        (0.02, 0),
        (0.02, 1),
        (0.1, 0),
        (0.1, 1),
    ]


def test_seeds_depend_on_the_seed_index_only():
    spec = SweepSpec(
        strategies=("rnna", "dfs"), uncertainties=(0.0, 0.3), seeds=3, root_seed=7, **WORLD
    )
    by_index: dict[int, set[tuple[int, int]]] = {}
    for r in spec.runs():
        by_index.setdefault(r.seed_index, set()).add((r.world_seed, r.sim_seed))
    # Every strategy and uncertainty of a seed index shares the world and the simulator seed.
    assert all(len(s) == 1 for s in by_index.values())
    assert len({next(iter(s)) for s in by_index.values()}) == 3
    # The documented derivation, and independence of the number of seeds.
    child = np.random.SeedSequence(7).spawn(3)[2]
    world_ss, sim_ss = child.spawn(2)
    want = (int(world_ss.generate_state(1)[0]), int(sim_ss.generate_state(1)[0]))
    assert by_index[2] == {want}
    assert replace(spec, seeds=10).seeds_of(2) == want
    # A fixed world seed changes the world only.
    fixed = replace(spec, world_seed=5)
    assert fixed.seeds_of(2) == (5, want[1])


def test_run_spec_is_picklable_and_rebuilds_its_config():
    import pickle

    spec = replace(SPEC, overrides=({"gamma_o": 0.01},))
    run = spec.runs()[0]
    again = pickle.loads(pickle.dumps(run))
    assert again == run
    cfg = again.config()
    assert cfg.exploration.strategy.value == "rnna"
    assert cfg.association.gamma_o == 0.01
    assert '"gamma_o":0.01' in run.key


# --- parsers --------------------------------------------------------------------------------


@given(st.lists(st.floats(0.0, 10.0, allow_nan=False), min_size=1, max_size=8, unique=True))
def test_float_list_round_trip(values):
    assert parse_float_list(",".join(repr(v) for v in values), "--uncertainty") == tuple(values)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("0,,x", "'' in '0,,x' is not a number"),
        ("0,x", "'x' in '0,x' is not a number"),
        ("0,-0.1", "'-0.1' in '0,-0.1' must be a finite number >= 0"),
        ("0.1,nan", "'nan'"),
        ("0.1,0.1", "appears twice"),
    ],
)
def test_bad_uncertainty_lists(text, fragment):
    with pytest.raises(ConfigError, match="--uncertainty") as info:
        parse_float_list(text, "--uncertainty")
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_bad_strategy_and_systematic():
    assert parse_strategies("rnna, dfs") == ("rnna", "dfs")
    with pytest.raises(ConfigError, match="unknown strategy 'bfs'"):
        parse_strategies("rnna,bfs")
    assert parse_systematics("1,1;1.01,0.99") == ((1.0, 1.0), (1.01, 0.99))
    with pytest.raises(ConfigError, match="--systematic"):
        parse_systematics("1,0")
    with pytest.raises(ConfigError, match="'strategy'"):
        SweepSpec(overrides=({"strategy": "dfs"},))
    with pytest.raises(ConfigError, match="gamma_o"):
        SweepSpec(overrides=({"gamma_o": 2.0},))


# --- the table ------------------------------------------------------------------------------

_text = st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=20)  # no newlines
_float = st.floats(allow_nan=True, allow_infinity=True)


def _keyed(r: SweepRecord) -> SweepRecord:
    """``r`` with the key of its own grid columns (what read_table requires)."""
    return replace(
        r, key=run_key(r.strategy, r.overrides, r.uncertainty, (r.E_d, r.E_b), r.seed_index)
    )


@st.composite
def _records(draw):
    return _keyed(
        SweepRecord(
            key="",
            strategy=draw(_text),
            overrides=draw(_text),
            uncertainty=draw(_float),
            E_d=draw(_float),
            E_b=draw(_float),
            seed_index=draw(st.integers(0, 10**6)),
            world_seed=draw(st.integers(0, 2**32 - 1)),
            sim_seed=draw(st.integers(0, 2**32 - 1)),
            blocks=draw(st.sampled_from(["varied", "identical"])),
            layout=draw(st.sampled_from(["grid", "sparse"])),
            status=draw(_text),
            success_rate=draw(_float),
            map_correct=draw(st.booleans()),
            max_open_nodes=draw(st.integers(0, 10**4)),
            open_nodes_after_new=json.dumps(draw(st.lists(st.integers(0, 500), max_size=30))),
            wall_time_s=draw(_float),
        )
    )


def _same(a: SweepRecord, b: SweepRecord) -> bool:
    for name in COLUMNS:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x):
            if not math.isnan(y):
                return False
        elif x != y:
            return False
    return True


@settings(max_examples=60, deadline=None)
@given(st.lists(_records(), max_size=5))
def test_table_round_trip(tmp_path_factory, records):
    path = tmp_path_factory.mktemp("table") / "t.csv"
    with TableAppender(path) as table:
        for r in records:
            table.append(r)
    back = read_table(path)
    assert len(back) == len(records)
    assert all(_same(a, b) for a, b in zip(records, back, strict=True))
    # One record, one physical line (what makes a torn last line detectable).
    assert path.read_text().count("\n") == len(records) + 1


def test_partial_last_line_is_ignored_then_cut(tmp_path):
    path = tmp_path / "t.csv"
    a = _keyed(SweepRecord("", "rnna", "{}", 0.1, 1.0, 1.0, 0, 1, 2, success_rate=1.0))
    b = _keyed(replace(a, seed_index=1))
    with TableAppender(path) as table:
        table.append(a)
    with open(path, "a") as f:  # a sweep killed in the middle of writing b's line
        f.write(format_row(b)[:25])
    assert [r.key for r in read_table(path)] == [a.key]
    with TableAppender(path) as table:
        table.append(b)
    assert [r.key for r in read_table(path)] == [a.key, b.key]
    assert path.read_text().count("\n") == 3


def test_header_cut_while_written_is_rewritten(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(",".join(COLUMNS)[:30])
    assert read_table(path) == []
    with TableAppender(path) as table:
        table.append(_keyed(SweepRecord("", "rnna", "{}", 0.1, 1.0, 1.0, 0, 1, 2)))
    assert [r.key for r in read_table(path)] == ["rnna|{}|u=0.1|sys=1.0,1.0|seed=0"]


def test_malformed_complete_row_names_the_line(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(",".join(COLUMNS) + "\nonly,three,fields\n")
    with pytest.raises(SweepError, match=r"t\.csv: line 2 has 3 fields"):
        read_table(path)


# --- running ---------------------------------------------------------------------------------


def test_serial_sweep_records(serial_sweep):
    result, out = serial_sweep
    assert (result.ran, result.reused) == (8, 0)
    assert [r.key for r in result.records] == [r.key for r in SPEC.runs()]
    for r in result.records:
        assert r.status == "complete"
        assert r.gvg_nodes == 23 and r.mapped_nodes == 23
        assert r.success_rate == 1.0 and r.map_correct
        assert len(r.open_nodes()) == r.mapped_nodes - 1  # after each new node but the start
        assert r.max_open_nodes == max(r.open_nodes())
        assert json.loads(r.versions)["hsslam"]
    # The same seed index maps the same world whatever the strategy or u.
    assert len({(r.world_seed, r.gvg_edges) for r in result.records}) == 2
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["world"]["nodes"] == 20 and meta["root_seed"] == 0
    assert SLAMConfig.from_yaml(out / "config.yaml") == SPEC.config
    assert read_table(result.table) == list(result.records)


def test_run_one_matches_the_sweep(serial_sweep):
    result, _ = serial_sweep
    again = run_one(SPEC.runs()[5])
    assert comparable([again]) == comparable([result.records[5]])


def test_executors_give_identical_tables(serial_sweep, tmp_path):
    import distributed

    _, serial_out = serial_sweep
    want = _table_bytes_without_timing(serial_out / "sweep.csv")
    run_sweep(SPEC, tmp_path / "processes", executor="processes", workers=2, progress=False)
    assert _table_bytes_without_timing(tmp_path / "processes" / "sweep.csv") == want
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        result = run_sweep(
            SPEC, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False
        )
    assert result.ran == 8
    assert _table_bytes_without_timing(tmp_path / "dask" / "sweep.csv") == want
    # The timing columns are the only difference.
    assert (tmp_path / "dask" / "sweep.csv").read_bytes() != (serial_out / "sweep.csv").read_bytes()


def test_restart_skips_finished_runs_and_extends_the_grid(serial_sweep, tmp_path):
    _, serial_out = serial_sweep
    out = tmp_path / "resume"
    out.mkdir()
    table = (serial_out / "sweep.csv").read_text().splitlines(keepends=True)
    (out / "sweep.csv").write_text("".join(table[:4]))  # header + 3 finished runs
    result = run_sweep(SPEC, out, progress=False)
    assert (result.ran, result.reused) == (5, 3)
    assert _table_bytes_without_timing(out / "sweep.csv") == _table_bytes_without_timing(
        serial_out / "sweep.csv"
    )
    # The 3 reused rows are byte for byte the old ones (they were not run again).
    assert set(table[1:4]) <= set((out / "sweep.csv").read_text().splitlines(keepends=True))
    smaller = run_sweep(replace(SPEC, seeds=1), out, progress=False)
    assert (smaller.ran, smaller.reused, len(smaller.records)) == (0, 4, 4)
    assert len(read_table(out / "sweep.csv")) == 8  # rows outside the grid are kept


def test_sweep_killed_with_sigkill_and_restarted(serial_sweep, tmp_path):
    _, serial_out = serial_sweep
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "hsslam", "sweep", *CLI_GRID, "--workers", "2"]
    command += ["--no-progress", "--no-figures", "--out", str(out)]
    proc = subprocess.Popen(
        command, cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    table = out / "sweep.csv"
    rows = 0
    while proc.poll() is None and rows < 3:
        time.sleep(0.05)
        rows = table.read_text().count("\n") - 1 if table.exists() else 0
    # The whole process group, workers included, as a power cut would.
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    partial = read_table(table)
    assert 3 <= len(partial) < 8
    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    assert again.returncode == 0, again.stderr
    assert f"({8 - len(partial)} run now, {len(partial)} already in the table)" in again.stdout
    assert _table_bytes_without_timing(table) == _table_bytes_without_timing(
        serial_out / "sweep.csv"
    )
    keys = [r.key for r in read_table(table)]
    assert len(keys) == len(set(keys)) == 8


# --- bad input ---------------------------------------------------------------------------------


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    address = f"tcp://127.0.0.1:{_closed_port()}"
    with pytest.raises(SweepError, match="no Dask scheduler answered at") as info:
        run_sweep(
            replace(SPEC, seeds=1),
            tmp_path,
            scheduler=address,
            connect_timeout_s=1.0,
            progress=False,
        )
    assert address in str(info.value) and "within 1 s" in str(info.value)


def test_cli_bad_input_is_one_line(tmp_path):
    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "hsslam", "sweep", *args, "--out", str(tmp_path / "o")],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
        )

    cases = {
        ("--uncertainty", "0,,x"): "option '--uncertainty': '' in '0,,x' is not a number",
        ("--uncertainty", "0,-0.05"): "'-0.05' in '0,-0.05' must be a finite number >= 0",
        ("--strategy", "rnna,bfs"): "unknown strategy 'bfs'",
        ("--scheduler", "localhost:8786"): "expected an address like tcp://HOST:PORT",
        ("--seeds", "0"): "seeds must be >= 1",
    }
    for args, message in cases.items():
        done = cli(*args)
        assert done.returncode == 1, (args, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert lines == [f"hsslam: error: {lines[0].removeprefix('hsslam: error: ')}"]
        assert message in lines[0], (args, lines)
    closed = cli(*CLI_GRID, "--scheduler", f"tcp://127.0.0.1:{_closed_port()}", "--timeout", "1")
    assert closed.returncode == 1
    assert "no Dask scheduler answered" in closed.stderr.strip().splitlines()[-1]


def test_local_dask_cluster_uses_tls_and_refuses_other_clients(monkeypatch):
    """The LocalCluster of --executor dask is TLS with temporary credentials: our client
    runs work, a client with other credentials (another local user) is refused."""
    import distributed

    from hsslam.eval import sweep_exec

    made = []

    class Recording(distributed.LocalCluster):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(distributed, "LocalCluster", Recording)
    stream = sweep_exec.execute(abs, [-1, -2], executor="dask", workers=1)
    try:
        first = next(stream)
        (cluster,) = made
        assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
        assert cluster.security.require_encryption
        stranger = distributed.security.Security.temporary()
        with pytest.raises((OSError, TimeoutError)):
            distributed.Client(cluster.scheduler_address, security=stranger, timeout=5)
        assert sorted([first, *stream]) == [1, 2]
    finally:
        stream.close()


def test_missing_dask_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(SweepError, match=r"pip install 'hsslam\[distributed\]'"):
        run_sweep(replace(SPEC, seeds=1), tmp_path, executor="dask", progress=False)


def test_directory_of_another_sweep_is_refused(serial_sweep):
    _, out = serial_sweep
    other = replace(SPEC, config=SLAMConfig(gamma_o=0.01))
    with pytest.raises(SweepError, match="another config"):
        run_sweep(other, out, progress=False)
    with pytest.raises(SweepError, match="another world"):
        run_sweep(replace(SPEC, nodes=21), out, progress=False)


def test_world_kinds_are_part_of_the_sweep_world(serial_sweep, tmp_path):
    result, out = serial_sweep
    assert {(r.blocks, r.layout) for r in result.records} == {("varied", "grid")}
    with pytest.raises(SweepError, match="another world"):
        run_sweep(replace(SPEC, blocks="identical"), out, progress=False)
    # a directory written before the kinds existed continues as varied / grid
    old = tmp_path / "old"
    shutil.copytree(out, old)
    meta = json.loads((old / "sweep.json").read_text())
    del meta["world"]["blocks"], meta["world"]["layout"]
    (old / "sweep.json").write_text(json.dumps(meta))
    again = run_sweep(SPEC, old, progress=False)
    assert (again.ran, again.reused) == (0, len(result.records))


def test_faults_are_part_of_a_sweeps_identity(serial_sweep, tmp_path):
    """A directory holds one set of perception faults (sweep.json's ``faults``); one written
    before faults and the config's injection section existed continues as fault free."""
    from hsslam.robot.faults import PerceptionFaults

    result, out = serial_sweep
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["faults"] == PerceptionFaults().to_dict()
    with pytest.raises(SweepError, match="another set of perception faults"):
        run_sweep(replace(SPEC, faults=PerceptionFaults(clutter=0.1)), out, progress=False)
    old = tmp_path / "old"
    shutil.copytree(out, old)
    del meta["faults"], meta["config"]["injection"]
    (old / "sweep.json").write_text(json.dumps(meta))
    again = run_sweep(SPEC, old, progress=False)
    assert (again.ran, again.reused) == (0, len(result.records))


def test_a_sweep_with_faults_runs_them(tmp_path):
    from hsslam.robot.faults import PerceptionFaults

    faults = PerceptionFaults(stop_jitter=1.0, clutter=0.05)
    spec = replace(SPEC, strategies=("rnna",), uncertainties=(0.02,), seeds=1, faults=faults)
    assert spec.runs()[0].faults == faults
    result = run_sweep(spec, tmp_path / "faulty", progress=False)
    assert len(result.records) == 1 and not result.records[0].status.startswith("error")
    assert (
        json.loads((tmp_path / "faulty" / "sweep.json").read_text())["faults"] == faults.to_dict()
    )


def test_sweep_of_identical_sparse_worlds(tmp_path):
    spec = replace(
        SPEC, strategies=("rnna",), uncertainties=(0.0,), seeds=1, blocks="identical",
        layout="sparse",
    )  # fmt: skip
    assert [(r.blocks, r.layout) for r in spec.runs()] == [("identical", "sparse")]
    result = run_sweep(spec, tmp_path, progress=False)
    (record,) = result.records
    assert (record.blocks, record.layout, record.status) == ("identical", "sparse", "complete")
    plan = hse_layout(
        size_m=700.0, nodes=20, seed=record.world_seed, blocks="identical", layout="sparse"
    )
    assert record.gvg_nodes == plan.expected_meet_nodes + plan.expected_boundary_nodes
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert (rows[0]["blocks"], rows[0]["layout"]) == ("identical", "sparse")
    meta = json.loads((tmp_path / "sweep.json").read_text())
    assert (meta["world"]["blocks"], meta["world"]["layout"]) == ("identical", "sparse")


@pytest.mark.parametrize(("field", "value"), [("blocks", "same"), ("layout", "tree")])
def test_bad_world_kind_in_a_sweep(field, value):
    with pytest.raises(ConfigError, match=rf"option '--{field}': must be"):
        SweepSpec(**{field: value})


def test_refused_world_is_a_record_not_a_crash(tmp_path):
    spec = replace(SPEC, map=tmp_path / "missing.yaml", seeds=1, strategies=("rnna",))
    record = run_one(spec.runs()[0])
    assert record.status.startswith("error: ") and "missing.yaml" in record.status
    assert math.isnan(record.success_rate) and record.mapped_nodes == 0


def test_a_sweep_on_a_map_of_two_pieces_maps_the_largest(tmp_path):
    from hsslam.world import save_map

    path = save_map(two_piece_grid(), tmp_path / "two" / "map.yaml")
    spec = replace(SPEC, map=path, seeds=1, strategies=("rnna",), uncertainties=(0.05,))
    record = run_one(spec.runs()[0])
    assert record.status == "complete"
    assert (record.gvg_nodes, record.mapped_nodes, record.map_correct) == (5, 5, True)


# --- statistics and figures --------------------------------------------------------------------


def test_aggregate_over_seeds(serial_sweep):
    result, _ = serial_sweep
    groups = aggregate(result.records)
    assert [(g.strategy, g.uncertainty, g.runs) for g in groups] == [
        ("rnna", 0.02, 2),
        ("rnna", 0.1, 2),
        ("rnna_compact", 0.02, 2),
        ("rnna_compact", 0.1, 2),
    ]
    g = groups[0]
    rows = [r for r in result.records if r.strategy == "rnna" and r.uncertainty == 0.02]
    assert g.success_mean == pytest.approx(np.mean([r.success_rate for r in rows]), abs=1e-12)
    assert g.max_open_max == max(r.max_open_nodes for r in rows)
    assert g.travel_mean_km == pytest.approx(
        np.mean([r.travel_length_m for r in rows]) / 1000, rel=1e-12
    )
    assert g.wall_time_median_s == pytest.approx(np.median([r.wall_time_s for r in rows]))
    assert g.hypotheses_max_alive == max(r.hypotheses_max_alive for r in rows) >= 1
    assert g.runs_revived == sum(r.hypotheses_revivals > 0 for r in rows)


def test_sweep_figures(serial_sweep, tmp_path):
    _, out = serial_sweep
    paths = plot_sweep(out / "sweep.csv", tmp_path)
    names = sorted(p.name for p in paths)
    assert names == sorted(
        f"{n}.{s}" for n in ("success", "open_nodes", "travel") for s in ("png", "svg")
    )
    for p in paths:
        if p.suffix == ".png":
            with Image.open(p) as img:
                assert img.width > 500 and img.height > 300
        else:
            assert "<svg" in p.read_text()[:500]


def test_the_travel_figure_says_so_when_no_run_closed_the_map(serial_sweep, tmp_path):
    """Every run stopped (a sweep of faults the SLAM does not cope with): the box plot has
    nothing to show, and says so instead of warning about an empty legend."""
    import dataclasses
    import warnings

    from hsslam.plot.sweep import plot_travel

    result, _ = serial_sweep
    stopped = [dataclasses.replace(r, status="diverged: scripted") for r in result.records]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = plot_travel(stopped, tmp_path / "travel")
    assert {p.suffix for p in paths} == {".png", ".svg"}
    assert "no run closed the map" in next(p for p in paths if p.suffix == ".svg").read_text()


def test_associators_and_kernels_are_config_overrides():
    assert parse_associators(None, None) == ({},)
    assert parse_associators("mlda,robust", "gnc,pcm") == (
        {"associator": "mlda"},
        {"associator": "robust", "robust_kernel": "gnc"},
        {"associator": "robust", "robust_kernel": "pcm"},
    )
    assert parse_associators("robust", None) == ({"associator": "robust"},)
    assert parse_associators(None, "dcs") == ({"robust_kernel": "dcs"},)
    with pytest.raises(ConfigError, match="option '--associator': unknown value 'x'"):
        parse_associators("x", None)


def test_sweep_table_has_an_associator_column(tmp_path):
    spec = SweepSpec(
        strategies=("rnna",),
        uncertainties=(0.1,),
        seeds=1,
        size_m=800.0,
        nodes=20,
        overrides=parse_associators("mlda,robust", "gnc"),
    )
    result = run_sweep(spec, tmp_path / "s", progress=False)
    assert sorted(r.associator for r in result.records) == ["mlda", "robust:gnc"]
    rows = list(csv.DictReader(open(tmp_path / "s" / "sweep.csv", newline="")))
    assert sorted(r["associator"] for r in rows) == ["mlda", "robust:gnc"]
    groups = aggregate(result.records)
    assert [g.associator for g in groups] == ["mlda", "robust:gnc"]


def _old_record():
    return SweepRecord(
        key=run_key("rnna", "{}", 0.1, (1.0, 1.0), 0),
        strategy="rnna",
        overrides="{}",
        uncertainty=0.1,
        E_d=1.0,
        E_b=1.0,
        seed_index=0,
        world_seed=1,
        sim_seed=2,
        associator="mlda",
    )


def _write_old_table(path, record, missing):
    from hsslam.eval.sweep_table import COLUMNS, format_row

    old = [c for c in COLUMNS if c not in missing]
    values = dict(zip(COLUMNS, next(csv.reader([format_row(record)])), strict=True))
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(old)
        w.writerow([values[c] for c in old])


_HYPOTHESES = ("hypotheses_max_alive", "hypotheses_forks", "hypotheses_commits",
               "hypotheses_bound", "hypotheses_revivals")  # fmt: skip


_INJECTED = ("injected", "injected_detected", "injected_undone", "map_correct_observed")


@pytest.mark.parametrize(
    "missing",
    [
        ("associator", *_HYPOTHESES, *_INJECTED),
        (*_HYPOTHESES, *_INJECTED),
        _INJECTED,
        ("map_correct_observed",),
    ],
    ids=["no-associator", "no-hypotheses", "no-injected", "no-observed"],
)
def test_a_table_written_before_added_columns_still_reads(tmp_path, missing):
    from hsslam.eval.sweep_table import format_row

    record = _old_record()
    path = tmp_path / "sweep.csv"
    _write_old_table(path, record, missing)
    (back,) = read_table(path)
    assert back.associator == "mlda" and back.hypotheses_max_alive == 0
    assert format_row(back) == format_row(record)  # NaN fields compare as text


def test_a_header_missing_a_column_out_of_order_is_refused(tmp_path):
    # Without the associator but with the hypothesis columns: no version wrote that.
    path = tmp_path / "sweep.csv"
    _write_old_table(path, _old_record(), ("associator",))
    with pytest.raises(SweepError, match="not a sweep table of this hsslam version"):
        read_table(path)


def test_appending_to_an_older_table_rewrites_it_in_this_versions_columns(tmp_path):
    from hsslam.eval.sweep_table import COLUMNS

    path = tmp_path / "sweep.csv"
    first = _old_record()
    _write_old_table(path, first, ("associator", *_HYPOTHESES, *_INJECTED))
    second = replace(
        first, key=run_key("rnna", "{}", 0.1, (1.0, 1.0), 1), seed_index=1, hypotheses_forks=7
    )
    with TableAppender(path) as table:
        table.append(second)
    assert path.read_text().split("\n")[0] == ",".join(COLUMNS)
    back = read_table(path)
    assert [r.seed_index for r in back] == [0, 1]
    assert [r.hypotheses_forks for r in back] == [0, 7]
