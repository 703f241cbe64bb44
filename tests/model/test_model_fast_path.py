"""The fast query path (flat ray list, one embedding-bag lookup for all pyramid levels,
reassociated single-query attention, per-hand feature precomputation, skipped pairs)
computes the same function as the straightforward one kept in ``reference_ddf``."""

import pytest
import torch
import torch.nn.functional as F

from ddfho.config import LossConfig
from ddfho.model import build_model, ddf_loss
from ddfho.model.feature_table import feature_table, sample_table
from ddfho.model.hand_features import HandFeatures
from ddfho.model.ray_features import ray_attention, single_query_attention
from model_helpers import make_batch, small_model_config
from reference_ddf import hand_features, reference_forward_train, reference_query, sample_features


def _batch_with_edge_cases():
    b = make_batch(b=3, r=40, m=12, size=64, seed=4)
    b["sym_mask"][1] = 0.0  # an asymmetric object: none of its pairs count
    b["sym_hit"][0, :5] = 0.0  # pairs whose first ray misses count neither
    # rays through the camera centre (their 2-D ray is a dot) and rays far outside the crop
    centre = torch.linalg.inv(b["norm_to_cam"])[:, :3, 3]
    axis = centre / centre.norm(dim=-1, keepdim=True)
    b["rays_o"][:, 0] = centre + 0.5 * (-axis)
    b["rays_d"][:, 0] = -axis
    b["rays_o"][:, 1] = 40.0
    return b


