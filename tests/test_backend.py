"""Tests of hsslam.backend: iSAM2 against batch gtsam, closure undo, gate, g2o/TUM, bad input."""

from __future__ import annotations

import math
from pathlib import Path

import gtsam
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.stats import chi2 as chi2_dist

from hsslam.backend import FactorKind, PoseGraph, PoseGraphConfig, read_g2o
from hsslam.errors import BackendError

EXACT = PoseGraphConfig(relinearize_threshold=0.0, relinearize_skip=1)
PRIOR_COV = np.diag([1e-6, 1e-6, 1e-6])
ODO_COV = np.array([[0.02, 0.003, 0.001], [0.003, 0.01, 0.002], [0.001, 0.002, 0.004]])


# ---------------------------------------------------------------------------- helpers


def _noisy(rng: np.random.Generator, true_delta: gtsam.Pose2, cov: np.ndarray) -> gtsam.Pose2:
    """A measurement of ``true_delta`` with tangent-space noise of covariance ``cov``."""
    return true_delta.compose(gtsam.Pose2.Expmap(rng.multivariate_normal(np.zeros(3), cov)))


def _grid_truth(side: int) -> dict[int, gtsam.Pose2]:
    """Nodes of a side x side grid (2 m spacing), numbered along a snake path."""
    poses = {}
    for row in range(side):
        cols = range(side) if row % 2 == 0 else range(side - 1, -1, -1)
        for k, col in enumerate(cols):
            node = row * side + k
            poses[node] = gtsam.Pose2(2.0 * col, 2.0 * row, 0.3 * node)
    return poses


def _grid_graph(
    seed: int, side: int = 4, config: PoseGraphConfig = EXACT
) -> tuple[PoseGraph, list[tuple[int, int, gtsam.Pose2]]]:
    """Snake path over a grid with noisy odometry, and closures between grid neighbours.

    Returns the graph with odometry only and the closures (i, j, measured delta), not added.
    """
    rng = np.random.default_rng(seed)
    truth = _grid_truth(side)
    g = PoseGraph(config)
    g.add_first(0, truth[0], PRIOR_COV)
    for n in range(1, side * side):
        g.add_node(n, n - 1, _noisy(rng, truth[n - 1].between(truth[n]), ODO_COV), ODO_COV)
    closures = []
    for n in range(side * side):
        above = n + 2 * (side - 1 - n % side) + 1  # the node one row up in the same column
        if n // side < side - 1 and above != n + 1:
            closures.append((n, above, _noisy(rng, truth[n].between(truth[above]), ODO_COV)))
    return g, closures


def _lm(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values) -> gtsam.Values:
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-16)
    params.setMaxIterations(200)
    return gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()


def _as_array(values: gtsam.Values, nodes: tuple[int, ...]) -> np.ndarray:
    return np.array(
        [[values.atPose2(k).x(), values.atPose2(k).y(), values.atPose2(k).theta()] for k in nodes]
    )


def _assert_poses_close(a: np.ndarray, b: np.ndarray, tol: float) -> None:
    np.testing.assert_allclose(a[:, :2], b[:, :2], rtol=0, atol=tol)
    dtheta = np.angle(np.exp(1j * (a[:, 2] - b[:, 2])))
    np.testing.assert_allclose(dtheta, 0.0, rtol=0, atol=tol)


def _snapshot(g: PoseGraph) -> tuple:
    return (
        g.nodes(),
        g.estimates().copy(),
        g.num_factors,
        [(r.handle, r.i, r.j, r.measurement) for r in g.factors()],
    )


def _small_graph() -> PoseGraph:
    g = PoseGraph(EXACT)
    g.add_first(0, (0.0, 0.0, 0.0), PRIOR_COV)
    g.add_node(1, 0, (1.0, 0.0, 0.5), ODO_COV)
    g.add_node(2, 1, (1.0, 0.1, 0.5), ODO_COV)
    g.add_between(0, 2, (1.5, 0.9, 1.0), ODO_COV)
    return g


# ---------------------------------------------------------------------------- iSAM2 vs batch


@pytest.fixture(scope="module")
def closed_grid() -> tuple[PoseGraph, np.ndarray, list[int]]:
    g, closures = _grid_graph(seed=7)
    g.update(3)
    before = g.estimates()
    handles = [g.add_between(i, j, z, ODO_COV) for i, j, z in closures]
    g.update(5)
    return g, before, handles


