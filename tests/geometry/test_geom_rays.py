"""Rays and their 2-D images (the paper's projected ray for 2-D ray features)."""

import torch

from ddfho.geometry import image_ray, intrinsics, normalize, points_at, project
from ddfho.geometry.rays import clip_segment_to_front

D = torch.float64
K = intrinsics(300.0, 310.0, 127.5, 95.5).to(D)


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def test_normalize_and_points_at():
    v = torch.tensor([[3.0, 0, 4], [0, 0, 0]], dtype=D)
    n = normalize(v)
    assert torch.allclose(n[0], torch.tensor([0.6, 0, 0.8], dtype=D)) and torch.equal(n[1], torch.zeros(3, dtype=D))
    o, d = torch.zeros(2, 3, dtype=D), n
    assert torch.allclose(points_at(o, d, torch.tensor([5.0, 1.0], dtype=D))[0], torch.tensor([3.0, 0, 4], dtype=D))
    # K samples per ray
    t = torch.linspace(0, 1, 4, dtype=D).expand(2, 4)
    assert points_at(o[:, None], d[:, None], t).shape == (2, 4, 3)


def test_samples_lie_on_the_projected_ray():
    gen = torch.Generator().manual_seed(0)
    B, R = 2, 300
    o = torch.randn(B, R, 3, generator=gen, dtype=D) * 0.2
    o[..., 2] += 1.0
    d = normalize(torch.randn(B, R, 3, generator=gen, dtype=D))
    d[..., 2] = d[..., 2].abs()  # forward-going rays: never clipped
    d = normalize(d)
    L = 0.3
    res = image_ray(o, d, K, L, num_samples=8)
    assert res.samples_px.shape == (B, R, 8, 2) and res.degenerate.shape == (B, R)
    assert not res.degenerate.any()
    assert torch.allclose(res.start_px, project(o, K), atol=1e-10)
    assert torch.allclose(res.end_px, project(o + L * d, K), atol=1e-10)
    assert torch.allclose(res.samples_px[..., 0, :], res.start_px) and torch.allclose(res.samples_px[..., -1, :], res.end_px)
    # every sample is on the 2-D line of the projected 3-D ray, evenly spaced
    direction = res.end_px - res.start_px
    rel = res.samples_px - res.start_px[..., None, :]
    assert (_cross2(rel, direction[..., None, :]).abs() / direction.norm(dim=-1)[..., None] < 1e-9).all()
    steps = (res.samples_px[..., 1:, :] - res.samples_px[..., :-1, :]).norm(dim=-1)
    assert torch.allclose(steps, steps[..., :1].expand_as(steps), atol=1e-9)
    # the image of any 3-D point of the segment lies on that same 2-D line
    mid = points_at(o, d, torch.full((B, R), L / 3, dtype=D))
    pm = project(mid, K)
    assert (_cross2(pm - res.start_px, direction).abs() / direction.norm(dim=-1) < 1e-9).all()


def test_ray_through_camera_centre_is_degenerate():
    gen = torch.Generator().manual_seed(1)
    P = torch.randn(50, 3, generator=gen, dtype=D) * 0.2
    P[:, 2] = P[:, 2].abs() + 0.5
    away = normalize(P)  # direction parallel to P - camera centre
    res = image_ray(P, away, K, 0.5)
    assert res.degenerate.all()
    expected = project(P, K)
    assert torch.allclose(res.samples_px, expected[:, None].expand(50, 8, 2), atol=1e-12)
    # heading towards (and past) the camera centre: still one point, still finite
    res2 = image_ray(P, -away, K, 10.0)
    assert res2.degenerate.all() and torch.isfinite(res2.samples_px).all()
    assert torch.allclose(res2.samples_px, expected[:, None].expand(50, 8, 2), atol=1e-6)


def test_ray_pointing_behind_the_camera_is_finite_and_clipped():
    P = torch.tensor([[0.1, -0.05, 0.5], [0.0, 0.0, -1.0], [0.2, 0.1, -0.2]], dtype=D)
    d = normalize(torch.tensor([[0.3, 0.2, -1.0], [0.1, 0.0, -1.0], [0.0, 0.1, 1.0]], dtype=D))
    L = 2.0
    res = image_ray(P, d, K, L, z_near=1e-2)
    assert torch.isfinite(res.start_px).all() and torch.isfinite(res.end_px).all()
    assert torch.isfinite(res.samples_px).all()
    assert not res.degenerate[0]
    # ray 0: origin in front, far end clipped to the near plane z = 0.01
    s_cross = (1e-2 - P[0, 2]) / d[0, 2]
    assert torch.allclose(res.start_px[0], project(P[0], K))
    assert torch.allclose(res.end_px[0], project(P[0] + s_cross * d[0], K))
    # ray 2: origin behind the camera, heading forward: starts where it crosses z_near
    seg = clip_segment_to_front(P, d, L, 1e-2)
    assert seg.visible.tolist() == [True, False, True]
    assert torch.allclose(points_at(P[2], d[2], seg.s_start[2])[2], torch.tensor(1e-2, dtype=D))
    assert torch.allclose(res.end_px[2], project(P[2] + L * d[2], K))


def test_image_ray_is_differentiable():
    o = torch.tensor([[0.1, 0.2, 1.0]], dtype=D, requires_grad=True)
    d = normalize(torch.tensor([[0.2, -0.1, 0.5]], dtype=D)).requires_grad_(True)
    image_ray(o, d, K, 0.2).samples_px.sum().backward()
    assert torch.isfinite(o.grad).all() and torch.isfinite(d.grad).all()