def _loss_and_grads(model, batch, forward):
    model.zero_grad()
    pred, sym = forward(model, batch)
    loss, _ = ddf_loss(pred, batch, LossConfig(), sym)
    loss.backward()
    return loss.detach(), {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("cfg", [{}, {"pyramid_levels": 3, "rfa_heads": 4}, {"rfa": False, "ihf": False}])
def test_fast_training_pass_equals_the_reference(cfg):
    torch.manual_seed(0)
    model = build_model(small_model_config(**cfg))
    batch = _batch_with_edge_cases()
    slow, g_slow = _loss_and_grads(model, batch, reference_forward_train)
    fast, g_fast = _loss_and_grads(model, batch, lambda m, b: m.forward_train(b))
    assert abs(float(fast) - float(slow)) <= 1e-4 * abs(float(slow))
    assert g_fast.keys() == g_slow.keys()
    for name, g in g_slow.items():
        torch.testing.assert_close(g_fast[name], g, rtol=1e-3, atol=1e-5 * float(g.abs().max()), msg=name)


def test_fast_query_equals_the_reference():
    torch.manual_seed(0)
    model = build_model(small_model_config()).eval()
    batch = _batch_with_edge_cases()
    with torch.no_grad():
        pyramid = model.encode_image(batch)
        slow = reference_query(model, pyramid, batch, batch["rays_o"], batch["rays_d"])
        fast = model.query(pyramid, batch)
        chunk = model.query(feature_table(pyramid), batch, batch["rays_o"][:, 5:9], batch["rays_d"][:, 5:9])
    for k in slow:
        torch.testing.assert_close(fast[k], slow[k], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(chunk[k], slow[k][:, 5:9], rtol=1e-4, atol=1e-5)


def test_table_sampling_equals_grid_sample_per_level_values_and_gradients():
    gen = torch.Generator().manual_seed(1)
    pyramid = [torch.randn(2, 5, s, s + 3, generator=gen, requires_grad=True) for s in (16, 8, 4)]
    grid = torch.rand(2, 300, 2, generator=gen) * 2.6 - 1.3  # inside, on the border band and outside
    grid[0, :3] = torch.tensor([[-1.0, -1.0], [1.0, 1.0], [50.0, -80.0]])
    slow = sample_features(pyramid, grid)
    image = torch.arange(2).repeat_interleave(300)
    fast = sample_table(feature_table(pyramid), grid.reshape(-1, 2), image).reshape(2, 300, 5)
    torch.testing.assert_close(fast, slow, rtol=1e-4, atol=1e-5)
    assert fast[0, 2].abs().max() == 0  # far outside: zero padding
    w = torch.randn(2, 300, 5, generator=gen)
    g_slow = torch.autograd.grad((slow * w).sum(), pyramid)
    g_fast = torch.autograd.grad((fast * w).sum(), pyramid)
    for a, b in zip(g_fast, g_slow):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_single_query_attention_equals_multihead_attention():
    gen = torch.Generator().manual_seed(2)
    attn = torch.nn.MultiheadAttention(16, 4, batch_first=True)
    q, keys = torch.randn(50, 16, generator=gen), torch.randn(50, 7, 16, generator=gen)
    ref, _ = attn(q[:, None], keys, keys, need_weights=False)
    torch.testing.assert_close(single_query_attention(attn, q, keys), ref[:, 0], rtol=1e-5, atol=1e-6)


def test_ray_attention_values_and_gradients_equal_multihead_attention():
    """The hand-written backward of the F2D attention gives autograd's gradients of
    ``F_p + keep * MultiheadAttention(F_p, keys, keys)`` (keys, every parameter; masked rays)."""
    gen = torch.Generator().manual_seed(3)
    attn = torch.nn.MultiheadAttention(16, 4, batch_first=True)
    with torch.no_grad():
        attn.in_proj_bias.normal_(generator=gen)
        attn.out_proj.bias.normal_(generator=gen)
    keys = torch.randn(60, 7, 16, generator=gen)
    keep = (torch.rand(60, generator=gen) > 0.2).float()
    upstream = torch.randn(60, 16, generator=gen)

    def grads(fn):
        attn.zero_grad()
        k = keys.clone().requires_grad_()
        out = fn(k)
        out.backward(upstream)
        return out.detach(), k.grad, {n: p.grad.clone() for n, p in attn.named_parameters()}

    def reference(k):
        att, _ = attn(k[:, :1], k, k, need_weights=False)
        return k[:, 0] + att[:, 0] * keep[:, None]

    out, g_keys, g_par = grads(lambda k: ray_attention(attn, k, keep))
    ref_out, ref_keys, ref_par = grads(reference)
    torch.testing.assert_close(out, ref_out, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(g_keys, ref_keys, rtol=1e-4, atol=1e-5)
    for name, g in ref_par.items():
        torch.testing.assert_close(g_par[name], g, rtol=1e-4, atol=1e-5, msg=name)


def test_flat_hand_features_equal_the_dense_ones():
    b = make_batch(b=3, r=200, size=64, seed=5)
    module = HandFeatures(global_hand=True, ihf=True, ihf_joints=8)
    dense = hand_features(module, b["rays_o"], b["rays_d"], b["joints_n"], b["joint_frames_n"])
    # a flat list in which the hands' rays are interleaved
    order = torch.randperm(3 * 200, generator=torch.Generator().manual_seed(0))
    image = torch.arange(3).repeat_interleave(200)[order]
    flat = module.flat(b["rays_o"].reshape(-1, 3)[order], b["rays_d"].reshape(-1, 3)[order], image,
                       b["joints_n"], b["joint_frames_n"])
    torch.testing.assert_close(flat, dense.reshape(-1, dense.shape[-1])[order], rtol=1e-5, atol=1e-5)
    one = module.flat(b["rays_o"][1], b["rays_d"][1], torch.zeros(200, dtype=torch.long), b["joints_n"][1:2],
                      b["joint_frames_n"][1:2])  # one hand, as in reconstruction
    torch.testing.assert_close(one, dense[1], rtol=1e-5, atol=1e-5)


def test_pairs_the_loss_does_not_weigh_are_not_queried():
    torch.manual_seed(0)
    model = build_model(small_model_config())
    batch = _batch_with_edge_cases()
    rows = []
    model.vis_head.register_forward_hook(lambda mod, args, out: rows.append(args[0].shape[0]))
    pred, sym = model.forward_train(batch)
    weighed = int(((batch["sym_mask"] * batch["sym_hit"]) > 0).sum())
    assert rows == [3 * 40 + 2 * weighed] and weighed < 3 * 12
    assert sym["dist_a"].shape == sym["dist_b"].shape == (3, 12)
    assert (sym["dist_a"][1] == 0).all() and (sym["dist_b"][0, :5] == 0).all()
    batch["sym_mask"].zero_()  # no symmetric object in the batch: the pairs cost nothing at all
    rows.clear()
    model.forward_train(batch)
    assert rows == [3 * 40]
    # ... and the loss is the one of querying every pair
    slow, _ = _loss_and_grads(model, batch, reference_forward_train)
    fast, _ = _loss_and_grads(model, batch, lambda m, b: m.forward_train(b))
    assert abs(float(fast) - float(slow)) <= 1e-4 * abs(float(slow))


def test_encoder_projection_is_the_1x1_convolution():
    model = build_model(small_model_config())
    image = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        pyramid = model.encoder(image)
        x = (image - model.encoder.mean) / model.encoder.std
        stem = model.encoder.stem(x)
        torch.testing.assert_close(pyramid[0], F.conv2d(stem, model.encoder.proj[0].weight, model.encoder.proj[0].bias),
                                   rtol=1e-4, atol=1e-5)
