"""Training losses.

DDF-HO (the paper's Sec. 3.4)::

    L = L_vis + lambda_dist * L_D + lambda_sym * L_s
    L_vis = mean over rays of BCE-with-logits(vis_logit, rays_hit)
    L_D   = sum over rays of hit * |D_hat - D| / (number of rays)
    L_s   = sum over pairs of w * |D_hat(B1) - D_hat(B2)| / sum of w,   w = sym_mask * sym_hit

``L_D`` is normalised by the number of *rays* (B x R), i.e. the paper's per-ray term
``xi |D_hat - D|`` averaged over all rays; misses contribute zero. (Dividing by the
number of hits instead would weigh distance more for images with few hits.) ``L_s``
is a mean over the valid pairs, exactly 0 when there are none or ``cfg.symmetry`` is
False.

SDF baseline: L1 between SDF prediction and ground truth, both clamped to
``[-clamp, clamp]`` (DeepSDF / IHOI), normalised units.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ddfho.config import LossConfig
from ddfho.data import batch as B
from ddfho.errors import DdfhoError
from ddfho.model import _inputs

#: SDF clamp (normalised units; 0.1 = 2 cm).
SDF_CLAMP = 0.1


def symmetry_loss(dist_a: torch.Tensor, dist_b: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Mean of ``|dist_a - dist_b|`` over pairs with ``weight`` (B, M) > 0 (weighted); 0 when none."""
    w = weight.to(dist_a.dtype)
    return (w * (dist_a - dist_b).abs()).sum() / w.sum().clamp_min(1.0)


def ddf_loss(pred: dict, batch: dict, cfg: LossConfig, sym_pred: dict | None = None) -> tuple[torch.Tensor, dict]:
    """The DDF-HO loss.

    Args:
        pred: {"vis_logit": (B, R), "dist": (B, R)} for the batch's rays.
        batch: needs rays_hit, rays_dist (B, R); with ``cfg.symmetry`` also sym_hit, sym_mask (B, M).
        cfg: weights and the symmetry switch.
        sym_pred: {"dist_a": (B, M), "dist_b": (B, M)}, the predicted distances of the
            mirrored sets B1 and B2 (:meth:`DDFHO.forward_train`); needed when ``cfg.symmetry``.

    Returns:
        ``(total, parts)``: scalar loss and detached scalars {"vis", "dist", "sym", "total"}.
    """
    _inputs.require(batch, B.RAYS_HIT, B.RAYS_DIST)
    logit, dist = pred["vis_logit"], pred["dist"]
    hit = batch[B.RAYS_HIT].to(logit.dtype)
    if logit.shape != hit.shape or dist.shape != hit.shape:
        raise DdfhoError(f"predictions {tuple(logit.shape)}/{tuple(dist.shape)} do not match rays_hit {tuple(hit.shape)}")
    l_vis = F.binary_cross_entropy_with_logits(logit.float(), hit.float())
    l_dist = (hit.float() * (dist.float() - batch[B.RAYS_DIST].float()).abs()).mean()
    l_sym = l_vis.new_zeros(())
    if cfg.symmetry:
        if sym_pred is None:
            raise DdfhoError("loss.symmetry is on but no mirrored-pair predictions were given; pass sym_pred "
                             "(DDFHO.forward_train) or set loss.symmetry: false")
        _inputs.require(batch, B.SYM_HIT, B.SYM_MASK)
        a, b = sym_pred["dist_a"].float(), sym_pred["dist_b"].float()
        w = batch[B.SYM_MASK].float() * batch[B.SYM_HIT].float()
        if a.shape != w.shape or b.shape != w.shape:
            raise DdfhoError(f"sym predictions {tuple(a.shape)}/{tuple(b.shape)} do not match sym_mask {tuple(w.shape)}")
        l_sym = symmetry_loss(a, b, w)
    total = l_vis + cfg.lambda_dist * l_dist + cfg.lambda_sym * l_sym
    parts = {"vis": l_vis.detach(), "dist": l_dist.detach(), "sym": l_sym.detach(), "total": total.detach()}
    return total, parts


def sdf_loss(pred: dict, batch: dict, clamp: float = SDF_CLAMP) -> tuple[torch.Tensor, dict]:
    """L1 on clamped SDF: ``mean |clamp(sdf_hat) - clamp(sdf)|``. pred {"sdf": (B, P)}, batch sdf (B, P)."""
    _inputs.require(batch, B.SDF)
    s_hat, s = pred["sdf"].float(), batch[B.SDF].float()
    if s_hat.shape != s.shape:
        raise DdfhoError(f"sdf prediction {tuple(s_hat.shape)} does not match batch sdf {tuple(s.shape)}")
    total = (s_hat.clamp(-clamp, clamp) - s.clamp(-clamp, clamp)).abs().mean()
    return total, {"sdf": total.detach(), "total": total.detach()}
