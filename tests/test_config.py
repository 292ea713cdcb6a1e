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
    assert cfg.strategy is Strategy.RNNA and cfg.calibration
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
    assert back == cfg and back.gamma_o == gamma_o


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("gamma_o: 2\n", "field 'gamma_o'.*got 2"),
        ("gamma_o: .nan\n", "field 'gamma_o'"),
        ("strategy: bfs\n", "field 'strategy'.*'bfs'"),
        ("no_such_option: 1\n", "field 'no_such_option'"),
        ("calibration_min_round_trips: 0\n", "field 'calibration_min_round_trips'"),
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


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        SLAMConfig.from_yaml(tmp_path / "none.yaml")


def test_overrides_and_derived_tolerance():
    cfg = SLAMConfig().with_overrides(gamma_o=0.05, strategy="dfs", calibration=None)
    assert cfg.gamma_o == 0.05 and cfg.strategy is Strategy.DFS and cfg.calibration
    sigma = math.radians(1.0)
    assert cfg.resolved_angle_tolerance(sigma) == pytest.approx(4.0 * math.sqrt(2) * sigma)
    assert SLAMConfig(angle_tolerance=0.2).resolved_angle_tolerance(sigma) == 0.2
    with pytest.raises(ConfigError):
        SLAMConfig().with_overrides(gamma_s=-1.0)