def test_isam2_estimate_equals_batch_lm(closed_grid):
    g, _, handles = closed_grid
    assert len(handles) == 9
    batch = _lm(g.factor_graph(), g.values())
    _assert_poses_close(g.estimates(), _as_array(batch, g.nodes()), 1e-6)
    # and LM from the odometry-only initial guess reaches the same optimum
    odometry = gtsam.Values()
    for node, row in zip(g.nodes(), closed_grid[1], strict=True):
        odometry.insert(node, gtsam.Pose2(*row))
    _assert_poses_close(g.estimates(), _as_array(_lm(g.factor_graph(), odometry), g.nodes()), 1e-6)


def test_marginals_equal_batch_marginals(closed_grid):
    g, _, _ = closed_grid
    batch = gtsam.Marginals(g.factor_graph(), g.values())
    for node in g.nodes():
        np.testing.assert_allclose(
            g.marginal(node), batch.marginalCovariance(node), rtol=1e-6, atol=1e-12
        )
    for i, j in [(3, 12), (12, 3), (0, 15), (15, 0), (5, 6)]:
        ref = batch.jointMarginalCovariance([i, j])
        expected = np.block([[ref.at(i, i), ref.at(i, j)], [ref.at(j, i), ref.at(j, j)]])
        np.testing.assert_allclose(g.joint_marginal(i, j), expected, rtol=1e-6, atol=1e-12)
        # the diagonal blocks are the single-node marginals, in the order asked for
        np.testing.assert_allclose(
            g.joint_marginal(i, j)[:3, :3], g.marginal(i), rtol=1e-9, atol=1e-14
        )


def test_remove_closures_restores_estimate_before_them():
    g, closures = _grid_graph(seed=11)
    g.update(3)
    before = g.estimates()
    marg_before = g.marginal(15)
    handles = [g.add_between(i, j, z, ODO_COV) for i, j, z in closures]
    g.update(3)
    assert np.max(np.abs(g.estimates() - before)) > 1e-3  # the closures did move the graph
    assert np.trace(g.marginal(15)) < 0.5 * np.trace(marg_before)
    for h in handles:
        g.remove_factor(h)
    g.update(5)
    _assert_poses_close(g.estimates(), before, 1e-6)
    np.testing.assert_allclose(g.marginal(15), marg_before, rtol=1e-6)
    assert g.num_factors == 16
    assert g.dof == 0


def test_replace_factor_equals_graph_built_with_new_measurement():
    g_a, closures = _grid_graph(seed=3)
    g_b, _ = _grid_graph(seed=3)
    i, j, z = closures[0]
    z_new = z.compose(gtsam.Pose2(0.2, -0.1, 0.05))
    h = g_a.add_between(i, j, z, ODO_COV)
    h_new = g_a.replace_factor(h, z_new, 2.0 * ODO_COV)
    g_b.add_between(i, j, z_new, 2.0 * ODO_COV)
    g_a.update(5)
    g_b.update(5)
    _assert_poses_close(g_a.estimates(), g_b.estimates(), 1e-6)
    assert h_new != h
    rec = g_a.factor(h_new)
    assert (rec.i, rec.j) == (i, j)
    np.testing.assert_allclose(rec.covariance, 2.0 * ODO_COV, rtol=0, atol=0)
    with pytest.raises(BackendError, match=f"no active factor with handle {h}"):
        g_a.factor(h)


def test_error_and_chi2_match_manual_whitened_residuals(closed_grid):
    g, _, handles = closed_grid
    values = g.values()
    total = 0.0
    for rec in g.factors():
        z = gtsam.Pose2(*rec.measurement)
        if rec.kind is FactorKind.PRIOR:
            e = gtsam.Pose2.Logmap(z.between(values.atPose2(rec.i)))
        else:
            e = gtsam.Pose2.Logmap(z.between(values.atPose2(rec.i).between(values.atPose2(rec.j))))
        c2 = float(e @ np.linalg.solve(rec.covariance, e))
        assert g.factor_chi2(rec.handle) == pytest.approx(c2, rel=1e-9, abs=1e-15)
        total += c2
    assert g.error() == pytest.approx(0.5 * total, rel=1e-9)
    assert g.dof == 3 * 9
    assert g.chi2() == pytest.approx(total / 27.0, rel=1e-9)
    assert g.chi2(handles[0]) == pytest.approx(g.factor_chi2(handles[0]) / 3.0, rel=1e-12)


