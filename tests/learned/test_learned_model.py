"""The VINet network: shapes per preset, causality, carried state, every IMU sample used."""

from __future__ import annotations

import pytest
import torch

from vio_bench.core.errors import ConfigError
from vio_bench.learned.config import ModelConfig, preset_config
from vio_bench.learned.model import VINet, count_parameters


def _inputs(cfg, B=2, T=6, L=10, seed=0):
    g = torch.Generator().manual_seed(seed)
    H, W = cfg.input_hw
    images = torch.randint(0, 256, (B, T + 1, H, W), generator=g, dtype=torch.uint8)
    imu = torch.randn(B, T, L, 6, generator=g)
    imu[..., 3:] += 9.81
    imu_len = torch.full((B, T), L)
    gyro = torch.randn(B, T, 3, generator=g) * 0.01
    return images, imu, imu_len, gyro


def _model(preset="tiny", kind="vinet", **kw):
    torch.manual_seed(0)
    m = VINet(preset_config(preset, kind, **kw))
    # make the head matter: default init is tiny so outputs would hardly depend on inputs
    torch.nn.init.normal_(m.head.weight, std=0.5)
    return m.eval()


@pytest.mark.parametrize("preset", ["tiny", "small"])
@pytest.mark.parametrize("kind", ["vinet", "vnet"])
def test_output_shapes(preset, kind):
    m = _model(preset, kind)
    images, imu, imu_len, gyro = _inputs(m.cfg, B=2, T=3)
    with torch.no_grad():
        out, state = m(images, imu, imu_len, gyro)
    assert out.xi.shape == (2, 3, 6)
    assert out.poses.shape == (2, 3, 4, 4) and out.poses.dtype == torch.float64
    assert state.core[0].shape == (m.cfg.core_layers, 2, m.cfg.core_hidden)
    assert (state.imu is None) == (kind == "vnet")
    assert torch.allclose(state.pose, out.poses[:, -1])


def test_paper_preset_sizes_as_published():
    cfg = preset_config("paper")
    assert cfg.feature_shape() == (1024, 6, 20)  # the paper's conv6 map
    assert [c.out_channels for c in cfg.encoder] == [64, 128, 256, 256, 512, 512, 512, 512, 1024]
    assert (cfg.core_hidden, cfg.core_layers, cfg.imu_hidden, cfg.imu_layers) == (1000, 2, 1000, 2)
    assert cfg.input_hw == (384, 1280)
    # KITTI's native 376 x 1241 gives the same map
    assert cfg.with_(input_hw=(376, 1241)).feature_shape() == (1024, 6, 20)
    n = count_parameters(cfg)
    core_l1 = 4 * 1000 * (1024 * 6 * 20 + 1000 + 7 + 1000) + 8 * 1000
    assert n > core_l1 > 4.9e8
    assert count_parameters(preset_config("paper", "vnet")) < n


@pytest.mark.slow
def test_paper_preset_forward_one_pair():
    m = VINet(preset_config("paper")).eval()
    images, imu, imu_len, gyro = _inputs(m.cfg, B=1, T=1)
    with torch.no_grad():
        out, _ = m(images, imu, imu_len, gyro)
    assert out.xi.shape == (1, 1, 6) and torch.all(torch.isfinite(out.xi))


@pytest.mark.parametrize("kind", ["vinet", "vnet"])
def test_causal_outputs_ignore_later_frames_and_imu(kind):
    m = _model("tiny", kind)
    images, imu, imu_len, gyro = _inputs(m.cfg, B=1, T=6)
    k = 3  # pairs 0..3 use frames 0..4 and the IMU of pairs 0..3
    with torch.no_grad():
        a, _ = m(images, imu, imu_len, gyro)
        images2, imu2, gyro2 = images.clone(), imu.clone(), gyro.clone()
        images2[:, k + 2 :] = 255 - images2[:, k + 2 :]
        imu2[:, k + 1 :] += 3.0
        gyro2[:, k + 1 :] += 0.5
        b, _ = m(images2, imu2, imu_len, gyro2)
    assert torch.equal(a.xi[:, : k + 1], b.xi[:, : k + 1])
    assert torch.equal(a.poses[:, : k + 1], b.poses[:, : k + 1])
    assert not torch.allclose(a.xi[:, k + 1 :], b.xi[:, k + 1 :])  # the change is visible later


