"""The non-holonomic constraint of a wheeled ground vehicle as a pseudo-measurement.

A car neither slides sideways nor lifts off: in its own frame its velocity has no component
across its forward axis. The filter fuses this as a measurement of zero (with noise that
covers tyre slip, suspension and the lever arm between the IMU and the rear axle) on the two
components of the IMU velocity orthogonal to the forward axis:

    h = B @ R_W_C^T @ v_W,   R_W_C = R_W_I @ R_I_C,

with ``B`` (2x3) an orthonormal basis of the plane orthogonal to the forward axis, expressed
in the camera frame. The forward axis is declared in the nominal IMU frame and carried into
the camera frame once through the nominal extrinsic (``f_C = R_I_C_nom^T f_I``): the camera
and the vehicle are one rigid body, so in the calibrating variant, whose extrinsic rotation
is a state, the constraint follows the estimated IMU axes instead of assuming the nominal
ones. Without calibration states ``R_I_C`` is the nominal one and ``h`` is simply the IMU
velocity across the declared axis.

Convention: the error state of ``state.StateLayout`` (rotations perturbed on the right), so
``dh/dtheta = B R_I_C^T skew(u_I)`` with ``u_I = R_W_I^T v_W``, and
``dh/dtheta_IC = B skew(u_C)`` with ``u_C = R_I_C^T u_I``.
"""

from __future__ import annotations

import numpy as np

from vio_bench.baselines.ekf_weiss.lie import skew
from vio_bench.baselines.ekf_weiss.state import NominalState, StateLayout


def orthogonal_basis(axis: np.ndarray) -> np.ndarray:
    """``(2, 3)`` orthonormal rows spanning the plane orthogonal to the unit ``axis``."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    b1 = np.cross(a, helper)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(a, b1)])


def cross_basis_in_camera(forward_I: np.ndarray, R_I_C_nominal: np.ndarray) -> np.ndarray:
    """The constraint basis ``B`` in the camera frame for a forward axis in the IMU frame."""
    return orthogonal_basis(np.asarray(R_I_C_nominal).T @ np.asarray(forward_I, dtype=float))


def cross_velocity(x: NominalState, B_C: np.ndarray) -> np.ndarray:
    """``(2,)`` predicted velocity across the forward axis, m/s."""
    return B_C @ (x.R_W_I @ x.R_I_C).T @ x.v_W


def cross_velocity_jacobian(x: NominalState, layout: StateLayout, B_C: np.ndarray) -> np.ndarray:
    """``(2, layout.dim)`` Jacobian of :func:`cross_velocity` w.r.t. the error state."""
    u_I = x.R_W_I.T @ x.v_W
    H = np.zeros((2, layout.dim))
    H[:, layout.V] = B_C @ x.R_I_C.T @ x.R_W_I.T
    H[:, layout.TH] = B_C @ x.R_I_C.T @ skew(u_I)
    if layout.calib:
        H[:, layout.TH_IC] = B_C @ skew(x.R_I_C.T @ u_I)
    return H
