"""Per-sequence appearance and IMU draws: the same scene and path, other pixels and IMU errors."""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.datasets.synthetic import open_dataset, simulate
from vio_bench.datasets.synthetic.presets import get_preset
from vio_bench.datasets.synthetic.randomise import (
    APPEARANCE_RANGES,
    LENS_RANGES,
    MEMS_RANGES,
    TEXTURE_RANGES,
    Appearance,
    Lens,
    MemsImu,
)

SEED = 3_000_000


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))


def test_appearance_changes_the_pixels_not_the_scene_or_the_motion():
    plain = simulate("euroc-like", SEED, 1.0)
    drawn = simulate("euroc-like", SEED, 1.0, appearance=True)
    assert drawn.id == plain.id + ",appearance=1"
    np.testing.assert_array_equal(drawn.imu.gyro, plain.imu.gyro)
    np.testing.assert_array_equal(drawn.groundtruth.trajectory.p, plain.groundtruth.trajectory.p)
    assert drawn.calib.imu_noise == plain.calib.imu_noise
    a, b = drawn.camera.frame(3), plain.camera.frame(3)
    assert a.shape == b.shape and a.dtype == np.uint8
    assert np.abs(a.astype(float) - b).mean() > 2.0
    # still the same picture: the photometry is monotone, so the ranks mostly agree
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.8
    again = simulate("euroc-like", SEED, 1.0, appearance=True)
    np.testing.assert_array_equal(again.camera.frame(3), a)  # the same on every load
    look = drawn.meta["appearance"]
    for name, (lo, hi, _) in APPEARANCE_RANGES.items():
        assert lo <= look[name] <= hi
    other = simulate("euroc-like", SEED + 1, 1.0, appearance=True).meta["appearance"]
    assert other != look  # each sequence draws its own


def test_the_photometry_follows_its_formula():
    img = np.full((9, 11), 64, np.uint8)
    rng = np.random.default_rng(0)
    flat = Appearance(gamma=2.0, contrast=0.5, brightness=0.1, vignette=0.0, blur_px=0.0,
                      noise_std=0.0, flicker=0.0)
    want = 255 * (0.5 + 0.5 * ((64 / 255) ** 2 - 0.5) + 0.1)
    np.testing.assert_array_equal(flat.apply(img, rng), np.full((9, 11), round(want), np.uint8))
    dark = Appearance(gamma=2.0, contrast=1.0, brightness=0.0, vignette=0.5, blur_px=0.0,
                      noise_std=0.0, flicker=0.0).apply(np.full((9, 11), 200, np.uint8), rng)
    # half the light lost in the corners, before the response curve
    assert dark[4, 5] == round(255 * (200 / 255) ** 2)
    assert dark[0, 0] == round(255 * (100 / 255) ** 2)
    noisy = Appearance(gamma=1.0, contrast=1.0, brightness=0.0, vignette=0.0, blur_px=0.0,
                       noise_std=5.0, flicker=0.0).apply(np.full((64, 64), 128, np.uint8), rng)
    assert 4.0 < noisy.std() < 6.0


def test_a_mems_imu_draws_its_noise_and_biases_and_hands_over_the_densities():
    p = get_preset("euroc-like")
    plain = simulate("euroc-like", SEED, 2.0)
    mems = simulate("euroc-like", SEED, 2.0, imu="mems")
    assert mems.id == plain.id + ",imu=mems"
    np.testing.assert_array_equal(mems.groundtruth.trajectory.p, plain.groundtruth.trajectory.p)
    np.testing.assert_array_equal(mems.camera.frame(2), plain.camera.frame(2))
    grade = mems.meta["imu_grade"]
    assert grade["grade"] == "mems"
    for name, (lo, hi, _) in MEMS_RANGES.items():
        assert lo <= grade[name] <= hi
    unit = MemsImu(**{k: v for k, v in grade.items() if k != "grade"})
    assert mems.calib.imu_noise == unit.noise(p.imu_noise) != plain.calib.imu_noise
    # what the gyro records minus its recorded bias is the same motion
    err_plain = plain.imu.gyro - plain.groundtruth.gyro_bias
    err_mems = mems.imu.gyro - mems.groundtruth.gyro_bias
    assert np.abs(err_mems - err_plain).mean() < 0.05
    assert not np.allclose(mems.groundtruth.gyro_bias[0], plain.groundtruth.gyro_bias[0])


def test_options_parse_and_refuse_bad_values():
    ds = open_dataset("kitti-like/train,appearance=1,imu=mems")
    assert ds.options.appearance and ds.options.imu == "mems"
    plain = open_dataset("kitti-like/train").options
    assert not plain.appearance and plain.imu == "preset"
    with pytest.raises(ConfigError, match="expected one of preset, mems"):
        open_dataset("euroc-like,imu=tactical")
    with pytest.raises(ConfigError, match="expected 0 or 1"):
        open_dataset("euroc-like,appearance=maybe")
    with pytest.raises(ConfigError, match="imu grade 'x'"):
        simulate("euroc-like", SEED, 1.0, imu="x")


