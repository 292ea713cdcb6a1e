"""The covariance notebook runs top to bottom from the installed package and shows what it says.

It is executed once per session with nbclient, in a temporary directory (so it cannot depend on
the repository's files), and its printed figures are checked against the values the analysis
promises: a correct run, a gate that keeps the true hypotheses and rejects most others, a
PC-method estimate close to the robot's true parameters and a consistent propagated covariance.
"""

from __future__ import annotations

import re
from pathlib import Path

import nbclient
import nbformat
import pytest

from .helpers import ROOT

NOTEBOOK = ROOT / "notebooks" / "covariance_analysis.ipynb"
CELL_TIMEOUT_S = 600

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def executed(tmp_path_factory: pytest.TempPathFactory):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    workdir: Path = tmp_path_factory.mktemp("notebook")
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name=nb.metadata.get("kernelspec", {}).get("name", "python3"),
        resources={"metadata": {"path": str(workdir)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    return nb


def _outputs(nb, kind: str) -> list:
    return [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == kind
    ]


def _text(nb) -> str:
    return "".join(o.text for o in _outputs(nb, "stream") if o.name == "stdout")


def _number(nb, pattern: str) -> float:
    match = re.search(pattern, _text(nb))
    assert match is not None, f"no output matches {pattern!r}"
    return float(match.group(1))


def test_notebook_runs_without_errors_and_shows_its_figures(executed):
    assert _outputs(executed, "error") == []
    figures = [o for o in _outputs(executed, "display_data") if "image/png" in o.data]
    assert len(figures) == 4  # world, ellipses at the closure, gate, PC vs Monte Carlo
    assert all(c.execution_count is not None for c in executed.cells if c.cell_type == "code")


def test_notebook_run_maps_the_world(executed):
    assert _number(executed, r"success rate (\d\.\d+)") >= 0.95
    assert "map correct: True" in _text(executed)


def test_notebook_closure_shrinks_the_closing_node(executed):
    # The node table after the first closure: the more uncertain end of the closing pair (the
    # other may be the start, pinned by the prior) shrinks well under 1 (after / before).
    step = re.search(r"map node (\d+) -> map node (\d+)", _text(executed))
    assert step is not None
    ratios = [
        _number(executed, rf"\n\s+{int(node)}\s+[\d.]+\s+[\d.]+\s+([\d.]+)\n")
        for node in step.groups()
    ]
    # (0.93 with the tolerant RNNA's order: its first closure is a short loop.)
    assert min(ratios) < 0.95


def test_notebook_gate_separates_true_from_other_hypotheses(executed):
    text = _text(executed)
    assert "all inside the gate: True" in text
    # 75.5 % with the tolerant RNNA's order on this 30-node world (80 % with the paper's).
    assert _number(executed, r"rejected by the odometry gate: ([\d.]+) %") >= 70.0
    assert 1.0 < _number(executed, r"mean chi-square of the true hypotheses: ([\d.]+)") < 8.0


def test_notebook_pc_method_recovers_the_robot(executed):
    assert _number(executed, r"E_d estimate ([\d.]+)") == pytest.approx(1.004, abs=1e-3)
    assert _number(executed, r"E_b estimate ([\d.]+)") == pytest.approx(1.01, abs=5e-3)
    assert 0.7 < _number(executed, r"ratio ([\d.]+)") < 1.3


def test_notebook_pc_covariance_is_consistent_with_monte_carlo(executed):
    nees_pc = _number(executed, r"model, PC-method estimate .*?([\d.]+)\n")
    nees_true = _number(executed, r"model, true parameters .*?([\d.]+)\n")
    nees_raw = _number(executed, r"model, uncalibrated \(nominal\) .*?([\d.]+)\n")
    assert 2.0 < nees_true < 4.5  # 3 for a consistent covariance, 500 drives
    assert 2.0 < nees_pc < 6.0
    assert nees_raw > 30.0  # the systematic error left in is far outside the covariance
