"""The world reference of run logs and summaries (hsslam.pipeline.WorldSpec)."""

from __future__ import annotations

import pytest

from hsslam.errors import LogError
from hsslam.pipeline import WorldSpec, build_world
from hsslam.world import hse, hse_layout


def test_generated_world_reference_carries_the_kinds() -> None:
    spec = WorldSpec(size_m=800.0, nodes=30, seed=2, blocks="identical", layout="sparse")
    ref = spec.reference()
    assert ref == {
        "kind": "hse",
        "size_m": 800.0,
        "nodes": 30,
        "seed": 2,
        "blocks": "identical",
        "layout": "sparse",
    }
    assert WorldSpec.from_reference(ref, "log") == spec


def test_old_references_default_to_varied_grid() -> None:
    old = {"kind": "hse", "size_m": 3700.0, "nodes": 240, "seed": 0}
    spec = WorldSpec.from_reference(old, "old.mcap")
    assert (spec.blocks, spec.layout) == ("varied", "grid")
    assert spec == WorldSpec()


@pytest.mark.parametrize(("field", "value"), [("blocks", "same"), ("layout", 3)])
def test_bad_kind_in_a_reference_is_a_log_error(field: str, value: object) -> None:
    ref = {**WorldSpec(size_m=800.0, nodes=30).reference(), field: value}
    with pytest.raises(LogError, match=rf"log: header field 'world.{field}' must be one of"):
        WorldSpec.from_reference(ref, "log")


def test_build_world_uses_the_kinds() -> None:
    spec = WorldSpec(size_m=800.0, nodes=30, seed=1, blocks="identical", layout="sparse")
    grid, gvg = build_world(spec)
    assert grid == hse(size_m=800.0, nodes=30, seed=1, blocks="identical", layout="sparse")
    plan = hse_layout(size_m=800.0, nodes=30, seed=1, blocks="identical", layout="sparse")
    assert len(gvg) == plan.expected_meet_nodes + plan.expected_boundary_nodes
    assert abs(len(gvg) - 30) <= 0.25 * 30  # a small lattice: k steps of about 8 nodes
    assert gvg.graph.number_of_edges() - len(gvg) + 1 == plan.expected_faces <= 3


def test_a_start_is_in_the_reference_only_when_set() -> None:
    spec = WorldSpec(size_m=800.0, nodes=30, seed=2, start=(120.5, -3.0))
    ref = spec.reference()
    assert ref["start"] == [120.5, -3.0]
    assert WorldSpec.from_reference(ref, "log") == spec
    assert "start" not in WorldSpec(size_m=800.0, nodes=30).reference()
    with pytest.raises(LogError, match=r"log: header field 'world.start' must be \[x, y\]"):
        WorldSpec.from_reference({**ref, "start": [1.0]}, "log")
