"""An exponential moving average of a model's weights, for validation and checkpoints.

Training with a small batch on few sequences makes the weights wander: the validation ATE
of consecutive checks of one run moves by ±0.3 m. The average over the last ``1 / (1 -
decay)`` steps smooths that out; training (``--option ema_decay=0.998``) validates and writes
the averaged weights, while the optimiser keeps stepping the raw ones::

    average = WeightAverage(model, decay=0.998)
    ...                                  # after each optimiser step:
    average.update(model)
    with average.applied(model):         # the model holds the average inside the block
        validate(model)

The average starts at the weights training starts from (there is no bias correction: a run
from random weights should set a decay whose horizon is short against its length).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from vio_bench.core.errors import ConfigError


def check_decay(decay: float | None) -> None:
    """``None`` (no average) or a decay strictly between 0 and 1."""
    if decay is not None and not 0.0 < float(decay) < 1.0:
        raise ConfigError(f"ema_decay must lie strictly between 0 and 1 (e.g. 0.998), "
                          f"got {decay}")


class WeightAverage:
    """Exponential moving average ``a <- decay * a + (1 - decay) * w`` of every parameter.

    Args:
        model: the model whose parameters are averaged (its current weights start the
            average).
        decay: the weight of the old average at each update, in ``(0, 1)``.
    """

    def __init__(self, model, decay: float) -> None:
        check_decay(decay)
        self.decay = float(decay)
        self.updates = 0
        self.average = {name: p.detach().clone() for name, p in model.named_parameters()}

    def update(self, model) -> None:
        """Fold the model's current parameters into the average."""
        import torch

        with torch.no_grad():
            for name, p in model.named_parameters():
                self.average[name].mul_(self.decay).add_(p.detach(), alpha=1.0 - self.decay)
        self.updates += 1

    def state_dict(self) -> dict:
        """The average and its update count (to continue a run)."""
        return {"average": {k: v.clone() for k, v in self.average.items()},
                "updates": self.updates, "decay": self.decay}

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s values."""
        if set(state["average"]) != set(self.average):
            raise ValueError("the saved average is of other parameters")
        for k, v in state["average"].items():
            self.average[k].copy_(v)
        self.updates = int(state["updates"])

    @contextmanager
    def applied(self, model) -> Iterator[None]:
        """Inside the block the model holds the averaged parameters; afterwards its own again."""
        import torch

        params = dict(model.named_parameters())
        if set(params) != set(self.average):
            raise ValueError("the model's parameters are not the ones being averaged")
        with torch.no_grad():
            own = {name: p.detach().clone() for name, p in params.items()}
            for name, p in params.items():
                p.copy_(self.average[name])
        try:
            yield
        finally:
            with torch.no_grad():
                for name, p in params.items():
                    p.copy_(own[name])