def test_false_closure_shows_in_chi2():
    g, closures = _grid_graph(seed=5)
    good = [g.add_between(i, j, z, ODO_COV) for i, j, z in closures]
    g.update(3)
    consistent = g.chi2()
    bad = g.add_between(0, 15, (0.0, 0.0, 0.0), ODO_COV)  # nodes 0 and 15 are 6 m apart
    g.update(3)
    assert g.factor_chi2(bad) > chi2_dist.ppf(0.999, 3)
    assert g.chi2() > 10.0 * consistent
    g.remove_factor(bad)
    g.update(3)
    assert g.chi2() == pytest.approx(consistent, rel=1e-6)
    assert len(good) == 9


def test_optimize_matches_gtsam_lm_and_keeps_handles():
    g, closures = _grid_graph(seed=9, config=PoseGraphConfig())  # lazy relinearisation
    handles = [g.add_between(i, j, z, ODO_COV) for i, j, z in closures]
    reference = _lm(g.factor_graph(), g.values())
    result = g.optimize(relative_error_tol=1e-14, absolute_error_tol=1e-16, max_iterations=200)
    assert result.final_error <= result.initial_error
    assert result.final_error == pytest.approx(g.factor_graph().error(reference), rel=1e-6)
    # the estimate is iSAM2's rebuilt at the LM result: one Gauss-Newton step from it
    _assert_poses_close(g.estimates(), _as_array(reference, g.nodes()), 1e-4)
    assert g.error() == pytest.approx(result.final_error, rel=1e-6)
    g.remove_factor(handles[2])  # handles survive the solver rebuild
    assert g.num_factors == 16 + 8


def test_cholesky_failure_falls_back_to_qr():
    g = PoseGraph(EXACT)
    g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-2)
    g.add_node(1, 0, (1.0, 0.0, 0.0), np.eye(3))
    assert g.factorization == "CHOLESKY"
    # information spanning 16 orders of magnitude makes gtsam's Cholesky give up
    tight = g.add_node(2, 1, (1.0, 0.5, 0.1), np.diag([1e-12, 1e4, 1e4]))
    assert g.factorization == "QR"
    g.add_between(0, 2, (2.0, 0.0, 0.0), np.diag([1e4, 1e-12, 1e4]))
    g.update(5)
    assert g.factorization == "QR"
    assert g.num_factors == 4
    params = gtsam.LevenbergMarquardtParams()
    params.setLinearSolverType("MULTIFRONTAL_QR")
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-16)
    ref = gtsam.LevenbergMarquardtOptimizer(g.factor_graph(), g.values(), params).optimize()
    _assert_poses_close(g.estimates(), _as_array(ref, g.nodes()), 1e-6)
    # the 1e-12 m^2 variances are honoured: both tight factors have near-zero residuals
    assert g.error() < 1e-4
    assert g.factor_chi2(tight) < 1e-4


# ---------------------------------------------------------------------------- gate


def _numeric_between_jacobians(xi: gtsam.Pose2, xj: gtsam.Pose2) -> np.ndarray:
    """d Logmap(pred0^-1 pred(xi Exp(a), xj Exp(b))) / d(a, b) by central differences."""
    pred0 = xi.between(xj)
    h = np.zeros((3, 6))
    step = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = step
        plus = xi.retract(d[:3]).between(xj.retract(d[3:]))
        minus = xi.retract(-d[:3]).between(xj.retract(-d[3:]))
        h[:, k] = (pred0.localCoordinates(plus) - pred0.localCoordinates(minus)) / (2 * step)
    return h


def test_mahalanobis_gate_matches_independent_computation(closed_grid):
    g, _, _ = closed_grid
    batch = gtsam.Marginals(g.factor_graph(), g.values())
    i, j = 14, 1
    r = np.diag([0.05, 0.05, 0.01])
    z = g.estimate(i).between(g.estimate(j)).compose(gtsam.Pose2(0.3, -0.2, 0.05))
    result = g.mahalanobis_gate(i, j, z, r)
    ref = batch.jointMarginalCovariance([i, j])
    joint = np.block([[ref.at(i, i), ref.at(i, j)], [ref.at(j, i), ref.at(j, j)]])
    h = _numeric_between_jacobians(g.estimate(i), g.estimate(j))
    e = gtsam.Pose2.Logmap(z.between(g.estimate(i).between(g.estimate(j))))
    d2 = float(e @ np.linalg.solve(h @ joint @ h.T + r, e))
    assert result.d2 == pytest.approx(d2, rel=1e-6)
    assert result.p_value == pytest.approx(float(chi2_dist.sf(d2, 3)), rel=1e-6)
    assert result.dof == 3
    # the exact prediction passes with d2 = 0, p = 1
    exact = g.mahalanobis_gate(i, j, g.estimate(i).between(g.estimate(j)), r)
    assert exact.d2 == pytest.approx(0.0, abs=1e-18)
    assert exact.p_value == pytest.approx(1.0, abs=1e-12)


