"""Learned-model tests run torch on one thread (the machine's cores are shared by the suite);
a tiny two-stage training recipe."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


TINY_RECIPE = """
description = "two tiny stages"

[[stage]]
name = "one"
kind = "vinet"
preset = "tiny"
train_sequences = 1
val_sequences = 1
train_duration = 2
val_duration = 2
steps = 4
carry = "best"
options = { batch_size = 1, window = 8, threads = 1, val_every_steps = 2, keep_checkpoints = "yes" }

[[stage]]
name = "two"
kind = "vinet"
preset = "tiny"
init_weights = "previous"
train_sequences = 1
val_sequences = 1
train_duration = 2
val_duration = 2
steps = 3
carry = "last"
options = { batch_size = 1, window = 8, threads = 1, lr = 1e-3 }
"""


@pytest.fixture
def tiny_recipe() -> str:
    """A recipe of two tiny stages (a few iterations each); the second continues the first."""
    return TINY_RECIPE
