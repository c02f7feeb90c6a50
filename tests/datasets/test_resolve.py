"""Naming one sequence: an EuRoC folder or DATASET[:ARG]/SEQUENCE (test-double dataset)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.datasets.resolve import load_sequence
from vio_bench.registry import DatasetRegistry

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runner"))
import runner_doubles as doubles  # noqa: E402


class _One(doubles.TinyDataset):
    def sequence_names(self) -> list[str]:
        return ["walk-1"]


def _open_one(arg):
    return _One(arg)


def test_dataset_spec_with_sequence():
    reg = doubles.datasets()
    seq = load_sequence("tiny/walk-1", reg)
    assert seq.id == "tiny/walk-1" and seq.duration_s == pytest.approx(4.0)
    assert load_sequence("tiny:2/walk-0", reg).duration_s == pytest.approx(2.0)


def test_a_one_sequence_dataset_needs_no_name():
    reg = DatasetRegistry()
    reg.register("one", _open_one)
    assert load_sequence("one", reg).id == "tiny/walk-1"


def test_errors_list_what_there_is():
    reg = doubles.datasets()
    with pytest.raises(ConfigError, match="add /SEQUENCE, one of: walk-0, walk-1"):
        load_sequence("tiny", reg)
    with pytest.raises(ConfigError, match="neither a folder nor a dataset spec; "
                                          "datasets: fragile-tiny, tiny, versioned-tiny"):
        load_sequence("nope/walk-0", reg)
    with pytest.raises(ConfigError, match="no sequence 'walk-7'"):
        load_sequence("tiny/walk-7", reg)


def test_folder_is_read_as_euroc(tmp_path):
    from vio_bench.datasets.euroc import write_euroc

    folder = write_euroc(doubles.tiny_sequence("walk-0"), tmp_path / "w0")
    seq = load_sequence(str(folder))
    assert seq.id == "euroc/w0" and len(seq.camera) == 41


def test_a_target_that_fails_both_readings_says_both(tmp_path):
    (tmp_path / "drives").mkdir()
    with pytest.raises(ConfigError) as err:
        load_sequence(f"kitti:{tmp_path}/drives")
    msg = str(err.value)
    assert (f"as dataset 'kitti:{tmp_path}' and sequence 'drives': "
            f"no KITTI data in {tmp_path}:") in msg
    assert f"as a one-sequence dataset: no KITTI data in {tmp_path}/drives:" in msg