def test_gate_d2_is_chi2_distributed_on_true_closures():
    """Over independent seeded worlds, d2 of the true closure has mean 3 (chi-square, 3 dof)."""
    d2 = []
    for seed in range(60):
        g, closures = _grid_graph(seed=100 + seed, side=3)
        for i, j, z in closures:
            d2.append(g.mahalanobis_gate(i, j, z, ODO_COV).d2)
    d2 = np.array(d2)
    # 240 samples of chi2(3): mean 3 with standard error sqrt(6/240) = 0.16
    assert d2.size == 240
    assert abs(d2.mean() - 3.0) < 0.6
    assert abs(np.mean(d2 > chi2_dist.ppf(0.95, 3)) - 0.05) < 0.05


# ---------------------------------------------------------------------------- g2o and TUM


@st.composite
def _random_graphs(draw):
    n = draw(st.integers(min_value=2, max_value=7))
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    extra = draw(st.integers(min_value=0, max_value=4))
    return n, seed, extra


def _random_pose_graph(n: int, seed: int, extra: int) -> PoseGraph:
    rng = np.random.default_rng(seed)

    def cov() -> np.ndarray:
        a = rng.normal(size=(3, 3)) * 0.1
        return a @ a.T + np.diag([0.01, 0.01, 0.001])

    g = PoseGraph()
    g.add_first(0, rng.uniform(-5, 5, size=3), PRIOR_COV)
    for k in range(1, n):
        g.add_node(k, int(rng.integers(0, k)), rng.uniform(-3, 3, size=3), cov())
    for _ in range(extra):
        i, j = rng.choice(n, size=2, replace=False)
        g.add_between(int(i), int(j), rng.uniform(-3, 3, size=3), cov())
    return g


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(spec=_random_graphs())
def test_g2o_round_trip(tmp_path_factory, spec):
    g = _random_pose_graph(*spec)
    path = tmp_path_factory.mktemp("g2o") / "graph.g2o"
    g.write_g2o(path)
    data = read_g2o(path)
    assert [v.node for v in data.vertices] == list(g.nodes())
    np.testing.assert_array_equal(np.array([v.pose for v in data.vertices]), g.estimates())
    between = [r for r in g.factors() if r.kind is FactorKind.BETWEEN]
    assert len(data.edges) == len(between)
    for edge, rec in zip(data.edges, between, strict=True):
        assert (edge.i, edge.j, edge.delta) == (rec.i, rec.j, rec.measurement)
        np.testing.assert_allclose(np.linalg.inv(edge.information), rec.covariance, rtol=1e-9)
    loaded = PoseGraph.from_g2o(path, prior_cov=PRIOR_COV)
    assert loaded.nodes() == g.nodes()
    assert loaded.num_factors == g.num_factors
    for a, b in zip(loaded.factors(), g.factors(), strict=True):
        assert (a.kind, a.i, a.j) == (b.kind, b.i, b.j)
        np.testing.assert_allclose(a.measurement, b.measurement, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-9)
    # gtsam's own reader sees the same factors and values
    graph, values = gtsam.readG2o(str(path), False)
    assert graph.size() == len(between)
    assert values.size() == g.num_nodes
    for k in range(graph.size()):
        factor = graph.at(k)
        np.testing.assert_allclose(
            [factor.measured().x(), factor.measured().y(), factor.measured().theta()],
            between[k].measurement,
            atol=1e-12,
        )