def test_a_drawn_lens_is_rendered_through_and_handed_over():
    import cv2

    from vio_bench.datasets.synthetic.camera_model import pixel_rays, project

    plain = simulate("euroc-like", SEED, 1.0)
    drawn = simulate("euroc-like", SEED, 1.0, lens=True)
    assert drawn.id == plain.id + ",lens=1"
    np.testing.assert_array_equal(drawn.imu.gyro, plain.imu.gyro)
    cam, ref = drawn.calib.camera, plain.calib.camera
    assert cam.has_distortion and (cam.width, cam.height) == (ref.width, ref.height)
    drawn_lens = drawn.meta["lens"]
    for name, (lo, hi, _) in LENS_RANGES.items():
        assert lo <= drawn_lens[name] <= hi
    assert Lens(**drawn_lens).camera(ref) == cam
    # the drawn frame, looked up through the handed-over calibration at the rays of the plain
    # pinhole's pixels, is the plain frame
    x, y = pixel_rays(ref)
    u, v = project(np.stack([x, y, np.ones_like(x)], -1), cam)
    a = drawn.camera.frame(3).astype(np.float32)
    back = cv2.remap(a, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR)
    b = plain.camera.frame(3).astype(np.float32)
    inside = (u > 2) & (u < cam.width - 3) & (v > 2) & (v < cam.height - 3)
    assert inside.mean() > 0.5
    assert np.corrcoef(back[inside], b[inside])[0, 1] > 0.9
    assert np.corrcoef(a[inside], b[inside])[0, 1] < np.corrcoef(back[inside], b[inside])[0, 1]
    other = simulate("euroc-like", SEED + 1, 1.0, lens=True).meta["lens"]
    assert other != drawn_lens
    with pytest.raises(ConfigError, match="lens"):
        simulate("euroc-like", SEED, 1.0, lens=True, distortion=True)


@pytest.mark.parametrize("preset", ["euroc-like", "kitti-like"])
def test_every_lens_draw_maps_the_image_one_to_one(preset):
    """The radial distortion keeps growing out to the corners (no fold) for draws over the
    whole range."""
    from vio_bench.datasets.synthetic.camera_model import undistort
    from vio_bench.datasets.synthetic.seeding import rng_for

    base = get_preset(preset).camera()
    for seed in range(300):
        cam = Lens.draw(rng_for(preset, seed, "lens")).camera(base)
        corners = [((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy)
                   for u in (0, cam.width - 1) for v in (0, cam.height - 1)]
        k1, k2 = cam.distortion[:2]
        for xd, yd in corners:
            x, y = undistort(np.array(xd), np.array(yd), cam.distortion)
            r2 = float(x * x + y * y)
            assert 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2 > 0.1, (seed, cam)


def test_drawn_textures_change_the_surfaces_not_the_room_or_the_motion():
    from vio_bench.datasets.synthetic.frames import preset_world
    from vio_bench.datasets.synthetic.textures import FAMILIES, generate

    plain = simulate("euroc-like", SEED, 1.0)
    drawn = simulate("euroc-like", SEED, 1.0, texture=True)
    assert drawn.id == plain.id + ",texture=1"
    np.testing.assert_array_equal(drawn.imu.gyro, plain.imu.gyro)
    np.testing.assert_array_equal(drawn.camera.t_ns, plain.camera.t_ns)
    a, b = drawn.camera.frame(5), plain.camera.frame(5)
    assert np.abs(a.astype(float) - b).mean() > 5.0
    w0, w1 = preset_world("euroc-like", SEED), preset_world("euroc-like", SEED, True)
    np.testing.assert_array_equal(w1.origin, w0.origin)  # the same room
    families = [dict(s.params)["family"] for s in w1.texture_specs]
    assert set(families) <= set(FAMILIES) and len(set(families)) > 1
    for spec in w1.texture_specs[:6]:  # every family makes a textured surface
        img = generate(spec).levels[0]
        assert img.dtype == np.uint8 and img.std() > 5.0
    for name, (lo, hi, _) in TEXTURE_RANGES.items():
        assert lo <= drawn.meta["texture"][name] <= hi
        assert dict(w1.texture_specs[0].params)[
            "contrast_factor" if name == "contrast" else name] == drawn.meta["texture"][name]
    again = simulate("euroc-like", SEED, 1.0, texture=True)
    np.testing.assert_array_equal(again.camera.frame(5), a)
    with pytest.raises(ConfigError, match="texture"):
        simulate("kitti-like", SEED, 1.0, texture=True)
    with pytest.raises(ConfigError, match="texture"):
        open_dataset("euroc-like,texture=maybe")
    assert open_dataset("euroc-like,texture=1").options.texture
