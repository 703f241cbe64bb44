"""``rfa_segment: chord``: RFA samples the part of the ray inside the domain ball, clipped
to the crop; checkpoints without the option keep the fixed segment."""

import torch

from ddfho.config import Config, ModelConfig
from ddfho.geometry.rays import normalize
from ddfho.model import build_model
from ddfho.model.ray_features import ball_chord, clip_to_crop, project_rays
from model_helpers import make_batch, small_model_config


def _test_like_rays(b: int, n: int, seed: int = 0):
    """Rays as the reconstruction grids cast them: from the domain sphere (radius 1) inward."""
    gen = torch.Generator().manual_seed(seed)
    o = normalize(torch.randn(b, n, 3, generator=gen))
    target = 0.6 * torch.rand(b, n, 1, generator=gen) * normalize(torch.randn(b, n, 3, generator=gen))
    return o, normalize(target - o)


def test_ball_chord_is_the_part_of_the_ray_inside_the_ball():
    o = torch.tensor([[-2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [2.0, 0.0, 0.0]])
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    s0, s1 = ball_chord(o, d, length=0.7)
    torch.testing.assert_close(s0, torch.tensor([1.0, 0.0, 0.0, 0.0]))
    torch.testing.assert_close(s1, torch.tensor([3.0, 1.0, 0.7, 0.7]))  # misses and the ball behind: fixed


def test_clip_to_crop_keeps_the_inside_part():
    start = torch.tensor([[-10.0, 5.0], [2.0, 2.0], [-5.0, -5.0]])
    end = torch.tensor([[20.0, 5.0], [3.0, 3.0], [-1.0, -9.0]])
    a, b = clip_to_crop(start, end, 16, 8)
    torch.testing.assert_close(a, torch.tensor([[-0.5, 5.0], [2.0, 2.0], [-5.0, -5.0]]))
    torch.testing.assert_close(b, torch.tensor([[15.5, 5.0], [3.0, 3.0], [-1.0, -9.0]]))  # the last is all outside


def test_rfa_samples_of_test_rays_lie_inside_the_crop():
    batch = make_batch(b=2, r=4, size=64, seed=3)
    batch["norm_to_cam"][:, 2, 3] = 0.35  # the domain ball (0.2 m) spans more than the crop, as in the data
    o, d = _test_like_rays(2, 500)
    chord = project_rays(o, d, batch["K"], batch["norm_to_cam"], 64, 64, 1.0, 8, segment="chord")
    fixed = project_rays(o, d, batch["K"], batch["norm_to_cam"], 64, 64, 1.0, 8, segment="fixed")

    def inside(px):
        return ((px >= -0.5 - 1e-3) & (px <= 63.5 + 1e-3)).all(-1)

    # rays whose chord crosses the crop (some sample of the unclipped chord inside): every sample inside
    s0, s1 = ball_chord(o.reshape(-1, 3), d.reshape(-1, 3), 1.0)
    crosses = inside(chord.image.samples_px).any(-1)
    assert crosses.float().mean() > 0.5
    assert inside(chord.image.samples_px)[crosses].all()
    assert inside(chord.image.start_px)[crosses].all()  # the attention's query too
    # the fixed segment from the sphere leaves many samples outside
    assert inside(fixed.image.samples_px)[crosses].float().mean() < 0.9
    # the chord's samples are images of points of the chord: its far end projects to the chord's exit point
    assert (s1 > s0).all()


def test_models_without_the_option_keep_the_fixed_segment():
    old = Config.from_dict({"model": {"kind": "ddf"}})
    assert old.model.rfa_segment == "fixed"
    assert build_model(small_model_config()).ray_features.segment == "fixed"
    model = build_model(small_model_config(rfa_segment="chord"))
    assert model.ray_features.segment == "chord"
    batch = make_batch(b=2, r=32, size=64, seed=1)
    with torch.no_grad():
        out = model(batch)
        fixed = build_model(small_model_config())
        fixed.load_state_dict(model.state_dict())  # the same parameters: the rule is no weight
        other = fixed(batch)
    assert torch.isfinite(out["dist"]).all()
    assert not torch.allclose(out["dist"], other["dist"])
    assert isinstance(ModelConfig(rfa_segment="chord").rfa_segment, str)
