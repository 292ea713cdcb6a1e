"""The run figure (hsslam.plot.run): what it draws, where it puts the estimates."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.collections import EllipseCollection

from hsslam.gvg.graph import GVG
from hsslam.pipeline import WorldSpec, run
from hsslam.plot.base import new_figure
from hsslam.plot.run import draw_run, place_estimates, plot_run, reached_from
from hsslam.slam.records import Visit
from hsslam.world import save_map

from .helpers import two_piece_grid


def test_reached_from_is_the_node_before_the_first_visit() -> None:
    visits = [Visit(n, 0.0, ()) for n in (0, 1, 0, 2, 1, 3, 3, 0)]
    assert reached_from(visits) == {1: 0, 2: 0, 3: 1}
    assert reached_from([]) == {}


@pytest.fixture(scope="module")
def lattice_run(tmp_path_factory):
    path = save_map(two_piece_grid(), tmp_path_factory.mktemp("two") / "map.yaml")
    return run(WorldSpec(map=path), uncertainty=0.05, seed=0, out=None, progress=False)


def _true_xy(gvg: GVG, corr: dict[int, int]) -> dict[int, np.ndarray]:
    return {m: gvg.node(t).xy for m, t in corr.items()}


def test_estimates_are_fitted_onto_the_truth_or_placed_from_the_start(lattice_run) -> None:
    gvg, corr = lattice_run.gvg, lattice_run.metrics.correspondence
    truth = _true_xy(gvg, corr)
    # Map-frame estimates that are the truth turned by 0.4 rad and shifted: the fit undoes it.
    c, s = np.cos(0.4), np.sin(0.4)
    est = {
        m: np.array([c * x - s * y + 7.0, s * x + c * y - 3.0, 0.1]) for m, (x, y) in truth.items()
    }
    world, how = place_estimates(est, corr, gvg, np.zeros(3))
    assert how == "rigidly fitted to the truth"
    for m, xy in truth.items():
        assert np.allclose(world[m][:2], xy, atol=1e-9)
        assert world[m][2] == pytest.approx(0.1 - 0.4)
    # Without a correspondence: composed onto the start pose.
    world, how = place_estimates(
        {0: np.array([2.0, 0.0, 0.0])}, {}, gvg, np.array([1.0, 1.0, np.pi / 2])
    )
    assert how == "from the true start"
    assert np.allclose(world[0], [1.0, 3.0, np.pi / 2])


def _labels(handles) -> list[str]:
    return [h.get_label() for h in handles]


def test_a_correct_run_draws_both_graphs_and_a_relative_ellipse_per_reached_node(lattice_run):
    r = lattice_run
    assert r.summary["map_correct"] is True
    ax = new_figure(6, 4).add_subplot()
    start = r.traversals[0].truth.start_pose
    labels = _labels(draw_run(ax, r.gvg, r.slam, start, metrics=r.metrics))
    assert labels[:2] == [
        "true GVG (5 nodes, 8 edges)",
        "estimated graph (5 nodes, 8 edges; rigidly fitted to the truth)",
    ]
    assert labels[2].startswith("2-sigma of each node relative to the node it")
    assert not any("wrong" in x or "no true edge" in x for x in labels)
    (ellipses,) = [c for c in ax.collections if isinstance(c, EllipseCollection)]
    assert len(ellipses.get_offsets()) == 4  # every node but the start


def test_wrong_associations_and_wrong_edges_are_marked(lattice_run, tmp_path):
    r = lattice_run
    verdicts = list(r.metrics.outcomes)
    first = next(i for i, v in enumerate(verdicts) if v == "correct")
    verdicts[first] = "false_match"
    corr = dict(r.metrics.correspondence)
    # The centre's map node on a side node and back: the bottom side's edge to the centre
    # then joins two opposite sides, which no true edge does.
    a = next(m for m, t in corr.items() if r.gvg.node(t).degree == 4)
    b = next(m for m in corr if m != a)
    corr[a], corr[b] = corr[b], corr[a]
    wrong = dataclasses.replace(r.metrics, outcomes=verdicts, correspondence=corr)
    ax = new_figure(6, 4).add_subplot()
    labels = _labels(draw_run(ax, r.gvg, r.slam, np.zeros(3), metrics=wrong))
    assert "wrong associations (1): map node, dashed to the true node" in labels
    assert any(x.startswith("map edges with no true edge (") for x in labels)
    png = plot_run(r.grid, r.gvg, r.slam, np.zeros(3), tmp_path / "map.png", metrics=wrong)
    assert png.stat().st_size > 10_000
