"""train.compile: the torch.compile'd per-ray geometry computes the eager function, and a
failed compilation falls back to the eager function with one warning."""

import logging

import pytest
import torch

from ddfho.config import LossConfig
from ddfho.model import build_model, ddf_loss
from ddfho.model import compiled as C
from ddfho.model.hand_features import HandFeatures
from model_helpers import make_batch, small_model_config


def _loss_and_grads(model, batch):
    model.zero_grad()
    pred, sym = model.forward_train(batch)
    loss, _ = ddf_loss(pred, batch, LossConfig(), sym)
    loss.backward()
    return float(loss.detach()), {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}


def test_a_failed_compilation_falls_back_to_the_eager_function(monkeypatch, caplog):
    def broken_compile(fn, **kwargs):
        def run(*args, **kw):
            raise RuntimeError("no C++ compiler found\nmore detail")
        return run

    monkeypatch.setattr(torch, "compile", broken_compile)
    monkeypatch.setattr(C, "_REGISTRY", {})
    torch.manual_seed(0)
    model = build_model(small_model_config())
    batch = make_batch(b=2, r=30, m=8, size=64, seed=1)
    eager, g_eager = _loss_and_grads(model, batch)
    model.compile_geometry()
    with caplog.at_level(logging.WARNING, logger="ddfho.model.compiled"):
        fallback, g_fallback = _loss_and_grads(model, batch)
        again, _ = _loss_and_grads(model, batch)
    assert fallback == again and abs(fallback - eager) <= 1e-6 * abs(eager)
    for name, g in g_eager.items():  # the fallback runs the traced (per-ray) form eagerly: rounding only
        # (with one thread the batch-norm biases' sums round up to 2.3e-6 of their largest entry)
        torch.testing.assert_close(g_fallback[name], g, rtol=1e-4, atol=1e-5 * float(g.abs().max()), msg=name)
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 2  # one per compiled function, once each, not once per step
    assert all("no C++ compiler found" in w and "eager" in w for w in warnings)
    assert all(c.failed for c in C._REGISTRY.values())


def test_geometry_is_not_compiled_unless_asked():
    model = build_model(small_model_config())
    assert not model.ray_features.use_compiled and not model.hand_features.use_compiled
    model.compile_geometry()
    assert model.ray_features.use_compiled and model.hand_features.use_compiled
    model.compile_geometry(False)
    assert not model.ray_features.use_compiled and not model.hand_features.use_compiled


def test_per_ray_hand_features_equal_the_per_hand_loop(monkeypatch):
    """The loop-free form the compiler traces (per-ray gathered joint frames) gives the same features."""
    from ddfho.model import hand_features as H

    b = make_batch(b=3, r=50, size=64, seed=7)
    order = torch.randperm(150, generator=torch.Generator().manual_seed(1))
    image = torch.arange(3).repeat_interleave(50)[order]
    o, d = b["rays_o"].reshape(-1, 3)[order], b["rays_d"].reshape(-1, 3)[order]
    module = HandFeatures(global_hand=True, ihf=True, ihf_joints=8)
    loop = module.flat(o, d, image, b["joints_n"], b["joint_frames_n"])
    traced_form = C.MaybeCompiled(H.per_ray_hand_features)
    traced_form.failed = True  # run the form the compiler is given, eagerly
    monkeypatch.setattr(C, "_REGISTRY", {H.per_ray_hand_features: traced_form})
    module.use_compiled = True
    gathered = module.flat(o, d, image, b["joints_n"], b["joint_frames_n"])
    torch.testing.assert_close(gathered, loop, rtol=1e-6, atol=1e-6)


@pytest.mark.slow
def test_compiled_geometry_gives_the_eager_loss_and_gradients():
    """Minutes on 2 cores (inductor compiles two functions once)."""
    torch.manual_seed(0)
    model = build_model(small_model_config())
    batch = make_batch(b=3, r=40, m=12, size=64, seed=4)
    eager, g_eager = _loss_and_grads(model, batch)
    model.compile_geometry()
    first, g_first = _loss_and_grads(model, batch)
    assert not any(c.failed for c in C._REGISTRY.values()), "torch.compile failed here; see the warning"
    assert abs(first - eager) <= 1e-4 * abs(eager)
    for name, g in g_eager.items():
        torch.testing.assert_close(g_first[name], g, rtol=1e-3, atol=1e-5 * float(g.abs().max()), msg=name)
    # another ray count (fewer weighed pairs) reuses the compilation and is as deterministic as eager
    batch["sym_mask"][0] = 0.0
    a, g_a = _loss_and_grads(model, batch)
    b, g_b = _loss_and_grads(model, batch)
    assert a == b and all(torch.equal(g_a[n], g_b[n]) for n in g_a)
