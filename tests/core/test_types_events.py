"""Core data types and the time-ordered event stream."""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.core import (
    Calibration,
    CameraStream,
    FrameEvent,
    GroundTruth,
    ImuEvent,
    ImuSeries,
    PinholeCamera,
    Sequence,
    Trajectory,
    event_stream,
    so3,
)


def _sequence(t_offset_ns: int = 0) -> Sequence:
    """A tiny hand-made sequence (constant velocity along x) standing in for real data."""
    t_imu = np.arange(0, 1_000_000_001, 5_000_000, dtype=np.int64)  # 200 Hz, 1 s
    n = t_imu.size
    imu = ImuSeries(t_imu, np.zeros((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1)))
    t_cam = np.arange(0, 1_000_000_001, 50_000_000, dtype=np.int64) + t_offset_ns
    frames = np.zeros((len(t_cam), 4, 4), dtype=np.uint8)
    cam = CameraStream(t_cam, lambda k: frames[k], 4, 4)
    calib = Calibration(np.eye(4), PinholeCamera(4, 4, 2.0, 2.0, 1.5, 1.5), t_offset_ns=t_offset_ns)
    p = np.stack([t_imu / 1e9, np.zeros(n), np.zeros(n)], axis=1)
    gt = GroundTruth(
        Trajectory(t_imu, p, np.tile([0, 0, 0, 1.0], (n, 1))),
        v_W=np.tile([1.0, 0, 0], (n, 1)),
        gyro_bias=np.zeros((n, 3)),
        accel_bias=np.tile([0.1, 0, 0], (n, 1)),
    )
    return Sequence("test/hand-made", imu, cam, calib, gt, {"dataset": "test"})


def test_event_stream_is_time_ordered_and_complete():
    seq = _sequence()
    events = list(event_stream(seq))
    t = [e.t_ns for e in events]
    assert t == sorted(t)
    assert sum(isinstance(e, ImuEvent) for e in events) == len(seq.imu)
    frames = [e for e in events if isinstance(e, FrameEvent)]
    assert len(frames) == len(seq.camera)
    # at equal stamps the IMU sample comes first, so a frame sees all IMU data up to its time
    i = events.index(frames[1])
    assert isinstance(events[i - 1], ImuEvent) and events[i - 1].t_ns == frames[1].t_ns


def test_event_stream_uses_calibrated_offset_and_truncates():
    seq = _sequence(t_offset_ns=2_000_000)
    frames = [e for e in event_stream(seq) if isinstance(e, FrameEvent)]
    assert frames[0].t_cam_ns == 2_000_000 and frames[0].t_ns == 0
    cut = list(event_stream(seq, t_end_ns=500_000_000))
    assert max(e.t_ns for e in cut) == 500_000_000


def test_initial_state_from_groundtruth():
    seq = _sequence()
    s = seq.initial_state(250_000_000)
    np.testing.assert_allclose(s.T_W_I[:3, 3], [0.25, 0, 0])
    np.testing.assert_allclose(s.v_W, [1.0, 0, 0])
    np.testing.assert_allclose(s.accel_bias, [0.1, 0, 0])
    assert s.source == "groundtruth"


def test_sequence_is_frozen_and_meta_read_only():
    seq = _sequence()
    with pytest.raises(TypeError):
        seq.meta["x"] = 1  # type: ignore[index]
    with pytest.raises(ValueError):
        seq.imu.gyro[0, 0] = 1.0


def test_vehicle_forward_axis_is_read_from_meta_and_normalised():
    from vio_bench.core import VEHICLE_FORWARD_KEY

    seq = _sequence()
    assert seq.vehicle_forward_axis() is None
    car = seq.with_(meta={VEHICLE_FORWARD_KEY: [0.0, 2.0, 0.0]})
    np.testing.assert_array_equal(car.vehicle_forward_axis(), [0.0, 1.0, 0.0])
    for bad in ([0.0, 0.0, 0.0], [1.0, 0.0], "x", [np.nan, 1.0, 0.0]):
        with pytest.raises(ValueError, match=VEHICLE_FORWARD_KEY):
            seq.with_(meta={VEHICLE_FORWARD_KEY: bad}).vehicle_forward_axis()


def test_calibration_rejects_non_rotation():
    with pytest.raises(ValueError, match="orthonormal"):
        Calibration(np.diag([1.0, 1.0, 2.0, 1.0]), PinholeCamera(4, 4, 1, 1, 1, 1))


def test_camera_scaled_keeps_field_of_view():
    cam = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
    half = cam.scaled(320, 240)
    assert half.fx == 250.0 and half.cx == pytest.approx(159.5)


def test_camera_select_reindexes_loader():
    seq = _sequence()
    sub = seq.camera.select(np.array([2, 5]))
    assert len(sub) == 2 and sub.t_ns[1] == seq.camera.t_ns[5]
    assert so3.is_rotation(seq.calib.T_I_C[:3, :3])