def test_from_g2o_accepts_comments_blank_lines_and_fix(tmp_path):
    path = tmp_path / "g.g2o"
    path.write_text(
        "# a comment\n\nVERTEX_SE2 3 0 0 0\n  VERTEX_SE2 4 1.0 0.0 0.0\nFIX 3\n"
        "EDGE_SE2 3 4 1.0 0.0 0.0 100 0 0 100 0 400\n\n"
    )
    g = PoseGraph.from_g2o(path)
    assert g.nodes() == (3, 4)
    rec = g.factors()[1]
    np.testing.assert_allclose(rec.covariance, np.diag([0.01, 0.01, 0.0025]), rtol=1e-12)
    assert g.estimate(4).x() == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("EDGE_SE2 0 1 1.0 zz 0 1 0 0 1 0 1", r"g\.g2o:3: EDGE_SE2 field dy: 'zz' is not a number"),
        ("EDGE_SE2 0 1 1.0 0 0 1 0 0 1 0", r"g\.g2o:3: EDGE_SE2 needs 11 fields"),
        (
            "EDGE_SE2 0 1 1.0 0 nan 1 0 0 1 0 1",
            r"g\.g2o:3: EDGE_SE2 field dtheta: 'nan' is not finite",
        ),
        (
            "EDGE_SE2 0 1.5 1.0 0 0 1 0 0 1 0 1",
            r"g\.g2o:3: EDGE_SE2 field j: '1\.5' is not an integer",
        ),
        (
            "EDGE_SE2 0 9 1.0 0 0 1 0 0 1 0 1",
            r"g\.g2o:3: EDGE_SE2 field j: vertex 9 is not defined",
        ),
        (
            "EDGE_SE2 0 1 1.0 0 0 1 0 0 -1 0 1",
            r"g\.g2o:3: EDGE_SE2 fields I11\.\.I33: .* not positive",
        ),
        ("VERTEX_SE2 1 0 0 0", r"g\.g2o:3: VERTEX_SE2 id 1 defined twice"),
        ("VERTEX_XY 5 1 2", r"g\.g2o:3: unsupported record type 'VERTEX_XY'"),
    ],
)
def test_g2o_malformed_line_names_file_line_field(tmp_path, line, message):
    path = tmp_path / "g.g2o"
    path.write_text(f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n{line}\n")
    with pytest.raises(BackendError, match=message):
        PoseGraph.from_g2o(path)


def _to_toro(g2o_text: str) -> str:
    """The same graph in TORO's records: VERTEX2, and EDGE2 with its information order."""
    lines = []
    for line in g2o_text.splitlines():
        tag, *f = line.split()
        if tag == "VERTEX_SE2":
            lines.append(" ".join(["VERTEX2", *f]))
        else:
            i11, i12, i13, i22, i23, i33 = f[5:]
            lines.append(" ".join(["EDGE2", *f[:5], i11, i12, i22, i33, i13, i23]))
    return "\n".join(lines) + "\n"


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(spec=_random_graphs())
def test_toro_records_read_as_the_same_graph(tmp_path_factory, spec):
    g = _random_pose_graph(*spec)
    folder = tmp_path_factory.mktemp("toro")
    g.write_g2o(folder / "graph.g2o")
    (folder / "graph.toro").write_text(_to_toro((folder / "graph.g2o").read_text()))
    want, got = read_g2o(folder / "graph.g2o"), read_g2o(folder / "graph.toro")
    assert got.vertices == want.vertices
    assert len(got.edges) == len(want.edges) > 0
    for a, b in zip(got.edges, want.edges, strict=True):
        assert (a.i, a.j, a.delta) == (b.i, b.j, b.delta)
        np.testing.assert_array_equal(a.information, b.information)
    loaded = PoseGraph.from_g2o(folder / "graph.toro", prior_cov=PRIOR_COV)
    np.testing.assert_allclose(loaded.estimates(), PoseGraph.from_g2o(
        folder / "graph.g2o", prior_cov=PRIOR_COV).estimates(), rtol=0, atol=1e-12)  # fmt: skip


def test_edge2_information_order_is_toros(tmp_path):
    # Distinct entries pin every position: I11 I12 I22 I33 I13 I23 on the line.
    path = tmp_path / "intel.g2o"
    path.write_text("VERTEX2 0 0 0 0\nVERTEX2 1 1.5 0 0.1\nEDGE2 0 1 1.5 0.0 0.1 50 2 40 30 3 4\n")
    data = read_g2o(path)
    assert data.vertices[1].pose == (1.5, 0.0, 0.1)
    np.testing.assert_array_equal(
        data.edges[0].information, [[50.0, 2.0, 3.0], [2.0, 40.0, 4.0], [3.0, 4.0, 30.0]]
    )
    g = PoseGraph.from_g2o(path)
    np.testing.assert_allclose(
        g.factors()[1].covariance, np.linalg.inv(data.edges[0].information), rtol=1e-12
    )


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("EDGE2 0 1 1.0 0 0 1 0 1 x 0 0", r"g\.g2o:3: EDGE2 field I33: 'x' is not a number"),
        ("EDGE2 0 1 1.0 0 0 1 0 1 1 0", r"g\.g2o:3: EDGE2 needs 11 fields \(i j dx dy dtheta I11 I12 I22 I33 I13 I23\)"),
        ("EDGE2 0 7 1.0 0 0 1 0 1 1 0 0", r"g\.g2o:3: EDGE2 field j: vertex 7 is not defined"),
        ("EDGE2 1 1 1.0 0 0 1 0 1 1 0 0", r"g\.g2o:3: EDGE2 joins vertex 1 to itself"),
        ("EDGE2 0 1 1.0 0 0 1 0 1 1 2 0", r"g\.g2o:3: EDGE2 fields I11\.\.I33: .* not positive"),
        ("VERTEX2 0 5 5 0", r"g\.g2o:3: VERTEX2 id 0 defined twice"),
        ("VERTEX2 -2 5 5 0", r"g\.g2o:3: VERTEX2 field id: id -2 is negative"),
    ],
)  # fmt: skip
def test_toro_malformed_line_names_file_line_field(tmp_path, line, message):
    path = tmp_path / "g.g2o"
    path.write_text(f"VERTEX2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n{line}\n")
    with pytest.raises(BackendError, match=message):
        PoseGraph.from_g2o(path)


