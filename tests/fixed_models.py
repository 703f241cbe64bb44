"""Checkpoints with a known output, for tests of everything downstream of the model."""

from __future__ import annotations

import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fixed_checkpoint(path: Path, hit: bool = True, depth: float = 0.5) -> Path:
    """An untrained configs/test.yaml DDF-HO whose heads say "a sure hit at ``depth``"
    (normalised units) for every ray, or "no hit" for every ray (``hit=False``): any
    input then gives a closed blob inside the hand's domain ball (or nothing), in
    seconds, so reconstruction paths can be checked without a trained model."""
    import torch

    from ddfho.checkpoint import save_checkpoint
    from ddfho.config import load_config
    from ddfho.model.factory import build_model

    cfg = load_config(ROOT / "configs" / "test.yaml")
    torch.manual_seed(0)
    model = build_model(cfg.model)
    with torch.no_grad():
        model.vis_head.weight.zero_()
        model.vis_head.bias.fill_(8.0 if hit else -8.0)
        model.dist_head[0].weight.zero_()
        model.dist_head[0].bias.fill_(math.log(math.expm1(depth)))  # softplus^-1(depth)
    return save_checkpoint(path, model=model, cfg=cfg, step=0, epoch=0)
