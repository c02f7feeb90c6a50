"""``vio-bench data cache``: current and stale files of the simulator cache, pruning."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from vio_bench.datasets.synthetic import cache_admin, simulate


@pytest.fixture()
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _stale_files(root):
    """One file of each stale kind (what an older version or a killed writer leaves)."""
    for folder in ("synthetic", "frames"):
        (root / folder).mkdir(parents=True, exist_ok=True)
    old_seq = root / "synthetic" / ("0" * 32 + ".npz")
    meta = '{"format": 1, "code": "0000000000000000", "params": {}}'
    np.savez(old_seq, x=np.zeros(3), __meta__=np.array(meta))
    torn = root / "synthetic" / ("1" * 32 + ".npz")
    torn.write_bytes(b"PK torn")
    old_frames = root / "frames" / ("2" * 32 + "-0000000000000000.npy")
    np.save(old_frames, np.zeros((2, 4, 4), np.uint8))
    leftover = root / "frames" / ".x.abc.tmp"
    leftover.write_bytes(b"half")
    hour_ago = time.time() - 2 * cache_admin.TEMP_GRACE_S
    os.utime(leftover, (hour_ago, hour_ago))
    return {old_seq: "simulated by another version", torn: "unreadable",
            old_frames: "rendered by another version", leftover: "left by an interrupted write"}


def test_scan_tells_current_from_stale_files_and_prune_keeps_the_current(cache_dir):
    seq = simulate("euroc-like", 11, 1.0, resolution=(64, 48))  # writes the sequence cache
    assert seq.camera.loader.prepare_cache()  # and its frames
    stale = _stale_files(cache_dir)
    in_flight = cache_dir / "synthetic" / ".y.def.tmp"  # a write in progress right now
    in_flight.write_bytes(b"...")

    found = cache_admin.scan()
    current = {f.path for f in found.select(current=True)}
    every = {p for folder in ("synthetic", "frames") for p in (cache_dir / folder).iterdir()}
    assert current == every - set(stale) and len(current) == 3
    assert {seq.camera.loader.cache_path, in_flight} < current
    assert {f.path: f.why for f in found.select(current=False)} == stale
    text = cache_admin.format_scan(found)
    assert "synthetic/     2 current" in text and "2 stale" in text
    assert "1 unreadable" in text and "1 rendered by another version" in text

    n, freed = cache_admin.remove(found.select(current=False))
    assert n == 4 and freed == sum(f.size for f in found.select(current=False))
    assert not any(p.exists() for p in stale) and all(p.exists() for p in current)
    again = simulate("euroc-like", 11, 1.0, resolution=(64, 48)).camera.loader
    assert again.prepare_cache() and again._cached is not None  # still read from disk


def test_an_empty_or_missing_cache_scans_as_empty(cache_dir):
    found = cache_admin.scan()
    assert found.files == [] and found.root == cache_dir
    assert "0 current (0.0 MB)" in cache_admin.format_scan(found)
    assert cache_admin.remove(found.files) == (0, 0)


def _cli(*args):
    from vio_bench.cli import main

    with pytest.raises(SystemExit) as done:
        main(["data", "cache", *args])
    assert done.value.code in (0, None)


def test_the_cli_prunes_and_clears(cache_dir, capsys):
    simulate("euroc-like", 11, 1.0, resolution=(64, 48))
    stale = _stale_files(cache_dir)
    _cli()
    assert "synthetic/     1 current" in capsys.readouterr().out
    assert all(p.exists() for p in stale)
    _cli("--prune")
    assert "removed 4 file(s)" in capsys.readouterr().out
    assert not any(p.exists() for p in stale)
    assert len(cache_admin.scan().files) == 1
    _cli("--clear")
    assert "removed 1 file(s)" in capsys.readouterr().out
    assert cache_admin.scan().files == []