@pytest.mark.parametrize("kind", ["vinet", "vnet"])
def test_state_carried_between_windows(kind):
    m = _model("tiny", kind)
    images, imu, imu_len, gyro = _inputs(m.cfg, B=2, T=8)
    with torch.no_grad():
        whole, _ = m(images, imu, imu_len, gyro)
        first, s = m(images[:, :4], imu[:, :3], imu_len[:, :3], gyro[:, :3])
        second, _ = m(images[:, 3:], imu[:, 3:], imu_len[:, 3:], gyro[:, 3:], state=s)
        fresh, _ = m(images[:, 3:], imu[:, 3:], imu_len[:, 3:], gyro[:, 3:], state=None)
    torch.testing.assert_close(torch.cat([first.xi, second.xi], 1), whole.xi)
    torch.testing.assert_close(torch.cat([first.poses, second.poses], 1), whole.poses)
    # a reset state would not reproduce the long run
    assert not torch.allclose(fresh.xi, whole.xi[:, 3:])


def _frame_by_frame_xi(m, images, imu, imu_len, gyro):
    """The se(3) outputs of the pairs run one per call with the state carried."""
    s, xs = None, []
    for t in range(images.shape[1] - 1):
        o, s = m(images[:, t : t + 2], imu[:, t : t + 1], imu_len[:, t : t + 1],
                 gyro[:, t : t + 1], state=s)
        xs.append(o.xi)
    return torch.cat(xs, 1)


def test_frame_by_frame_equals_window():
    m = _model("tiny")
    images, imu, imu_len, gyro = _inputs(m.cfg, B=1, T=5)
    with torch.no_grad():
        whole, _ = m(images, imu, imu_len, gyro)
        steps = _frame_by_frame_xi(m, images, imu, imu_len, gyro)
    torch.testing.assert_close(steps, whole.xi)


def test_state_reset_zeroes_only_flagged_lanes():
    m = _model("tiny")
    images, imu, imu_len, gyro = _inputs(m.cfg, B=2, T=2)
    with torch.no_grad():
        _, s = m(images, imu, imu_len, gyro)
    r = s.reset(torch.tensor([True, False]))
    assert torch.count_nonzero(r.core[0][:, 0]) == 0 and torch.count_nonzero(r.imu[1][:, 0]) == 0
    assert torch.equal(r.core[0][:, 1], s.core[0][:, 1])
    assert torch.equal(r.pose[0], torch.eye(4, dtype=torch.float64))
    assert torch.equal(r.pose[1], s.pose[1])


@pytest.mark.parametrize("carry", [True, False])
def test_every_imu_sample_of_a_pair_is_consumed(carry):
    m = _model("tiny", imu_carry_state=carry, gyro_residual=False)
    L = 10
    images, imu, imu_len, gyro = _inputs(m.cfg, B=1, T=3, L=L)
    with torch.no_grad():
        base, _ = m(images, imu, imu_len, gyro)
        for j in range(L):
            imu2 = imu.clone()
            imu2[0, 1, j] += 2.0  # one sample of pair 1
            out, _ = m(images, imu2, imu_len, gyro)
            assert torch.equal(out.xi[:, 0], base.xi[:, 0])
            assert not torch.allclose(out.xi[:, 1], base.xi[:, 1], atol=1e-6), f"sample {j} unused"


def test_padding_beyond_imu_len_is_ignored():
    m = _model("tiny")
    images, imu, imu_len, gyro = _inputs(m.cfg, B=2, T=3, L=12)
    imu_len = torch.tensor([[10, 12, 9], [11, 10, 12]])
    with torch.no_grad():
        a, sa = m(images, imu, imu_len, gyro)
        imu2 = imu.clone()
        for b in range(2):
            for t in range(3):
                imu2[b, t, imu_len[b, t]:] = 99.0
        b_, sb = m(images, imu2, imu_len, gyro)
    torch.testing.assert_close(a.xi, b_.xi)
    torch.testing.assert_close(sa.imu[0], sb.imu[0])


def test_pair_without_samples_keeps_the_imu_state():
    m = _model("tiny")
    images, imu, imu_len, gyro = _inputs(m.cfg, B=1, T=2)
    with torch.no_grad():
        _, s = m(images, imu, imu_len, gyro)
        _, s2 = m(images[:, :2], imu[:, :1], torch.zeros(1, 1, dtype=torch.long), gyro[:, :1],
                  state=s)
    torch.testing.assert_close(s2.imu[0], s.imu[0])
    torch.testing.assert_close(s2.imu[1], s.imu[1])


