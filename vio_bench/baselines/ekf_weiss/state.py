"""Error-state layout and nominal state of the loosely coupled EKF after Weiss & Siegwart.

The filter keeps a *nominal* state (positions, velocities, unit quaternions, biases, scale)
and a Gaussian over a small *error* state around it. Rotations are never updated additively:
each error rotation is a 3-vector ``dtheta`` applied on the right of its nominal rotation,
``R = R_nominal @ Exp(dtheta)``, and folded in multiplicatively after every update.

Convention: ``R_W_I`` maps IMU-frame vectors into W; ``R_V_W`` maps W into the visual frame V
of the monocular odometry (its first keyframe's camera frame, arbitrary scale);
``p_V_W`` is the metric offset of the visual frame in V's axes (see ``measurement``);
``c_W`` and ``p_V_0`` are the constants of the last anchoring (a world point and the VO
position it corresponds to), about which the visual frame's scale and rotation act; ``T_I_C``
is the camera pose in the IMU frame; ``t_d`` (s) is the camera-minus-IMU clock offset left
over after the nominal calibration, so a frame stamped ``t`` (IMU clock per the calibration)
was captured at ``t - t_d``; ``h`` (m) is the camera's height above a locally flat ground
(ground vehicles only, :mod:`~vio_bench.baselines.ekf_weiss.ground`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StateLayout:
    """Index ranges of the error-state blocks.

    Attributes:
        calib: whether the camera-IMU extrinsic and time offset are states.
        ground: whether the camera's height above the ground is a state.

    The order is ``dp(3) dv(3) dtheta(3) dbg(3) dba(3) dlambda(1) dtheta_VW(3) dp_VW(3)``,
    with ``calib`` then ``dp_IC(3) dtheta_IC(3) dt_d(1)``, and with ``ground`` last ``dh(1)``:
    22 to 30 entries.
    """

    calib: bool = False
    ground: bool = False

    P = slice(0, 3)
    V = slice(3, 6)
    TH = slice(6, 9)
    BG = slice(9, 12)
    BA = slice(12, 15)
    LAM = slice(15, 16)
    TH_VW = slice(16, 19)
    P_VW = slice(19, 22)
    P_IC = slice(22, 25)
    TH_IC = slice(25, 28)
    TD = slice(28, 29)

    IMU_DIM = 15

    @property
    def GH(self) -> slice:
        """The ground-height block (only meaningful with ``ground``)."""
        start = 29 if self.calib else 22
        return slice(start, start + 1)

    @property
    def dim(self) -> int:
        return (29 if self.calib else 22) + int(self.ground)

    def rotation_blocks(self) -> list[slice]:
        """Blocks that are rotation errors (they get the reset Jacobian after injection)."""
        blocks = [self.TH, self.TH_VW]
        if self.calib:
            blocks.append(self.TH_IC)
        return blocks


class NominalState:
    """Nominal (best-guess) state the error state is defined around.

    Mutable on purpose: it is advanced at IMU rate (hundreds of times a second), where
    allocating a new frozen object per sample would dominate the run time. It is private to
    one filter; the filter hands out copies.

    Attributes:
        t_ns: state time (IMU clock).
        p_W: ``(3,)`` IMU position in W, m.   v_W: ``(3,)`` velocity in W, m/s.
        R_W_I: ``(3, 3)`` attitude.           bg, ba: ``(3,)`` gyro (rad/s), accel (m/s^2) bias.
        lam: visual scale (VO units per metre).
        R_V_W: ``(3, 3)``, p_V_W: ``(3,)`` metric pose of W in the visual frame, relative to
            the anchor.
        c_W: ``(3,)`` anchor point in W, m; p_V_0: ``(3,)`` VO position at the anchor, VO
            units. Constants between anchorings, not error states (both zero: the visual
            frame acts about W's origin).
        p_I_C: ``(3,)``, R_I_C: ``(3, 3)`` camera-IMU extrinsic.
        t_d: residual time offset, s.
        h: camera height above the ground, m (0 until the first ground measurement).
    """

    __slots__ = (
        "t_ns", "p_W", "v_W", "R_W_I", "bg", "ba", "lam", "R_V_W", "p_V_W", "c_W", "p_V_0",
        "p_I_C", "R_I_C", "t_d", "h",
    )

    def __init__(
        self,
        t_ns: int,
        p_W: np.ndarray,
        v_W: np.ndarray,
        R_W_I: np.ndarray,
        bg: np.ndarray,
        ba: np.ndarray,
        T_I_C: np.ndarray,
    ) -> None:
        self.t_ns = int(t_ns)
        self.p_W = np.array(p_W, dtype=float)
        self.v_W = np.array(v_W, dtype=float)
        self.R_W_I = np.array(R_W_I, dtype=float)
        self.bg = np.array(bg, dtype=float)
        self.ba = np.array(ba, dtype=float)
        self.lam = 1.0
        self.R_V_W = np.eye(3)
        self.p_V_W = np.zeros(3)
        self.c_W = np.zeros(3)
        self.p_V_0 = np.zeros(3)
        self.p_I_C = np.array(T_I_C[:3, 3], dtype=float)
        self.R_I_C = np.array(T_I_C[:3, :3], dtype=float)
        self.t_d = 0.0
        self.h = 0.0

    def copy(self) -> NominalState:
        out = NominalState.__new__(NominalState)
        for name in self.__slots__:
            v = getattr(self, name)
            setattr(out, name, v.copy() if isinstance(v, np.ndarray) else v)
        return out

    def T_W_I(self) -> np.ndarray:
        """``(4, 4)`` IMU pose in W."""
        T = np.eye(4)
        T[:3, :3] = self.R_W_I
        T[:3, 3] = self.p_W
        return T

    def T_I_C(self) -> np.ndarray:
        """``(4, 4)`` camera pose in the IMU frame."""
        T = np.eye(4)
        T[:3, :3] = self.R_I_C
        T[:3, 3] = self.p_I_C
        return T

    def T_W_C(self) -> np.ndarray:
        """``(4, 4)`` camera pose in W."""
        return self.T_W_I() @ self.T_I_C()

    def as_vector(self) -> np.ndarray:
        """All numbers of the state flattened (for NaN checks)."""
        return np.concatenate(
            [
                self.p_W, self.v_W, self.R_W_I.ravel(), self.bg, self.ba, [self.lam],
                self.R_V_W.ravel(), self.p_V_W, self.c_W, self.p_V_0, self.p_I_C,
                self.R_I_C.ravel(), [self.t_d, self.h],
            ]
        )
