"""Running a trained model over whole sequences: composed poses, world poses, validation ATE.

The model is causal and its state is carried from chunk to chunk, so predicting in chunks of
any length gives the same poses as the frame-by-frame estimator (to float rounding).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq

import numpy as np

from vio_bench.core.trajectory import Trajectory
from vio_bench.learned.data import SequenceArrays, collate, make_window


def batch_inputs(batch, device: str = "cpu") -> dict:
    """Keyword arguments of ``VINet.forward`` from a :class:`~.data.WindowBatch`."""
    return {
        "images": batch.images.to(device),
        "imu": batch.imu.to(device),
        "imu_len": batch.imu_len.to(device),
        "gyro_rotvec": batch.gyro_rotvec.to(device),
        "imu_delta": None if batch.imu_delta is None else batch.imu_delta.to(device),
        "camera": None if batch.camera is None else batch.camera.to(device),
    }


def start_state(model, arr: SequenceArrays):
    """The model's state at frame 0 of ``arr``: fresh, with the ground-truth velocity and
    gravity of frame 0 for a model with ``imu_translation`` (``None`` for any other, which
    then starts fresh by itself).

    Raises:
        ValueError: ``imu_translation`` and ``arr`` without ground truth.
    """
    if not model.cfg.imu_translation:
        return None
    import torch

    if arr.v_I is None or arr.g_I is None:
        raise ValueError(f"{arr.id}: imu_translation needs the start velocity (ground truth)")
    return model.initial_state(1, None, torch.from_numpy(arr.v_I[:1]),
                               torch.from_numpy(arr.g_I[:1]))


def predict_arrays(model, arr: SequenceArrays, chunk: int = 64) -> np.ndarray:
    """Composed poses of a whole sequence from a fresh state.

    Args:
        model: a :class:`~vio_bench.learned.model.VINet` (put in eval mode here).
        arr: the sequence's arrays (images required).
        chunk: pairs per forward call.

    Returns:
        ``(M, 4, 4)`` float64 ``T_I0_I(k)``, the identity at frame 0.
    """
    import torch

    model.eval()
    M = len(arr)
    out = [np.eye(4)]
    state = start_state(model, arr)
    with torch.no_grad():
        for k0 in range(0, M - 1, chunk):
            n = min(chunk, M - 1 - k0)
            batch = collate([make_window(arr, k0, n)])
            pred, state = model(**batch_inputs(batch), state=state)
            out.extend(pred.poses[0].cpu().numpy())
    return np.stack(out)


def world_poses(T_W_I0: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``T_W_I(k) = T_W_I0 @ T_I0_I(k)``, ``(M, 4, 4)``."""
    return np.asarray(T_W_I0)[None] @ np.asarray(poses)


def ate_no_alignment(t_ns: np.ndarray, T_est: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """ATE translation RMSE (m) and rotation RMSE (deg) without alignment."""
    from vio_bench.metrics import ate

    est = Trajectory.from_matrices(t_ns, T_est)
    ref = Trajectory.from_matrices(t_ns, T_ref)
    res = ate(est, ref, alignment="none")
    return float(res.trans.rmse), float(res.rot.rmse)


def evaluate_arrays(model, arrays: Seq[SequenceArrays], chunk: int = 64) -> dict:
    """Validation ATE (no alignment, started at the ground-truth first pose) of each sequence.

    Returns:
        ``{"ate_m": mean, "rot_deg": mean, "per_sequence": {id: {"ate_m", "rot_deg"}}}``.
    """
    per = {}
    for arr in arrays:
        if arr.T_W_I is None:
            continue
        T = world_poses(arr.T_W_I[0], predict_arrays(model, arr, chunk))
        a, r = ate_no_alignment(arr.t_ns, T, arr.T_W_I)
        per[arr.id] = {"ate_m": a, "rot_deg": r}
    if not per:
        return {"ate_m": float("nan"), "rot_deg": float("nan"), "per_sequence": {}}
    return {
        "ate_m": float(np.mean([v["ate_m"] for v in per.values()])),
        "rot_deg": float(np.mean([v["rot_deg"] for v in per.values()])),
        "per_sequence": per,
    }