def test_gyro_residual_adds_the_prior_to_the_rotation():
    m = _model("tiny")
    images, imu, imu_len, gyro = _inputs(m.cfg, B=1, T=2)
    with torch.no_grad():
        a, _ = m(images, imu, imu_len, gyro)
        b, _ = m(images, imu, imu_len, gyro + 0.1)
    # the first pair has the same network output, so the rotation differs by the prior only
    torch.testing.assert_close(b.xi[:, 0, :3] - a.xi[:, 0, :3], torch.full((1, 3), 0.1))
    torch.testing.assert_close(b.xi[:, 0, 3:], a.xi[:, 0, 3:])
    with pytest.raises(ValueError, match="gyro_rotvec"):
        m(images, imu, imu_len, None)


def test_config_round_trip_and_validation():
    cfg = preset_config("small")
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError):
        preset_config("small", "vnet", gyro_residual=True)
    with pytest.raises(ConfigError):
        preset_config("huge")
    with pytest.raises(ConfigError):
        ModelConfig.from_dict({**cfg.to_dict(), "bogus": 1})


def test_all_parameters_precede_the_composition_layer():
    m = _model("tiny")
    assert len(m.pre_composition_parameters()) == len(list(m.parameters()))
    assert not list(m.composition.parameters())


def _aligned_model(weight_std=0.3, bias=(0.0, 0.0, 0.0)):
    """A tiny model with the gravity alignment and a non-zero alignment head."""
    m = _model("tiny", gyro_align="gravity")
    with torch.no_grad():
        torch.nn.init.normal_(m.align_head.weight, std=weight_std / m.cfg.align_gain)
        m.align_head.bias.copy_(torch.tensor(bias) / m.cfg.align_gain)
    return m


def test_gyro_align_starts_as_no_alignment():
    plain = _model("tiny")
    aligned = VINet(plain.cfg.with_(gyro_align="gravity")).eval()
    missing, unexpected = aligned.load_state_dict(plain.state_dict(), strict=False)
    assert sorted(missing) == ["align_head.bias", "align_head.weight"] and not unexpected
    images, imu, imu_len, gyro = _inputs(plain.cfg, B=2, T=4)
    with torch.no_grad():
        a, _ = plain(images, imu, imu_len, gyro)
        b, s = aligned(images, imu, imu_len, gyro)
    torch.testing.assert_close(b.xi, a.xi)
    assert a.align is None and torch.count_nonzero(b.align) == 0
    torch.testing.assert_close(s.accel_sum, imu[..., 3:].sum((1, 2)).double())


def test_gyro_align_rotates_the_prior_into_the_body_frame():
    from vio_bench.learned import geometry as lie

    r0 = torch.tensor([0.1, -0.2, 0.05])
    aligned = _aligned_model(weight_std=0.0, bias=tuple(r0.tolist()))
    plain = VINet(aligned.cfg.with_(gyro_align="none")).eval()
    plain.load_state_dict(aligned.state_dict(), strict=False)
    images, imu, imu_len, gyro = _inputs(plain.cfg, B=1, T=3)
    with torch.no_grad():
        a, _ = aligned(images, imu, imu_len, gyro)
        b, _ = plain(images, imu, imu_len, gyro @ lie.so3_exp(r0).T)
    torch.testing.assert_close(a.align[0], r0.expand(3, 3))
    torch.testing.assert_close(a.xi, b.xi)


def test_gyro_align_follows_the_accelerometer_mean_causally():
    m = _aligned_model()
    images, imu, imu_len, gyro = _inputs(m.cfg, B=1, T=6)
    k = 3
    with torch.no_grad():
        a, _ = m(images, imu, imu_len, gyro)
        imu2 = imu.clone()
        imu2[:, k + 1 :, :, 3:] = torch.tensor([0.0, 9.81, 0.0])  # gravity moves to y later
        b, _ = m(images, imu2, imu_len, gyro)
    assert torch.equal(a.align[:, : k + 1], b.align[:, : k + 1])
    assert torch.equal(a.xi[:, : k + 1], b.xi[:, : k + 1])
    assert not torch.allclose(a.align[:, k + 1 :], b.align[:, k + 1 :])


def test_gyro_align_state_carried_and_reset():
    m = _aligned_model()
    images, imu, imu_len, gyro = _inputs(m.cfg, B=2, T=6)
    with torch.no_grad():
        whole, _ = m(images, imu, imu_len, gyro)
        first, s = m(images[:, :4], imu[:, :3], imu_len[:, :3], gyro[:, :3])
        second, _ = m(images[:, 3:], imu[:, 3:], imu_len[:, 3:], gyro[:, 3:], state=s)
    torch.testing.assert_close(torch.cat([first.align, second.align], 1), whole.align)
    torch.testing.assert_close(torch.cat([first.xi, second.xi], 1), whole.xi)
    r = s.detach().reset(torch.tensor([True, False]))
    assert torch.count_nonzero(r.accel_sum[0]) == 0
    assert torch.equal(r.accel_sum[1], s.accel_sum[1])


