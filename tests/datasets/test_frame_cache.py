"""The rendered-frame cache: bit-identical to rendering, keyed by what shapes the pixels."""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.datasets.synthetic import frame_cache, simulate


@pytest.fixture()
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _sim(**kw):
    return simulate("euroc-like", 11, 1.0, resolution=(64, 48), **kw)


def test_prepared_frames_equal_rendered_ones_and_are_read_from_disk(cache_dir):
    fresh = _sim().camera.loader
    want = np.stack([fresh(k) for k in range(len(fresh))])
    assert fresh.cache_path is not None and not fresh.cache_path.exists()
    assert fresh.prepare_cache()
    assert fresh.cache_path.is_file()
    later = _sim().camera.loader  # as a job in another process would open it
    got = np.stack([later(k) for k in range(len(later))])
    np.testing.assert_array_equal(got, want)
    assert later._cached is not None  # mapped from the file, not rendered
    assert not later(0).flags.writeable
    assert later.prepare_cache()  # already there: nothing to do


def test_pixel_noise_and_resolution_get_their_own_frames(cache_dir):
    plain = _sim().camera.loader
    noisy = _sim(image_noise_std=3.0).camera.loader
    assert len({plain.cache_path, noisy.cache_path,
                simulate("euroc-like", 11, 1.0, resolution=(80, 60)).camera.loader.cache_path,
                simulate("euroc-like", 12, 1.0, resolution=(64, 48)).camera.loader.cache_path}) == 4
    assert plain.prepare_cache() and noisy.prepare_cache()
    assert not np.array_equal(_sim().camera.frame(3), _sim(image_noise_std=3.0).camera.frame(3))


def test_a_torn_or_foreign_cache_file_is_ignored(cache_dir):
    loader = _sim().camera.loader
    want = loader(2).copy()
    path = loader.cache_path
    path.parent.mkdir(parents=True)
    path.write_bytes(b"\x93NUMPY torn")
    again = _sim().camera.loader
    np.testing.assert_array_equal(again(2), want)
    assert again._cached is None
    np.save(path, np.zeros((3, 48, 64), np.uint8))  # wrong number of frames
    assert frame_cache.open_frames(path, (len(again), 48, 64)) is None
    assert _sim().camera.loader.prepare_cache()  # rewritten whole
    np.testing.assert_array_equal(_sim().camera.loader(2), want)


def test_an_unwritable_cache_leaves_rendering_on(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(blocker))
    loader = _sim().camera.loader
    assert not loader.prepare_cache()
    assert loader(0).shape == (48, 64)
