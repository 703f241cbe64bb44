"""Ray / segment closest points and the nearest hand bone (P^S, P^D)."""

import torch

from ddfho.geometry import closest_bone, closest_points_ray_segment, normalize
from ddfho.geometry.segments import bone_endpoints
from ddfho.hand.skeleton import BONES

D = torch.float64


def _dist(o, d, a, b, s, u):
    return (o + s[..., None] * d - a - u[..., None] * (b - a)).norm(dim=-1)


def _random_cases(gen, n):
    o = torch.randn(n, 3, generator=gen, dtype=D)
    d = normalize(torch.randn(n, 3, generator=gen, dtype=D))
    a = torch.randn(n, 3, generator=gen, dtype=D)
    b = a + torch.randn(n, 3, generator=gen, dtype=D) * 0.7
    k = n // 5
    # parallel (same and opposite direction) segments, zero-length segments,
    # segments through the ray, rays starting on the segment
    b[:k] = a[:k] + d[:k] * torch.linspace(-2, 2, k, dtype=D)[:, None]
    b[k:2 * k] = a[k:2 * k]
    a[2 * k:3 * k] = o[2 * k:3 * k] + 1.3 * d[2 * k:3 * k] - 0.4 * (b[2 * k:3 * k] - a[2 * k:3 * k])
    o[3 * k:3 * k + 10] = a[3 * k:3 * k + 10] + 0.3 * (b[3 * k:3 * k + 10] - a[3 * k:3 * k + 10])
    # collinear: the ray runs along the segment's line
    a[3 * k + 10:3 * k + 20] = o[3 * k + 10:3 * k + 20] + d[3 * k + 10:3 * k + 20] * 0.5
    b[3 * k + 10:3 * k + 20] = o[3 * k + 10:3 * k + 20] - d[3 * k + 10:3 * k + 20] * 0.5
    return o, d, a, b


def test_closest_points_vs_brute_force():
    gen = torch.Generator().manual_seed(0)
    n = 200
    o, d, a, b = _random_cases(gen, n)
    res = closest_points_ray_segment(o, d, a, b)
    assert (res.s >= 0).all() and (res.u >= 0).all() and (res.u <= 1).all()
    assert torch.allclose(res.p_ray, o + res.s[:, None] * d) and torch.allclose(res.p_seg, a + res.u[:, None] * (b - a))
    assert torch.allclose(res.dist, (res.p_ray - res.p_seg).norm(dim=-1))

    # dense sampling of s in [0, big] and u in [0, 1]
    s = torch.linspace(0, 8.0, 801, dtype=D)
    u = torch.linspace(0, 1, 201, dtype=D)
    brute = []
    for i in range(0, n, 50):  # batched in chunks (64 MB each)
        p = o[i:i + 50, None] + s[None, :, None] * d[i:i + 50, None]  # (c, S, 3)
        q = a[i:i + 50, None] + u[None, :, None] * (b - a)[i:i + 50, None]  # (c, U, 3)
        brute.append(torch.cdist(p, q).amin((-1, -2)))
    brute = torch.cat(brute)
    step = 8.0 / 800 + (b - a).norm(dim=-1).max() / 200  # grid spacing bound
    assert (res.dist <= brute + 1e-12).all()  # never worse than any sampled point
    assert (res.dist >= brute - step).all()

    # exactness: no feasible point near the answer is closer (convex => global minimum)
    for ds in (-1e-4, 0.0, 1e-4):
        for du in (-1e-4, 0.0, 1e-4):
            s2 = (res.s + ds).clamp_min(0)
            u2 = (res.u + du).clamp(0, 1)
            assert (_dist(o, d, a, b, s2, u2) >= res.dist - 1e-12).all()