def test_gyro_align_config_validation():
    with pytest.raises(ConfigError, match="gyro_residual"):
        preset_config("tiny", gyro_residual=False, gyro_align="gravity")
    with pytest.raises(ConfigError, match="gyro_align"):
        preset_config("tiny", gyro_align="magnetic")
    with pytest.raises(ConfigError, match="align_gain"):
        preset_config("tiny", gyro_align="gravity", align_gain=0.0)
    cfg = preset_config("small", gyro_align="gravity")
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    old = {k: v for k, v in preset_config("small").to_dict().items()
           if k not in ("gyro_align", "align_gain")}
    assert ModelConfig.from_dict(old).gyro_align == "none"  # cards written before the option


def test_retired_far_frame_fields_load_at_their_neutral_value_only():
    cfg = preset_config("small")
    card = {**cfg.to_dict(), "far_frame_gap": 0, "far_gain": 1.0}  # as older cards list them
    assert ModelConfig.from_dict(card) == cfg
    for key, value in (("far_frame_gap", 8), ("far_gain", 20.0)):
        with pytest.raises(ConfigError, match=f"{key}={value!r}: this option was removed"):
            ModelConfig.from_dict({**cfg.to_dict(), key: value})
    with pytest.raises(ConfigError, match="far_frame_gap"):
        preset_config("tiny", "vinet", far_frame_gap=8)


@pytest.mark.parametrize("kind", ["vinet", "vnet"])
def test_a_start_checkpoint_with_other_output_and_feedback_scales_computes_the_same(
        tmp_path, kind):
    """Starting a street model (metres per frame) from a room model (centimetres): the head's
    rows and the fed-back translation's input weights are rescaled, nothing else changes."""
    from vio_bench.learned.checkpoint import save_checkpoint
    from vio_bench.learned.weight_init import load_whole

    room = _model("tiny", kind)
    with torch.no_grad():  # a pose that has gone somewhere, so the feedback matters
        room.head.bias[3:] = 3.0
    path = save_checkpoint(room, tmp_path / "room.pt", {"name": "room"})
    street = VINet(preset_config("tiny", kind, head_scale=(0.1, 1.0), pose_scale_m=100.0))
    assert load_whole(street, str(path)) == "checkpoint"
    street.eval()
    images, imu, imu_len, gyro = _inputs(room.cfg, B=2, T=5)
    with torch.no_grad():
        a, _ = room(images, imu, imu_len, gyro)
        b, _ = street(images, imu, imu_len, gyro)
    assert torch.allclose(a.xi, b.xi, atol=1e-5) and torch.allclose(a.poses, b.poses, atol=1e-5)
    assert a.poses[:, -1, :3, 3].norm(dim=-1).min() > 0.5  # the feedback was not near zero
    with pytest.raises(ConfigError, match="fields differ: core_hidden"):
        load_whole(VINet(preset_config("tiny", kind, core_hidden=8)), str(path))


# imu_translation --------------------------------------------------------------------------


def _delta(B, T, seed=1):
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(B, T, 7, generator=g, dtype=torch.float64) * 0.01
    d[..., 6] = 0.05
    return d


def _start(B):
    v = torch.tensor([[0.5, -0.2, 0.1]], dtype=torch.float64).repeat(B, 1)
    g = torch.tensor([[0.0, 0.0, -9.81]], dtype=torch.float64).repeat(B, 1)
    return v, g


def _with_gains(m, bias):
    with torch.no_grad():
        m.imu_gain_head.bias.fill_(bias)
    return m


def test_imu_translation_with_full_gain_dead_reckons_the_true_motion():
    """Gain 1 on the IMU and the rotation from the gyro alone: the model integrates the
    noiseless accelerometer from the true start velocity and follows the true trajectory."""
    from vio_bench.datasets.synthetic import simulate
    from vio_bench.learned.data import collate, make_window, prepare_sequence
    from vio_bench.learned.inference import batch_inputs, start_state

    seq = simulate("euroc-like", 3, 3.0, resolution=(40, 32), imu_noise=False)
    m = _with_gains(_model("tiny", imu_translation=True), 30.0)
    with torch.no_grad():
        m.head.weight.zero_()
        m.head.bias.zero_()
    arr = prepare_sequence(seq, m.cfg.input_hw)
    batch = collate([make_window(arr, 0, len(arr) - 1)])
    with torch.no_grad():
        out, _ = m(**batch_inputs(batch), state=start_state(m, arr))
    T_true = torch.from_numpy(arr.T_W_I)
    T_est = T_true[0] @ out.poses[0]
    travelled = (T_true[1:, :3, 3] - T_true[:-1, :3, 3]).norm(dim=-1).sum()
    assert travelled > 1.0
    err = (T_est[:, :3, 3] - T_true[1:, :3, 3]).norm(dim=-1)
    assert err.max() < 0.005  # 3 s of dead reckoning from the true state: under 5 mm


