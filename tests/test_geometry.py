"""Pose2 covariance helpers of hsslam.geometry."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hsslam.backend import PoseGraph
from hsslam.errors import AssociationError
from hsslam.geometry import relative_covariance

FACTOR_COV = np.array([[4.0, 0.5, 0.1], [0.5, 2.0, -0.05], [0.1, -0.05, 0.01]])


def _chain(prior_cov: np.ndarray) -> PoseGraph:
    graph = PoseGraph()
    graph.add_first(0, (100.0, -20.0, 0.7), prior_cov)
    graph.add_node(1, 0, (300.0, 40.0, 1.2), FACTOR_COV)
    graph.update()
    return graph


@pytest.mark.parametrize("heading_var", [1e-6, 0.05, 0.5])
def test_relative_covariance_of_a_chain_is_its_factor(heading_var: float) -> None:
    """Whatever the anchor's uncertainty, node 1 relative to node 0 is as uncertain as the
    one factor between them; the marginal of node 1 grows with the anchor's heading."""
    graph = _chain(np.diag([9.0, 1.0, heading_var]))
    rel = relative_covariance(graph.estimate(0), graph.estimate(1), graph.joint_marginal(0, 1))
    assert np.allclose(rel, FACTOR_COV, rtol=1e-6, atol=1e-9)
    lever = 300.0**2 + 40.0**2  # the heading error swings node 1 on this lever (m^2)
    assert np.trace(graph.marginal(1)[:2, :2]) > heading_var * lever


def test_a_second_path_shrinks_the_relative_covariance() -> None:
    graph = _chain(np.diag([1.0, 1.0, 0.1]))
    graph.add_between(0, 1, (300.0, 40.0, 1.2), FACTOR_COV)
    graph.update()
    rel = relative_covariance(graph.estimate(0), graph.estimate(1), graph.joint_marginal(0, 1))
    assert np.allclose(rel, FACTOR_COV / 2, rtol=1e-6, atol=1e-9)


def test_relative_covariance_refuses_a_bad_joint() -> None:
    with pytest.raises(AssociationError, match=r"joint: expected a finite 6x6 covariance"):
        relative_covariance(gtsam.Pose2(), gtsam.Pose2(), np.eye(3))


def test_node_measurement_is_relative_measurement_of_the_local_covariance() -> None:
    """relative_measurement (a record's additive covariance) is node_measurement after the
    one conversion, to the bit; the frontend's kept round trip moves a local covariance by
    rounding only."""
    from hsslam.geometry import additive_to_local, node_measurement, relative_measurement
    from hsslam.slam.frontend import _through_additive

    odo = np.array([40.0, 12.0, 2.0])
    additive = np.array([[0.9, 0.2, 0.01], [0.2, 0.4, -0.02], [0.01, -0.02, 0.003]])
    args = (0.6, -2.4, 1e-4, 2e-4)
    z1, r1 = relative_measurement(odo, additive, *args)
    z2, r2 = node_measurement(odo, additive_to_local(additive, odo[2]), *args)
    assert z1.equals(z2, 0.0) and np.array_equal(r1, r2)
    local = additive_to_local(additive, odo[2])
    again = _through_additive(local, odo[2])
    np.testing.assert_allclose(again, local, rtol=1e-14, atol=1e-17)
    with pytest.raises(AssociationError, match="cov_local: expected a finite 3x3"):
        node_measurement(odo, np.eye(2), *args)