def test_parallel_and_zero_length_exact_values():
    o = torch.zeros(1, 3, dtype=D)
    d = torch.tensor([[1.0, 0, 0]], dtype=D)
    # parallel segment at distance 2, partly behind the origin
    r = closest_points_ray_segment(o, d, torch.tensor([[-3.0, 2, 0]], dtype=D), torch.tensor([[1.0, 2, 0]], dtype=D))
    assert torch.allclose(r.dist, torch.tensor([2.0], dtype=D))
    # parallel segment entirely behind: nearest is its end to the origin
    r = closest_points_ray_segment(o, d, torch.tensor([[-3.0, 2, 0]], dtype=D), torch.tensor([[-1.0, 2, 0]], dtype=D))
    assert torch.allclose(r.dist, torch.tensor([5.0 ** 0.5], dtype=D)) and r.s.item() == 0 and r.u.item() == 1
    # zero-length segment = point
    pt = torch.tensor([[2.0, 1.0, 0.0]], dtype=D)
    r = closest_points_ray_segment(o, d, pt, pt)
    assert torch.allclose(r.s, torch.tensor([2.0], dtype=D)) and torch.allclose(r.dist, torch.tensor([1.0], dtype=D))
    # crossing segment: distance 0 at the crossing, gradients finite
    a = torch.tensor([[1.5, -1, 0]], dtype=D, requires_grad=True)
    r = closest_points_ray_segment(o, d, a, torch.tensor([[1.5, 1, 0]], dtype=D))
    assert torch.allclose(r.s, torch.tensor([1.5], dtype=D)) and torch.allclose(r.u, torch.tensor([0.5], dtype=D))
    (r.dist.sum() + r.p_ray.sum()).backward()
    assert torch.isfinite(a.grad).all()


def test_broadcasting_rays_against_segments():
    gen = torch.Generator().manual_seed(1)
    o = torch.randn(7, 3, generator=gen, dtype=D)
    d = normalize(torch.randn(7, 3, generator=gen, dtype=D))
    a = torch.randn(5, 3, generator=gen, dtype=D)
    b = torch.randn(5, 3, generator=gen, dtype=D)
    r = closest_points_ray_segment(o[:, None], d[:, None], a[None], b[None])
    assert r.dist.shape == (7, 5) and r.p_seg.shape == (7, 5, 3)
    single = closest_points_ray_segment(o[3:4], d[3:4], a[2:3], b[2:3])
    assert torch.allclose(r.dist[3, 2], single.dist[0])


def test_closest_bone_vs_per_bone_and_sampling():
    gen = torch.Generator().manual_seed(2)
    B, R = 2, 60
    joints = torch.randn(B, 21, 3, generator=gen, dtype=D) * 0.05
    o = torch.randn(B, R, 3, generator=gen, dtype=D) * 0.1
    d = normalize(torch.randn(B, R, 3, generator=gen, dtype=D))
    res = closest_bone(o, d, joints)
    assert res.bone.shape == (B, R) and res.p_skel.shape == (B, R, 3) and res.bone.dtype == torch.long
    a, b = bone_endpoints(joints)
    assert a.shape == (B, len(BONES), 3)
    per_bone = torch.stack([
        closest_points_ray_segment(o, d, a[:, None, k], b[:, None, k]).dist for k in range(len(BONES))
    ], -1)
    assert torch.equal(res.bone, per_bone.argmin(-1))
    assert torch.allclose(res.dist, per_bone.min(-1).values)
    # P^D is on the chosen bone at fraction u, P^S on the ray at s
    bidx = torch.as_tensor(BONES)[res.bone]  # (B, R, 2)
    ja = torch.gather(joints, 1, bidx[..., 0:1].expand(B, R, 3))
    jb = torch.gather(joints, 1, bidx[..., 1:2].expand(B, R, 3))
    assert torch.allclose(res.p_skel, ja + res.u[..., None] * (jb - ja))
    assert torch.allclose(res.p_ray, o + res.s[..., None] * d)
    # shared joints (21, 3) for all rays
    r1 = closest_bone(o[0], d[0], joints[0])
    assert torch.equal(r1.bone, res.bone[0]) and torch.allclose(r1.dist, res.dist[0])
