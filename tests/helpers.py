"""Small helpers shared by the tests."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_MAPS = ROOT.parent / "shared" / "maps"

MAP_FILES = {
    "warehouse032": SHARED_MAPS / "warehouse032" / "map.yaml",
    "tb3_world": SHARED_MAPS / "tb3_world" / "map.yaml",
    "depot": SHARED_MAPS / "depot" / "depot.yaml",
}


def shared_map(name: str) -> Path:
    """Path of a shared real map; skips (with the reason) where ../shared/maps is absent,
    as in a user's fresh clone. CI has it."""
    path = MAP_FILES[name]
    if not path.is_file():
        pytest.skip(
            f"real map {name} not available: {SHARED_MAPS} is absent outside the team setup"
        )
    return path
