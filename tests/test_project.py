"""The project's promises about itself: the README's two commands and CI."""

from __future__ import annotations

import re

from .helpers import ROOT


def _quick_start_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1]
    block = re.search(r"```(?:bash|sh)?\n(.*?)```", section, re.S)
    assert block is not None
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_quick_start_has_exactly_two_commands():
    commands = _quick_start_commands()
    assert len(commands) == 2
    assert commands[0].startswith("pip install .") and "hsslam " in commands[0]
    assert "[test]" in commands[1] and "pytest" in commands[1]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert _quick_start_commands()[1] in ci.splitlines()
    assert "5" in ci and "exit" in ci  # pytest's "no tests" status is handled


def test_package_is_typed_and_its_marker_is_shipped():
    import tomllib

    assert (ROOT / "hsslam" / "py.typed").is_file()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in project["tool"]["setuptools"]["package-data"]["hsslam"]


def test_version_is_the_projects():
    import tomllib

    import hsslam

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert hsslam.__version__ == project["project"]["version"]
