"""SLAMConfig: defaults, YAML round trip, and clear errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsslam.config import SLAMConfig, Strategy
from hsslam.errors import ConfigError


def test_defaults_and_yaml_round_trip(tmp_path):
    cfg = SLAMConfig()
    assert cfg.exploration.strategy is Strategy.RNNA and cfg.calibration.enabled
    back = SLAMConfig.from_yaml(cfg.to_yaml(tmp_path / "config.yaml"))
    assert back == cfg


@given(
    gamma_o=st.floats(1e-9, 0.999),
    gamma_s=st.floats(0.0, 0.999),
    strategy=st.sampled_from(["rnna", "dfs"]),
    calibration=st.booleans(),
)
def test_round_trip_any_valid_values(tmp_path_factory, gamma_o, gamma_s, strategy, calibration):
    cfg = SLAMConfig(gamma_o=gamma_o, gamma_s=gamma_s, strategy=strategy, calibration=calibration)
    back = SLAMConfig.from_yaml(cfg.to_yaml(tmp_path_factory.mktemp("c") / "c.yaml"))
    assert back == cfg and back.association.gamma_o == gamma_o


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("gamma_o: 2\n", "field 'association.gamma_o': 2: input should be less than 1"),
        ("gamma_o: .nan\n", "field 'association.gamma_o'"),
        ("association:\n  gamma_o: 2\n", "field 'association.gamma_o': 2: "),
        ("strategy: bfs\n", "field 'exploration.strategy': 'bfs': input should be 'rnna'"),
        ("no_such_option: 1\n", "field 'no_such_option'"),
        ("association:\n  no_such_option: 1\n", "field 'association.no_such_option'"),
        ("calibration_min_round_trips: 0\n", "field 'calibration.min_round_trips'"),
        ("association: 3\n", "field 'association'"),
        ("- 1\n", "expected a mapping"),
        ("a: [\n", "not valid YAML"),
    ],
)
def test_bad_config_file(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        SLAMConfig.from_yaml(path)
    assert str(path) in str(info.value)


#: Physically meaningless values (issue 13), each refused as FILE: field: value: why.
MEANINGLESS = [
    ("backend:\n  closure_chi2: .inf\n", "backend.closure_chi2", "inf", "finite number"),
    ("defer_ratio: .inf\n", "association.defer_ratio", "inf", "finite number"),
    ("hypothesis_ratio: .inf\n", "association.hypothesis_ratio", "inf", "finite number"),
    ("closure_iterations: 1.0e+6\n", "backend.closure_iterations", "1000000.0",
     "less than or equal to 100"),
    ("far_scan_tests: 1.0e+8\n", "association.far_scan_tests", "100000000.0",
     "less than or equal to 100"),
    ("angle_tolerance: 1.0e-300\n", "association.angle_tolerance", "1e-300",
     "greater than or equal to 0.0001"),
    ("gamma_s: .nan\n", "association.gamma_s", "nan", "finite number"),
    ("angle_sigmas: .nan\n", "association.angle_sigmas", "nan", "finite number"),
    ("scan_cells: .inf\n", "association.scan_cells", "inf", "finite number"),
    ("innovation_dof: .nan\n", "association.innovation_dof", "nan", "finite number"),
    ("scan_near_miss: .nan\n", "association.scan_near_miss", "nan", "finite number"),
    ("max_hypotheses: 1000000\n", "association.max_hypotheses", "1000000", "less than or equal"),
    ("relinearize_threshold: .nan\n", "backend.relinearize_threshold", "nan", "finite"),
    ("floor_cells: .inf\n", "backend.floor_cells", "inf", "finite number"),
    ("floor_heading: 100.0\n", "backend.floor_heading", "100.0", "less than or equal to 3.15"),
    ("calibration:\n  min_round_trips: 100000000\n", "calibration.min_round_trips",
     "100000000", "less than or equal to 10000"),
    ("limits:\n  map_growth: .nan\n", "limits.map_growth", "nan", "finite number"),
    ("limits:\n  traversals_per_edge: 1.0e+9\n", "limits.traversals_per_edge", "1000000000.0",
     "less than or equal to 1000"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "field", "value", "why"), MEANINGLESS)
def test_physically_meaningless_values_are_refused(tmp_path, text, field, value, why):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        SLAMConfig.from_yaml(path)
    message = str(info.value)
    assert message.startswith(f"{path}: field '{field}': {value}: input should be")
    assert why in message and "\n" not in message and len(message) <= 300


def test_a_huge_value_is_abridged_in_the_error(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("strategy: " + "x" * 100_000 + "\ngamma_o: [" + "[1, 2, 3], " * 1000 + "]\n")
    with pytest.raises(ConfigError) as info:
        SLAMConfig.from_yaml(path)
    message = str(info.value)
    assert len(message) <= 300 and "..." in message


def test_the_defaults_sit_inside_the_bounds():
    cfg = SLAMConfig()
    assert SLAMConfig.from_dict(cfg.model_dump(mode="json")) == cfg
    assert (cfg.backend.closure_iterations, cfg.association.far_scan_tests) == (2, 3)
    assert cfg.association.defer_ratio == 100.0 and cfg.backend.closure_chi2 is None


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        SLAMConfig.from_yaml(tmp_path / "none.yaml")


def test_overrides_and_derived_tolerance():
    cfg = SLAMConfig().with_overrides(gamma_o=0.05, strategy="dfs", calibration=None)
    assert cfg.association.gamma_o == 0.05 and cfg.exploration.strategy is Strategy.DFS
    assert cfg.calibration.enabled
    sigma = math.radians(1.0)
    assert cfg.resolved_angle_tolerance(sigma) == pytest.approx(4.0 * math.sqrt(2) * sigma)
    assert SLAMConfig(angle_tolerance=0.2).resolved_angle_tolerance(sigma) == 0.2
    with pytest.raises(ConfigError):
        SLAMConfig().with_overrides(gamma_s=-1.0)


FLAT_FILE = """\
strategy: dfs
gamma_o: 1.0e-05
gamma_s: 0.002
calibration: false
calibration_min_round_trips: 5
closure_iterations: 3
candidates: all
batch_backend: true
multi_hypothesis: false
"""


def test_a_flat_file_migrates_into_its_sections(tmp_path):
    path = tmp_path / "flat.yaml"
    path.write_text(FLAT_FILE)
    cfg = SLAMConfig.from_yaml(path)
    assert cfg.exploration.strategy is Strategy.DFS
    assert (cfg.association.gamma_o, cfg.association.gamma_s) == (1e-5, 0.002)
    assert cfg.association.multi_hypothesis is False
    assert (cfg.calibration.enabled, cfg.calibration.min_round_trips) == (False, 5)
    assert cfg.calibration.noise_round_trips == 30  # untouched: the default
    assert cfg.backend.closure_iterations == 3
    assert (cfg.naive.candidates, cfg.naive.batch_backend) == ("all", True)
    # Written back, it is sectioned, and reads back equal.
    back = SLAMConfig.from_yaml(cfg.to_yaml(tmp_path / "sectioned.yaml"))
    assert back == cfg
    assert "exploration:" in (tmp_path / "sectioned.yaml").read_text()
    assert "gamma_o" not in (tmp_path / "sectioned.yaml").read_text().split("association:")[0]


def test_the_shipped_log_config_migrates(tmp_path):
    # data/small_run's header holds the flat config it was run with.
    from hsslam.logs import read_run_log

    from .helpers import ROOT

    log = read_run_log(ROOT / "data" / "small_run" / "run.mcap")
    stored = log.header.extra["config"]
    assert "gamma_o" in stored  # flat
    cfg = SLAMConfig.from_dict(stored, source="log")
    assert cfg.association.gamma_o == stored["gamma_o"]
    assert cfg.exploration.strategy.value == stored["strategy"]


def test_overrides_keep_the_rest_of_a_section():
    cfg = SLAMConfig(calibration_min_round_trips=5).with_overrides(calibration=False)
    assert (
        cfg.calibration
        == SLAMConfig(calibration={"enabled": False, "min_round_trips": 5}).calibration
    )
    # A flat key wins over the same setting given in its section.
    both = SLAMConfig.from_dict({"association": {"gamma_o": 0.1}, "gamma_o": 0.2})
    assert both.association.gamma_o == 0.2


@given(st.sampled_from(sorted(__import__("hsslam.config", fromlist=["FLAT_KEYS"]).FLAT_KEYS)))
def test_every_flat_key_lands_in_its_section(key):
    from hsslam.config import FLAT_KEYS

    section, name = FLAT_KEYS[key]
    default = getattr(getattr(SLAMConfig(), section), name)
    migrated = SLAMConfig.from_dict({key: default})
    assert migrated == SLAMConfig()