def test_imu_translation_gain_blends_the_two_translations():
    images, imu, imu_len, gyro = _inputs(_model().cfg, B=2, T=3)
    delta = _delta(2, 3)
    v, g = _start(2)
    plain = _model("tiny")
    outs = {}
    for bias in (-30.0, 30.0):
        m = _model("tiny", imu_translation=True)
        m.load_state_dict(plain.state_dict(), strict=False)  # the same network
        m = _with_gains(m, bias)
        with torch.no_grad():
            outs[bias], _ = m(images, imu, imu_len, gyro, m.initial_state(2, None, v, g),
                              imu_delta=delta)
    with torch.no_grad():
        net, _ = plain(images, imu, imu_len, gyro)
    # gain 0: the network's translation; gain 1 at the first pair: v dt + g dt^2/2 + dp
    torch.testing.assert_close(outs[-30.0].xi, net.xi)
    dt = delta[:, 0, 6:7]
    p_imu = v * dt + 0.5 * g * dt * dt + delta[:, 0, 3:6]
    torch.testing.assert_close(outs[30.0].poses[:, 0, :3, 3], p_imu)
    torch.testing.assert_close(outs[30.0].xi[:, 0, :3], net.xi[:, 0, :3])  # rotation untouched


def test_imu_translation_state_carried_frame_by_frame_and_reset():
    m = _model("tiny", imu_translation=True)
    with torch.no_grad():
        torch.nn.init.normal_(m.imu_gain_head.weight, std=0.5)
    images, imu, imu_len, gyro = _inputs(m.cfg, B=2, T=5)
    delta = _delta(2, 5)
    v, g = _start(2)
    with torch.no_grad():
        whole, s_end = m(images, imu, imu_len, gyro, m.initial_state(2, None, v, g),
                         imu_delta=delta)
        s, xs = m.initial_state(2, None, v, g), []
        for t in range(5):
            o, s = m(images[:, t:t + 2], imu[:, t:t + 1], imu_len[:, t:t + 1],
                     gyro[:, t:t + 1], state=s, imu_delta=delta[:, t:t + 1])
            xs.append(o.xi)
    torch.testing.assert_close(torch.cat(xs, 1), whole.xi)
    torch.testing.assert_close(s.velocity, s_end.velocity)
    assert not torch.allclose(s_end.velocity, v)  # the velocity moved
    v_new = torch.full((2, 3), 7.0, dtype=torch.float64)
    r = s_end.reset(torch.tensor([True, False]), v_new, g)
    torch.testing.assert_close(r.velocity[0], v_new[0])
    torch.testing.assert_close(r.velocity[1], s_end.velocity[1])
    with pytest.raises(ValueError, match="start velocity"):
        s_end.reset(torch.tensor([True, False]))
    with pytest.raises(ValueError, match="imu_delta"):
        m(images, imu, imu_len, gyro, m.initial_state(2, None, v, g))
    with pytest.raises(ValueError, match="start velocity"):
        m(images, imu, imu_len, gyro, imu_delta=delta)
    with pytest.raises(ConfigError, match="IMU branch"):
        preset_config("tiny", "vnet", imu_translation=True)
    with pytest.raises(ConfigError, match="imu_gain_scale"):
        preset_config("tiny", imu_translation=True, imu_gain_scale=0.0)


def test_imu_translation_starts_from_a_checkpoint_without_it(tmp_path):
    from vio_bench.learned.checkpoint import save_checkpoint
    from vio_bench.learned.weight_init import load_whole

    plain = _model("tiny")
    path = save_checkpoint(plain, tmp_path / "plain.pt", {"name": "plain"})
    m = VINet(preset_config("tiny", "vinet", imu_translation=True))
    assert load_whole(m, str(path)) == "checkpoint"
    torch.testing.assert_close(m.head.weight, plain.head.weight)
    assert torch.count_nonzero(m.imu_gain_head.weight) == 0  # gains start at 1/2
    path2 = save_checkpoint(m, tmp_path / "with.pt", {"name": "with"})
    with pytest.raises(ConfigError, match="imu_translation"):
        load_whole(_model("tiny"), str(path2))