def test_from_g2o_rejects_unconnected_vertex(tmp_path):
    path = tmp_path / "g.g2o"
    path.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n"
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
    )
    with pytest.raises(BackendError, match=r"vertex 2 is not connected to vertex 0"):
        PoseGraph.from_g2o(path)


def test_from_g2o_missing_file_is_backend_error(tmp_path):
    with pytest.raises(BackendError, match=r"missing\.g2o: cannot read g2o file"):
        PoseGraph.from_g2o(tmp_path / "missing.g2o")


def test_tum_export_line_by_line(tmp_path):
    g = _small_graph()
    path = tmp_path / "traj.tum"
    g.write_tum(path)
    lines = path.read_text().split("\n")
    assert lines[-1] == ""  # file ends with one newline
    lines = lines[:-1]
    assert len(lines) == 3
    est = g.estimates()
    for node, line, (x, y, theta) in zip(g.nodes(), lines, est, strict=True):
        assert line == line.strip() and "  " not in line and "\t" not in line
        cols = [float(c) for c in line.split(" ")]
        assert len(cols) == 8
        assert cols[0] == float(node)
        assert cols[1:4] == [x, y, 0.0]
        assert cols[4:6] == [0.0, 0.0]
        assert math.hypot(cols[6], cols[7]) == pytest.approx(1.0, abs=1e-15)
        yaw = 2.0 * math.atan2(cols[6], cols[7])
        assert math.remainder(yaw - theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    g.write_tum(path, timestamps=[10.0, 10.5, 11.25])
    stamps = [float(row.split(" ")[0]) for row in path.read_text().splitlines()]
    assert stamps == [10.0, 10.5, 11.25]
    with pytest.raises(BackendError, match=r"timestamps: expected 3 values"):
        g.write_tum(path, timestamps=[1.0, 2.0])


# ---------------------------------------------------------------------------- bad input

_NOT_SYMMETRIC = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
_NOT_PD = np.diag([1.0, -1.0, 1.0])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda g: g.add_node(3, 2, (1, 0, 0), _NOT_SYMMETRIC), "cov: covariance is not symmetric"),
        (
            lambda g: g.add_node(3, 2, (1, 0, 0), _NOT_PD),
            "cov: covariance is not positive definite",
        ),
        (
            lambda g: g.add_node(3, 2, (1, 0, 0), np.eye(2)),
            r"cov: covariance must have shape \(3, 3\)",
        ),
        (
            lambda g: g.add_node(3, 2, (1, 0, 0), np.full((3, 3), np.nan)),
            "cov: covariance must be finite",
        ),
        (lambda g: g.add_node(3, 2, (1, np.nan, 0), ODO_COV), "delta: pose must be finite"),
        (
            lambda g: g.add_node(3, 2, gtsam.Pose2(np.inf, 0, 0), ODO_COV),
            "delta: pose must be finite",
        ),
        (lambda g: g.add_node(3, 2, (1, 0), ODO_COV), "delta: expected 3 numbers"),
        (lambda g: g.add_node(3, 2, "abc", ODO_COV), "delta: expected a gtsam.Pose2"),
        (lambda g: g.add_node(3, 7, (1, 0, 0), ODO_COV), "from_node: node 7 is not in the graph"),
        (lambda g: g.add_node(2, 1, (1, 0, 0), ODO_COV), "node 2: already in the graph"),
        (lambda g: g.add_node(-1, 1, (1, 0, 0), ODO_COV), "node: node id must be in"),
        (lambda g: g.add_node(True, 1, (1, 0, 0), ODO_COV), "node: node id must be a non-negative"),
        (lambda g: g.add_between(0, 9, (1, 0, 0), ODO_COV), "j: node 9 is not in the graph"),
        (lambda g: g.add_between(1, 1, (1, 0, 0), ODO_COV), "two distinct nodes"),
        (lambda g: g.add_between(0, 1, (1, 0, 0), _NOT_PD), "cov: covariance is not positive"),
        (lambda g: g.add_first(5, (0, 0, 0), PRIOR_COV), "add_first on a graph that already has"),
        (lambda g: g.remove_factor(42), "no active factor with handle 42"),
        (lambda g: g.remove_factor(0), "leaves node 0 unconstrained"),
        (lambda g: g.remove_factor(2), "leaves node 2 unconstrained"),
        (
            lambda g: g.replace_factor(3, (1, 0, 0), _NOT_SYMMETRIC),
            "cov: covariance is not symmetric",
        ),
        (lambda g: g.joint_marginal(1, 1), "two distinct nodes"),
        (lambda g: g.marginal(8), "node: node 8 is not in the graph"),
        (
            lambda g: g.mahalanobis_gate(0, 2, (1, 0, 0), -ODO_COV),
            "cov: covariance is not positive",
        ),
    ],
)
def test_bad_input_raises_and_leaves_graph_unchanged(call, message):
    g = PoseGraph(EXACT)
    g.add_first(0, (0.0, 0.0, 0.0), PRIOR_COV)
    g.add_node(1, 0, (1.0, 0.0, 0.5), ODO_COV)
    g.add_node(2, 1, (1.0, 0.1, 0.5), ODO_COV)
    g.add_between(0, 1, (1.1, 0.0, 0.5), ODO_COV)  # handle 3: removing it is fine
    before = _snapshot(g)
    with pytest.raises(BackendError, match=message):
        call(g)
    after = _snapshot(g)
    assert after[0] == before[0]
    np.testing.assert_array_equal(after[1], before[1])
    assert after[2:] == before[2:]
    # the graph still works and handles continue where they were
    assert g.add_node(3, 2, (1.0, 0.0, 0.0), ODO_COV) == 4


