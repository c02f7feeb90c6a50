"""The covariance of the pose the EKF reports, in the convention of
:mod:`vio_bench.core.covariance` (world-frame ``[dtheta_W, dp_W]``).

The reported pose is the nominal body frame ``T_W_B = T_W_I @ T_I_C @ inv(T_I_C_nominal)``
(:mod:`~vio_bench.baselines.ekf_weiss.estimator`): the IMU pose itself for ``ekf-weiss``, and
what the camera estimate implies through the nominal calibration for ``ekf-weiss-calib``.

Convention of the filter's errors (:mod:`~vio_bench.baselines.ekf_weiss.state`):
``p_W = p + dp`` (world), ``R_W_I = R @ Exp(dtheta)`` (body, on the right), and likewise
``p_I_C = p_IC + dp_IC``, ``R_I_C = R_IC @ Exp(dtheta_IC)``. To first order, with
``w = R_IC_nom.T @ p_IC_nom`` and ``u = p_IC - R_IC @ w`` (the origin of B in I),

    dtheta_W = R_WI @ dtheta + R_WI @ R_IC @ dtheta_IC
    dp_W     = dp - R_WI @ skew(u) @ dtheta + R_WI @ dp_IC + R_WI @ R_IC @ skew(w) @ dtheta_IC

so the pose covariance is ``J @ P @ J.T`` with ``J`` the ``(6, n)`` matrix of these terms.
Without calibration states ``u = 0`` and it reduces to the body-to-world rotation
(:func:`vio_bench.core.covariance.world_from_body_rotation`). The time offset, scale and
visual-frame states do not enter the reported pose (they enter the measurements).
"""

from __future__ import annotations

import numpy as np

from vio_bench.baselines.ekf_weiss.lie import skew
from vio_bench.baselines.ekf_weiss.state import NominalState, StateLayout


def pose_jacobian(x: NominalState, L: StateLayout, T_I_C_nom: np.ndarray) -> np.ndarray:
    """``(6, L.dim)`` Jacobian of the reported pose's world-frame error by the error state.

    Args:
        x: the nominal state (after the frame's update).
        L: its error-state layout.
        T_I_C_nom: ``(4, 4)`` nominal camera-IMU extrinsic.
    """
    J = np.zeros((6, L.dim))
    R = x.R_W_I
    J[0:3, L.TH] = R
    J[3:6, L.P] = np.eye(3)
    if L.calib:
        R_nom, p_nom = T_I_C_nom[:3, :3], T_I_C_nom[:3, 3]
        w = R_nom.T @ p_nom
        u = x.p_I_C - x.R_I_C @ w
        RR = R @ x.R_I_C
        J[0:3, L.TH_IC] = RR
        J[3:6, L.TH] = -R @ skew(u)
        J[3:6, L.P_IC] = R
        J[3:6, L.TH_IC] = RR @ skew(w)
    return J


def reported_pose_covariance(x: NominalState, P: np.ndarray, L: StateLayout,
                             T_I_C_nom: np.ndarray) -> np.ndarray:
    """``(6, 6)`` covariance of the reported pose (module convention), symmetric."""
    J = pose_jacobian(x, L, T_I_C_nom)
    cov = J @ P @ J.T
    return 0.5 * (cov + cov.T)
