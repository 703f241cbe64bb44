"""DDFHO / SDFBaseline end to end: shapes, ranges, ablation switches, gradients, parameter counts."""

import dataclasses

import pytest
import torch
from torch import nn

from ddfho.config import Config, LossConfig, ModelConfig
from ddfho.errors import DdfhoError
from ddfho.model import DDFHO, SDFBaseline, build_model, count_parameters, ddf_loss, sdf_loss
from ddfho.model.hand_features import GLOBAL_HAND_DIM, local_hand_dim
from ddfho.model.positional import positional_dim
from model_helpers import small_model_config

#: The recommended configurations (report these for configs/cpu.yaml and configs/paper.yaml).
PAPER = dict(encoder="resnet34", feature_dim=384, mlp_width=512)
CPU = dict(encoder="resnet18", feature_dim=128, mlp_width=256)


def test_forward_shapes_and_ranges(batch):
    model = build_model(small_model_config()).eval()
    with torch.no_grad():
        out = model(batch)
    assert set(out) == {"vis_logit", "dist"}
    assert out["vis_logit"].shape == out["dist"].shape == (2, 16)
    assert torch.isfinite(out["vis_logit"]).all() and (out["dist"] >= 0).all()
    # encode once, query chunks: same values
    with torch.no_grad():
        pyr = model.encode_image(batch)
        a = model.query(pyr, batch, batch["rays_o"][:, :5], batch["rays_d"][:, :5])
    assert torch.allclose(a["dist"], out["dist"][:, :5], atol=1e-5)


def test_visibility_head_reaches_both_ends(batch):
    model = build_model(small_model_config()).eval()
    assert type(model.vis_head) is nn.Linear  # plain linear logit, no squashing after it
    with torch.no_grad():
        model.vis_head.weight.zero_()
        model.vis_head.bias.fill_(-10.0)
        low = torch.sigmoid(model(batch)["vis_logit"])
        model.vis_head.bias.fill_(10.0)
        high = torch.sigmoid(model(batch)["vis_logit"])
    assert (low < 0.01).all() and (high > 0.99).all()


