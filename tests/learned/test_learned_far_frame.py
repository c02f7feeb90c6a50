"""The far frame (``far_gap``): the derotation warp, the correction head, the carried history."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vio_bench.core import so3
from vio_bench.core.errors import ConfigError
from vio_bench.learned import far_frame
from vio_bench.learned import geometry as lie
from vio_bench.learned.config import preset_config
from vio_bench.learned.model import VINet


def _smooth_image(H, W, seed=0):
    """A smooth random texture (low frequencies only), ``(H, W)`` float in 0..255."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    img = np.zeros((H, W))
    for _ in range(6):
        fx, fy, ph = rng.uniform(0.02, 0.12), rng.uniform(0.02, 0.12), rng.uniform(0, 6.3)
        img += np.sin(fx * x + fy * y + ph)
    return 127.5 + 20.0 * img


def test_derotate_undoes_a_pure_rotation_of_the_camera():
    import cv2

    H, W = 96, 128
    K = np.array([[110.0, 0, 63.5], [0, 105.0, 47.5], [0, 0, 1]])
    R_I_C = so3.exp(np.array([1.2, -0.3, 0.4]))  # a camera mounted at an angle
    R_far_cur = so3.exp(np.array([0.02, -0.05, 0.03]))  # body rotation far -> cur
    cur = _smooth_image(H, W)
    # a far camera rotated by R_Cfar_Ccur sees at u' = K R K^-1 u what cur sees at u
    R_c = R_I_C.T @ R_far_cur @ R_I_C
    Hm = K @ R_c @ np.linalg.inv(K)
    far = cv2.warpPerspective(cur, Hm, (W, H), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
    camera = torch.from_numpy(far_frame.camera_matrices(K, R_I_C))[None]
    out = far_frame.derotate(torch.from_numpy(far)[None, None],
                             torch.from_numpy(R_far_cur)[None, None], camera)[0, 0].numpy()
    inner = (slice(16, H - 16), slice(16, W - 16))
    err = np.abs(out - cur)[inner]
    assert err.mean() < 0.5 and err.max() < 3.0
    assert np.abs(far - cur)[inner].mean() > 5.0  # the rotation was visible
    same = far_frame.derotate(torch.from_numpy(cur)[None, None],
                              torch.eye(3, dtype=torch.float64)[None, None], camera)
    torch.testing.assert_close(same[0, 0], torch.from_numpy(cur).float())


def test_far_rotations_compose_the_last_gap_pairs():
    g = torch.Generator().manual_seed(3)
    rv = torch.randn(2, 7, 3, generator=g, dtype=torch.float64) * 0.1
    R = far_frame.far_rotations(3, rv, 5)
    E = lie.so3_exp(rv)
    for t in range(5):
        torch.testing.assert_close(R[:, t], E[:, t] @ E[:, t + 1] @ E[:, t + 2])


def test_translation_correction_moves_the_end_position_in_the_end_frame():
    g = torch.Generator().manual_seed(4)
    xi = torch.randn(3, 6, generator=g, dtype=torch.float64) * 0.2
    delta = torch.randn(3, 3, generator=g, dtype=torch.float64) * 0.05
    T0, T1 = lie.se3_exp(xi), lie.se3_exp(far_frame.translation_correction(xi, delta))
    torch.testing.assert_close(T1[:, :3, :3], T0[:, :3, :3])
    moved = (T0[:, :3, :3].transpose(-1, -2) @ (T1[:, :3, 3] - T0[:, :3, 3])[..., None])[..., 0]
    torch.testing.assert_close(moved, delta)


def _inputs(cfg, B=2, T=6, L=10, seed=0):
    g = torch.Generator().manual_seed(seed)
    H, W = cfg.input_hw
    images = torch.randint(0, 256, (B, T + 1, H, W), generator=g, dtype=torch.uint8)
    imu = torch.randn(B, T, L, 6, generator=g)
    imu[..., 3:] += 9.81
    gyro = torch.randn(B, T, 3, generator=g) * 0.05
    K = np.array([[40.0, 0, 19.5], [0, 38.0, 15.5], [0, 0, 1]])
    cam = torch.from_numpy(far_frame.camera_matrices(K, so3.exp(np.array([1.5, 0.0, 0.1]))))
    return images, imu, torch.full((B, T), L), gyro, cam[None].expand(B, 2, 3, 3)


def _far_model(gap=3, random_head=True):
    torch.manual_seed(0)
    m = VINet(preset_config("tiny", "vinet", far_gap=gap))
    torch.nn.init.normal_(m.head.weight, std=0.5)
    if random_head:
        torch.nn.init.normal_(m.far_head[2].weight, std=0.5)
    return m.eval()


def test_far_model_frame_by_frame_equals_window_and_reset_restarts_the_history():
    m = _far_model()
    images, imu, imu_len, gyro, cam = _inputs(m.cfg, T=6)
    with torch.no_grad():
        whole, s_end = m(images, imu, imu_len, gyro, camera=cam)
        s, xs = None, []
        for t in range(6):
            o, s = m(images[:, t:t + 2], imu[:, t:t + 1], imu_len[:, t:t + 1],
                     gyro[:, t:t + 1], state=s, camera=cam)
            xs.append(o.xi)
    torch.testing.assert_close(torch.cat(xs, 1), whole.xi)
    torch.testing.assert_close(s.far.poses, s_end.far.poses)
    assert s_end.far.frames.shape == (2, 2, *m.cfg.input_hw)
    assert torch.equal(s_end.far.frames, images[:, -3:-1])
    r = s_end.reset(torch.tensor([True, False]))
    assert r.far.valid.tolist() == [False, True]
    with torch.no_grad():  # a reset lane runs as a fresh one
        fresh, _ = m(images[:1, :3], imu[:1, :2], imu_len[:1, :2], gyro[:1, :2],
                     camera=cam[:1])
        again, _ = m(images[:, :3], imu[:, :2], imu_len[:, :2], gyro[:, :2], state=r,
                     camera=cam)
    torch.testing.assert_close(again.xi[0], fresh.xi[0])
    with pytest.raises(ValueError, match="camera"):
        m(images, imu, imu_len, gyro)


def test_far_head_sees_the_far_frame():
    m = _far_model()
    images, imu, imu_len, gyro, cam = _inputs(m.cfg, B=1, T=4)
    other = images.clone()
    other[:, 0] = 255 - other[:, 0]  # only the first frame differs: the far frame of pair 2
    with torch.no_grad():
        a, _ = m(images, imu, imu_len, gyro, camera=cam)
        b, _ = m(other, imu, imu_len, gyro, camera=cam)
    assert not torch.allclose(a.xi[:, 2:3], b.xi[:, 2:3])


def test_far_model_starts_from_a_checkpoint_without_it_unchanged(tmp_path):
    from vio_bench.learned.checkpoint import save_checkpoint
    from vio_bench.learned.weight_init import load_whole

    torch.manual_seed(0)
    plain = VINet(preset_config("tiny", "vinet"))
    torch.nn.init.normal_(plain.head.weight, std=0.5)
    plain.eval()
    path = save_checkpoint(plain, tmp_path / "plain.pt", {"name": "plain"})
    m = VINet(preset_config("tiny", "vinet", far_gap=4)).eval()
    assert load_whole(m, str(path)) == "checkpoint"
    images, imu, imu_len, gyro, cam = _inputs(m.cfg, T=6)
    with torch.no_grad():
        a, _ = plain(images, imu, imu_len, gyro)
        b, _ = m(images, imu, imu_len, gyro, camera=cam)
    torch.testing.assert_close(b.xi, a.xi)
    with_far = save_checkpoint(_far_model(3), tmp_path / "far.pt", {"name": "far"})
    with pytest.raises(ConfigError, match="far_gap"):
        load_whole(VINet(preset_config("tiny", "vinet", far_gap=4)), str(with_far))


def test_a_far_model_with_another_head_scale_starts_computing_the_same(tmp_path):
    from vio_bench.learned.checkpoint import save_checkpoint
    from vio_bench.learned.weight_init import load_whole

    src = _far_model(3)
    with torch.no_grad():
        torch.nn.init.normal_(src.far_head[2].bias, std=0.5)
    path = save_checkpoint(src, tmp_path / "far.pt", {"name": "far"})
    m = VINet(preset_config("tiny", "vinet", far_gap=3, head_scale=(0.1, 1.0))).eval()
    load_whole(m, str(path))
    images, imu, imu_len, gyro, cam = _inputs(m.cfg, T=6)
    with torch.no_grad():
        a, _ = src(images, imu, imu_len, gyro, camera=cam)
        b, _ = m(images, imu, imu_len, gyro, camera=cam)
    torch.testing.assert_close(b.xi, a.xi, atol=1e-5, rtol=1e-4)
    assert not torch.allclose(m.far_head[2].weight, src.far_head[2].weight)


def test_far_gap_config_validation():
    with pytest.raises(ConfigError, match="far_gap"):
        preset_config("tiny", "vinet", far_gap=1)
    with pytest.raises(ConfigError, match="far_gap"):
        preset_config("tiny", "vnet", far_gap=3)
    with pytest.raises(ConfigError, match="imu_translation"):
        preset_config("tiny", "vinet", far_gap=3, imu_translation=True)
    with pytest.raises(ConfigError, match="far_hidden"):
        preset_config("tiny", "vinet", far_gap=3, far_hidden=0)
    cfg = preset_config("tiny", "vinet", far_gap=3)
    assert type(cfg).from_dict(cfg.to_dict()) == cfg
