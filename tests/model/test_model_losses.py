"""ddf_loss: visibility BCE, hit-masked distance, symmetry term."""

import pytest
import torch
import torch.nn.functional as F

from ddfho.config import LossConfig
from ddfho.model import build_model, ddf_loss, symmetry_loss
from model_helpers import make_batch, small_model_config


def _pred(b):
    g = torch.Generator().manual_seed(5)
    return {"vis_logit": torch.randn(b["rays_hit"].shape, generator=g), "dist": torch.rand(b["rays_hit"].shape, generator=g)}


def test_ddf_loss_parts(batch):
    pred = _pred(batch)
    cfg = LossConfig(lambda_dist=5.0, lambda_sym=0.5, symmetry=False)
    total, parts = ddf_loss(pred, batch, cfg)
    vis = F.binary_cross_entropy(torch.sigmoid(pred["vis_logit"]), batch["rays_hit"])
    dist = (batch["rays_hit"] * (pred["dist"] - batch["rays_dist"]).abs()).sum() / batch["rays_hit"].numel()
    assert parts["vis"].item() == pytest.approx(vis.item(), rel=1e-5)
    assert parts["dist"].item() == pytest.approx(dist.item(), rel=1e-5)
    assert parts["sym"].item() == 0.0
    assert total.item() == pytest.approx(vis.item() + 5.0 * dist.item(), rel=1e-5)


def test_symmetry_loss_zero_for_equal_predictions_positive_otherwise(batch):
    pred = _pred(batch)
    cfg = LossConfig(symmetry=True)
    d = torch.rand(2, 4)
    _, parts = ddf_loss(pred, batch, cfg, {"dist_a": d, "dist_b": d.clone()})
    assert parts["sym"].item() == 0.0
    _, parts = ddf_loss(pred, batch, cfg, {"dist_a": d, "dist_b": d + 0.1})
    assert parts["sym"].item() == pytest.approx(0.1, rel=1e-4)
    # no valid pair -> exactly zero, also with different predictions
    nb = dict(batch, sym_mask=torch.zeros(2, 4))
    _, parts = ddf_loss(pred, nb, cfg, {"dist_a": d, "dist_b": d + 1.0})
    assert parts["sym"].item() == 0.0
    # symmetry switched off -> zero and sym_pred not needed
    _, parts = ddf_loss(pred, batch, LossConfig(symmetry=False), {"dist_a": d, "dist_b": d + 1.0})
    assert parts["sym"].item() == 0.0
    # only masked pairs count: a difference on an invalid pair changes nothing
    w = batch["sym_mask"] * batch["sym_hit"]
    e = d.clone()
    e[w == 0] += 3.0
    assert symmetry_loss(d, e, w).item() == 0.0


def test_symmetry_loss_through_the_model_identical_pairs_vs_mirrored():
    b = make_batch(seed=2)
    model = build_model(small_model_config()).eval()
    cfg = LossConfig(symmetry=True)
    same = dict(b, sym_b_o=b["sym_a_o"].clone(), sym_b_d=b["sym_a_d"].clone())
    with torch.no_grad():
        pred, sym = model.forward_train(same)
        _, parts = ddf_loss(pred, same, cfg, sym)
        assert parts["sym"].item() < 1e-6
        pred, sym = model.forward_train(b)  # real mirrors through an untrained, asymmetric network
        _, parts = ddf_loss(pred, b, cfg, sym)
    assert parts["sym"].item() > 1e-6