def test_visibility_learns_both_labels():
    """A few steps on one image: P(hit) goes below 0.01 on misses and above 0.99 on hits."""
    from model_helpers import make_batch

    b = make_batch(b=1, r=8, seed=1)
    b["rays_hit"] = torch.tensor([[1.0, 0.0] * 4])
    model = build_model(small_model_config())
    opt = torch.optim.Adam(model.parameters(), lr=5e-3)
    cfg = LossConfig(symmetry=False)
    for _ in range(80):  # 40 steps sat at the 0.99 bound, on either side by float rounding alone
        loss, _ = ddf_loss(model(b), b, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        p = torch.sigmoid(model(b)["vis_logit"])[0]
    assert (p[0::2] > 0.99).all() and (p[1::2] < 0.01).all()


@pytest.mark.parametrize("switch", [{}, {"rfa": False}, {"ihf": False}, {"global_hand": False},
                                    {"rfa": False, "ihf": False, "global_hand": False}])
def test_ablation_switches_change_input_dims(batch, switch):
    cfg = small_model_config(**switch)
    model = build_model(cfg)
    want = (positional_dim(3, cfg.pe_freqs_origin) + positional_dim(3, cfg.pe_freqs_dir) + cfg.feature_dim
            + GLOBAL_HAND_DIM * cfg.global_hand + local_hand_dim(cfg.ihf_joints) * cfg.ihf)
    assert model.in_dim == want
    assert model.mlp.layers[0].in_features == want
    assert (model.ray_features.attn is None) == (not cfg.rfa)
    out = model(batch)
    assert out["dist"].shape == (2, 16) and torch.isfinite(out["vis_logit"]).all()


def test_gradients_reach_encoder_attention_and_mlp(batch):
    model = build_model(small_model_config())
    pred, sym = model.forward_train(batch, symmetry=True)
    assert pred["dist"].shape == (2, 16) and sym["dist_a"].shape == sym["dist_b"].shape == (2, 4)
    loss, parts = ddf_loss(pred, batch, LossConfig(), sym)
    loss.backward()
    assert set(parts) == {"vis", "dist", "sym", "total"} and parts["sym"] > 0
    for name, p in [("stem conv", model.encoder.stem[0].weight), ("layer4", model.encoder.stages[-1][0].conv1.weight),
                    ("projection", model.encoder.proj[2].weight), ("attention", model.ray_features.attn.in_proj_weight),
                    ("mlp first", model.mlp.layers[0].weight), ("mlp last", model.mlp.layers[-1].weight),
                    ("vis head", model.vis_head.weight), ("dist head", model.dist_head[0].weight)]:
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_forward_train_without_symmetry_and_errors(batch):
    model = build_model(small_model_config())
    pred, sym = model.forward_train(batch, symmetry=False)
    assert sym is None
    with pytest.raises(DdfhoError, match="sym_pred"):
        ddf_loss(pred, batch, LossConfig(symmetry=True))
    bad = dict(batch)
    del bad["joints_n"]
    with pytest.raises(DdfhoError, match="joints_n"):
        model(bad)
    with pytest.raises(DdfhoError, match="rays_o"):
        model(batch, batch["rays_o"][0], batch["rays_d"][0])


def test_sdf_baseline(batch):
    model = build_model(small_model_config(kind="sdf"))
    assert isinstance(model, SDFBaseline)
    out = model(batch)
    assert out["sdf"].shape == (2, 8) and torch.isfinite(out["sdf"]).all()
    loss, parts = sdf_loss(out, batch)
    loss.backward()
    assert model.encoder.stem[0].weight.grad.abs().sum() > 0 and model.mlp.layers[0].weight.grad.abs().sum() > 0
    off = build_model(small_model_config(kind="sdf", global_hand=False))
    assert off.in_dim == model.in_dim - 48
    assert off(batch, batch["points"][:, :3])["sdf"].shape == (2, 3)


def test_sdf_loss_is_clamped():
    pred = {"sdf": torch.tensor([[0.5, -0.5, 0.05]])}
    batch = {"sdf": torch.tensor([[0.2, -0.3, 0.0]])}
    loss, _ = sdf_loss(pred, batch, clamp=0.1)
    assert loss.item() == pytest.approx(0.05 / 3)


def test_build_model_from_config_and_kinds():
    cfg = Config(model=small_model_config())
    assert isinstance(build_model(cfg), DDFHO)
    with pytest.raises(DdfhoError):
        build_model(dataclasses.replace(small_model_config(), kind="nerf"))
    with pytest.raises(DdfhoError):
        build_model("ddf")


def test_parameter_counts_paper_and_cpu(capsys):
    paper = count_parameters(build_model(ModelConfig(**PAPER)))
    cpu = count_parameters(build_model(ModelConfig(**CPU)))
    sdf_paper = count_parameters(build_model(ModelConfig(kind="sdf", encoder="resnet34", feature_dim=256, mlp_width=512)))
    with capsys.disabled():
        print(f"\n[params] paper DDF {PAPER}: {paper / 1e6:.2f}M; cpu DDF {CPU}: {cpu / 1e6:.2f}M; "
              f"paper-like SDF (resnet34, 256, 512): {sdf_paper / 1e6:.2f}M")
    assert abs(paper - 24.5e6) < 0.2e6  # the paper reports 24.5M
    assert cpu < paper / 2


def test_forward_under_autocast_is_finite(batch):
    """The mixed-precision path (CPU bfloat16 here; CUDA float16 in training) runs and stays finite."""
    model = build_model(small_model_config()).eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(batch)
    assert torch.isfinite(out["vis_logit"].float()).all() and (out["dist"].float() >= 0).all()
