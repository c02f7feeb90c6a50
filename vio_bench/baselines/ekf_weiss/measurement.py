"""The scaled visual pose measurement: prediction, residual and Jacobian.

The monocular odometry reports the camera pose ``T_V_C`` in its own visual frame V, whose
translation is in VO units. After Weiss & Siegwart (ICRA 2012, eq. 13-16) the model is

    p_V_C = p_V_0 + lambda * (R_V_W @ (p_W_C(t - t_d) - c_W) + p_V_W),
    R_V_C = R_V_W @ R_W_C(t - t_d),
    p_W_C = p_W + R_W_I @ p_I_C,   R_W_C = R_W_I @ R_I_C,

with ``lambda`` the visual scale (VO units per metre), ``(R_V_W, p_V_W)`` the metric drift of
the visual frame, ``(c_W, p_V_0)`` constants set when the frame is anchored (the camera
position then, in W, and its VO position). With ``c_W = p_V_0 = 0`` this is Weiss's model;
the anchor constants make the scale and the frame rotation act on the displacement since the
anchor instead of on the position relative to the origins: far from them (a car 500 m
down the road) a small scale or rotation error of the frame would otherwise be a large
position offset, and its uncertainty would be spent on the offset instead of on the motion.
In the calibrating variant ``t_d`` is the residual clock offset (Li & Mourikis, IJRR 2014):
the camera pose at ``t - t_d`` is extrapolated from the state at ``t`` with the current
velocity and body rate.

Convention: residual order ``(position (3) in VO units, rotation (3) in C)``; the rotation
residual is ``Log(R_V_C_pred^T @ R_V_C_meas)``; Jacobians are w.r.t. the error state of
``state.StateLayout``.
"""

from __future__ import annotations

import numpy as np

from vio_bench.baselines.ekf_weiss.lie import exp3, log3, skew
from vio_bench.baselines.ekf_weiss.state import NominalState, StateLayout


def predict_pose(x: NominalState, omega_I: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted VO camera pose.

    Args:
        x: nominal state.
        omega_I: ``(3,)`` bias-corrected body rate at the frame, rad/s (used with ``t_d``).

    Returns:
        ``(p_V_C (3,), R_V_C (3, 3))``.
    """
    tau = -x.t_d
    R = x.R_W_I
    wxp = np.cross(omega_I, x.p_I_C)
    p_W_C = x.p_W + R @ x.p_I_C + tau * (x.v_W + R @ wxp)
    R_W_C = R @ x.R_I_C @ exp3(tau * (x.R_I_C.T @ omega_I))
    return x.p_V_0 + x.lam * (x.R_V_W @ (p_W_C - x.c_W) + x.p_V_W), x.R_V_W @ R_W_C


def pose_residual(
    x: NominalState, omega_I: np.ndarray, p_V_C: np.ndarray, R_V_C: np.ndarray
) -> np.ndarray:
    """``(6,)`` residual of a measured pose ``(p_V_C (3,), R_V_C (3, 3))`` against the state."""
    p_hat, R_hat = predict_pose(x, omega_I)
    return np.concatenate([p_V_C - p_hat, log3(R_hat.T @ R_V_C)])


def pose_jacobian(x: NominalState, layout: StateLayout, omega_I: np.ndarray) -> np.ndarray:
    """``(6, layout.dim)`` Jacobian of the predicted pose w.r.t. the error state.

    First order in the error state; the ``t_d`` extrapolation is kept to first order in
    ``t_d`` (its effect on the rotation Jacobians through ``Exp(tau w_C)`` is included).
    """
    L = layout
    H = np.zeros((6, L.dim))
    lam, R, Rvw = x.lam, x.R_W_I, x.R_V_W
    tau = -x.t_d
    w_C = x.R_I_C.T @ omega_I
    wxp = np.cross(omega_I, x.p_I_C)
    d_W = x.p_W + R @ x.p_I_C + tau * (x.v_W + R @ wxp) - x.c_W  # camera from the anchor
    A = lam * Rvw
    H[0:3, L.P] = A
    H[0:3, L.V] = tau * A
    H[0:3, L.TH] = -A @ R @ (skew(x.p_I_C) + tau * skew(wxp))
    H[0:3, L.BG] = tau * A @ R @ skew(x.p_I_C)
    H[0:3, L.LAM] = (Rvw @ d_W + x.p_V_W)[:, None]
    H[0:3, L.TH_VW] = -A @ skew(d_W)
    H[0:3, L.P_VW] = lam * np.eye(3)

    E_T = exp3(tau * w_C).T
    R_C_I = x.R_I_C.T
    H[3:6, L.TH] = E_T @ R_C_I
    H[3:6, L.BG] = -tau * R_C_I
    H[3:6, L.TH_VW] = E_T @ R_C_I @ R.T
    if layout.calib:
        H[0:3, L.P_IC] = A @ R @ (np.eye(3) + tau * skew(omega_I))
        H[0:3, L.TD] = -(A @ (x.v_W + R @ wxp))[:, None]
        # Exp(tau w_C) turns with R_I_C, so the extrinsic error passes through unchanged
        H[3:6, L.TH_IC] = np.eye(3)
        H[3:6, L.TD] = -w_C[:, None]
    return H
