"""PoseCollector: poses with or without covariance, never a mix."""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.estimator.output import PoseCollector


def test_covariances_go_into_the_estimate():
    out = PoseCollector()
    for k in range(3):
        out.add(k, np.eye(3), [k, 0, 0], cov=np.eye(6) * (k + 1))
    est = out.estimate()
    assert est.pose_covariance.shape == (3, 6, 6)
    assert est.pose_covariance[2, 5, 5] == 3.0
    plain = PoseCollector()
    plain.add(0, np.eye(3), np.zeros(3))
    assert plain.estimate().pose_covariance is None


@pytest.mark.parametrize("first_has_cov", [True, False])
def test_mixing_poses_with_and_without_covariance_is_an_error(first_has_cov):
    out = PoseCollector()
    out.add(0, np.eye(3), np.zeros(3), cov=np.eye(6) if first_has_cov else None)
    with pytest.raises(ValueError, match="give every pose a covariance or none"):
        out.add(1, np.eye(3), np.zeros(3), cov=None if first_has_cov else np.eye(6))
    assert len(out) == 1


def test_a_covariance_of_another_shape_is_an_error():
    with pytest.raises(ValueError, match=r"must be \(6, 6\)"):
        PoseCollector().add(0, np.eye(3), np.zeros(3), cov=np.eye(3))