def test_bad_config_is_backend_error():
    with pytest.raises(BackendError, match="relinearize_skip"):
        PoseGraphConfig(relinearize_skip=0)
    with pytest.raises(BackendError, match="factorization"):
        PoseGraphConfig(factorization="LU")  # type: ignore[arg-type]


def test_write_g2o_accepts_str_path(tmp_path):
    g = _small_graph()
    g.write_g2o(str(tmp_path / "a.g2o"))
    assert Path(tmp_path / "a.g2o").read_text().count("EDGE_SE2") == 3


class _FailingISAM2:
    """A real iSAM2 that throws gtsam's indeterminate-system error past ``limit`` factors."""

    limit = 0
    real = gtsam.ISAM2

    def __init__(self, params: gtsam.ISAM2Params, inner: gtsam.ISAM2 | None = None) -> None:
        self._inner = inner if inner is not None else self.real(params)
        self._count = 0 if inner is None else inner.getFactorsUnsafe().size()

    def update(self, graph, values, remove=()):
        if self._count + graph.size() > self.limit:
            raise RuntimeError(
                "\nIndeterminate linear system detected while working near variable\n"
                "2 (Symbol: 2).\n"
            )
        self._count += graph.size()
        return self._inner.update(graph, values, list(remove))

    def __getattr__(self, name):
        return getattr(self._inner, name)


def test_indeterminate_with_qr_too_restores_graph_and_names_node(monkeypatch):
    g = _small_graph()
    g.update(3)
    before = _snapshot(g)
    marginal = g.marginal(2)
    _FailingISAM2.limit = g.num_factors  # any new factor makes the system "indeterminate"
    monkeypatch.setattr(gtsam, "ISAM2", _FailingISAM2)
    g._isam = _FailingISAM2(None, inner=g._isam)
    with pytest.raises(BackendError, match=r"indeterminate near node 2 .* graph left unchanged"):
        g.add_between(1, 2, (1.0, 0.0, 0.0), ODO_COV)
    monkeypatch.undo()
    after = _snapshot(g)
    assert after[0] == before[0] and after[2:] == before[2:]
    # restored from iSAM2's linearisation point with one Gauss-Newton step: solver precision
    _assert_poses_close(after[1], before[1], 1e-9)
    np.testing.assert_allclose(g.marginal(2), marginal, rtol=1e-9)
    assert g.factorization == "CHOLESKY"
    assert g.add_between(1, 2, (1.0, 0.0, 0.0), ODO_COV) == 4  # the failed call's handle
    assert g.num_factors == 5


