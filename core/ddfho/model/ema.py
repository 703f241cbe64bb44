"""An exponential moving average of a model's weights (``train.ema_decay``).

After every optimiser step ``avg = decay * avg + (1 - decay) * w`` for each floating-point
entry of the model's state dict (parameters and batch-norm statistics alike); integer
entries (batch counters) are copied. The average is saved in the training checkpoints
and evaluated beside the raw weights at validation time.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch
from torch import nn

from ddfho.errors import DdfhoError


def _net(model: nn.Module) -> nn.Module:
    return model.module if hasattr(model, "module") else model  # DDP wrapper


class WeightAverage:
    """EMA of ``model``'s state dict (``model`` may be DDP-wrapped); starts at the current weights."""

    def __init__(self, model: nn.Module, decay: float) -> None:
        if not 0.0 < float(decay) < 1.0:
            raise DdfhoError(f"train.ema_decay = {decay} must lie in (0, 1), e.g. 0.999, or be 0 for no average")
        self.decay = float(decay)
        self.weights = {k: v.detach().clone() for k, v in _net(model).state_dict().items()}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        for k, v in _net(model).state_dict().items():
            avg = self.weights[k]
            if avg.is_floating_point():
                avg.lerp_(v.detach(), 1.0 - self.decay)
            else:
                avg.copy_(v)

    def state_dict(self) -> dict:
        return {"decay": self.decay, "weights": self.weights}

    def load_state_dict(self, state: dict) -> None:
        if set(state.get("weights", {})) != set(self.weights):
            raise DdfhoError("the checkpoint's weight average does not fit this model; resume with the same --config")
        self.decay = float(state["decay"])
        self.weights = {k: v.detach().clone().to(self.weights[k].device) for k, v in state["weights"].items()}

    @contextmanager
    def applied(self, model: nn.Module):
        """Run a block with the averaged weights in ``model``; its own weights come back after."""
        net = _net(model)
        own = {k: v.detach().clone() for k, v in net.state_dict().items()}
        net.load_state_dict(self.weights)
        try:
            yield model
        finally:
            net.load_state_dict(own)
