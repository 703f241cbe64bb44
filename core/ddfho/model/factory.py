"""Build a model from a configuration; count parameters."""

from __future__ import annotations

from torch import nn

from ddfho.config import Config, ModelConfig
from ddfho.errors import DdfhoError


def build_model(cfg: Config | ModelConfig) -> nn.Module:
    """:class:`DDFHO` for ``model.kind == "ddf"``, :class:`SDFBaseline` for "sdf"."""
    from ddfho.model.ddf import DDFHO
    from ddfho.model.sdf import SDFBaseline

    m = cfg.model if isinstance(cfg, Config) else cfg
    if not isinstance(m, ModelConfig):
        raise DdfhoError(f"build_model needs a Config or ModelConfig, got {type(cfg).__name__}")
    if m.kind == "ddf":
        return DDFHO(m)
    if m.kind == "sdf":
        return SDFBaseline(m)
    raise DdfhoError(f"model.kind must be 'ddf' or 'sdf', got {m.kind!r}")


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameters (all, or only those with requires_grad)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