@settings(max_examples=25, deadline=None)
@example(seed=42401008, tx=0.0, ty=0.0, tt=1.0)
@example(seed=397, tx=0.0, ty=0.0, tt=1.0)  # iSAM2 settles only to ~2e-6 here (30-300 steps)
@example(seed=397, tx=0.0, ty=1.0, tt=1.0)
@example(seed=2106, tx=0.0, ty=0.0, tt=1.0)  # small entries off by 2.4e-7 of a 1.5e-2 matrix
@given(
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    tx=st.floats(min_value=-100.0, max_value=100.0),
    ty=st.floats(min_value=-100.0, max_value=100.0),
    tt=st.floats(min_value=-math.pi, max_value=math.pi),
)
def test_rigid_world_transform_moves_estimates_and_keeps_body_frame_quantities(seed, tx, ty, tt):
    """Body-frame marginals and the gate do not depend on where the world frame is."""
    rng = np.random.default_rng(seed)
    start = gtsam.Pose2(*rng.uniform(-5.0, 5.0, size=3))
    moved = gtsam.Pose2(tx, ty, tt).compose(start)
    deltas = [gtsam.Pose2(*rng.uniform(-2.0, 2.0, size=3)) for _ in range(5)]
    closure = gtsam.Pose2(*rng.uniform(-2.0, 2.0, size=3))
    graphs = []
    for first in (start, moved):
        g = PoseGraph(EXACT)
        g.add_first(0, first, PRIOR_COV)
        for k, d in enumerate(deltas, start=1):
            g.add_node(k, k - 1, d, ODO_COV)
        g.add_between(0, 5, closure, ODO_COV)
        # A random closure can be far from the chain's end: enough Gauss-Newton steps that
        # both frames reach the optimum (5 left seed 42401008, tt = 1 short of it).
        g.update(30)
        graphs.append(g)
    a, b = graphs
    world = gtsam.Pose2(tx, ty, tt)
    for k in a.nodes():
        expected = world.compose(a.estimate(k))
        assert b.estimate(k).equals(expected, 1e-5)
    # iSAM2's Gauss-Newton steps settle to a few 1e-6 (seed 397: 2e-6 after 30, 100 or 300
    # steps), so the estimates agree to 1e-5 and quantities linearised at them to ~1e-4 of
    # their scale (an entry near 0 only to that share of the matrix's largest: seed 2106).
    ma, mb = a.joint_marginal(1, 4), b.joint_marginal(1, 4)
    np.testing.assert_allclose(ma, mb, rtol=1e-4, atol=1e-4 * float(np.abs(mb).max()))
    z = gtsam.Pose2(*rng.uniform(-2.0, 2.0, size=3))
    assert a.mahalanobis_gate(2, 4, z, ODO_COV).d2 == pytest.approx(
        b.mahalanobis_gate(2, 4, z, ODO_COV).d2, rel=1e-4
    )


def test_replace_factors_in_one_update_equals_building_with_new_measurements():
    cov = np.diag([0.01, 0.01, 0.001])
    g = PoseGraph(PoseGraphConfig(relinearize_threshold=0.0, relinearize_skip=1))
    g.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-6)
    h1 = g.add_node(1, 0, (1.0, 0.0, 0.1), cov)
    h2 = g.add_node(2, 1, (1.0, 0.2, 0.0), cov)
    g.add_between(0, 2, (2.1, 0.3, 0.1), cov)
    new = g.replace_factors([(h1, (1.05, 0.0, 0.1), cov), (h2, (1.0, 0.25, 0.0), cov * 2)])
    g.update(5)
    ref = PoseGraph(PoseGraphConfig(relinearize_threshold=0.0, relinearize_skip=1))
    ref.add_first(0, (0.0, 0.0, 0.0), np.eye(3) * 1e-6)
    ref.add_node(1, 0, (1.05, 0.0, 0.1), cov)
    ref.add_node(2, 1, (1.0, 0.25, 0.0), cov * 2)
    ref.add_between(0, 2, (2.1, 0.3, 0.1), cov)
    ref.update(5)
    assert len(new) == 2 and g.num_factors == 4
    assert np.allclose(g.estimates(), ref.estimates(), atol=1e-6)
    assert np.allclose(g.marginal(2), ref.marginal(2), rtol=1e-6)
    with pytest.raises(BackendError, match="twice"):
        g.replace_factors([(new[0], (1.0, 0.0, 0.0), cov), (new[0], (1.0, 0.0, 0.0), cov)])
    with pytest.raises(BackendError):
        g.replace_factors([(new[0], (np.nan, 0.0, 0.0), cov)])
    assert g.num_factors == 4
