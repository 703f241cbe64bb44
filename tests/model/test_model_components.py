"""Encoder, positional encoding, F2D (RFA), F3D^G and F3D^L."""

import networkx as nx
import numpy as np
import pytest
import torch
import torchvision

from ddfho.errors import DdfhoError
from ddfho.geometry.camera import invert_transform
from ddfho.geometry.frames import transform_points
from ddfho.hand.skeleton import BONES, NUM_JOINTS
from ddfho.model import (
    GLOBAL_HAND_DIM, ImageEncoder, PositionalEncoding, RayFeatureAggregation, global_hand_feature,
    local_hand_feature, positional_dim, project_rays, sample_features,
)
from model_helpers import make_batch, synthetic_hand


def test_positional_encoding_dims_and_input():
    pe = PositionalEncoding(4)
    x = torch.randn(5, 7, 3)
    y = pe(x)
    assert y.shape == (5, 7, positional_dim(3, 4)) == (5, 7, 27) and pe.out_dim == 27
    assert torch.equal(y[..., :3], x)
    assert torch.allclose(y[..., 3:6], torch.sin(torch.pi * x), atol=1e-6)
    assert torch.allclose(y[..., 6:9], torch.cos(torch.pi * x), atol=1e-6)
    assert PositionalEncoding(0)(x).shape == x.shape


@pytest.mark.parametrize("levels", [5, 3, 1])
def test_encoder_pyramid_shapes(levels):
    enc = ImageEncoder("resnet18", pyramid_levels=levels, feature_dim=16)
    feats = enc(torch.rand(2, 3, 64, 64))
    sizes = [32, 16, 8, 4, 2][:levels]
    assert [tuple(f.shape) for f in feats] == [(2, 16, s, s) for s in sizes]
    out = sample_features(feats, torch.rand(2, 10, 2) * 2 - 1)
    assert out.shape == (2, 10, 16) and torch.isfinite(out).all()


def test_sample_features_same_grid_every_level():
    # Level maps whose value is the column index: a pixel centre u of the full image lands at
    # column (u + 0.5) / stride - 0.5 of every level (align_corners=False).
    size = 64
    maps = []
    for stride in (2, 4, 8):
        w = size // stride
        maps.append(torch.arange(w, dtype=torch.float32).view(1, 1, 1, w).expand(1, 1, w, w).contiguous())
    u = torch.tensor([20.0, 31.5, 40.25])
    grid = torch.stack(((2 * u + 1) / size - 1, torch.zeros(3)), -1)[None]
    got = sample_features(maps, grid)[0, :, 0]
    want = sum((u + 0.5) / s - 0.5 for s in (2, 4, 8))
    assert torch.allclose(got, want, atol=1e-5)


def test_encoder_local_weights(tmp_path):
    net = torchvision.models.resnet18(weights=None)
    path = tmp_path / "r18.pth"
    torch.save(net.state_dict(), path)
    enc = ImageEncoder("resnet18", weights_path=path)
    assert torch.equal(enc.stem[0].weight, net.conv1.weight)
    torch.save(torchvision.models.resnet34(weights=None).state_dict(), tmp_path / "r34.pth")
    with pytest.raises(DdfhoError, match="do not match"):
        ImageEncoder("resnet18", weights_path=tmp_path / "r34.pth")
    with pytest.raises(DdfhoError, match="not found"):
        ImageEncoder("resnet18", weights_path=tmp_path / "nope.pth")
    (tmp_path / "junk.pth").write_text("junk")
    with pytest.raises(DdfhoError):
        ImageEncoder("resnet18", weights_path=tmp_path / "junk.pth")


def _degenerate_rays(batch, n=3):
    """Rays on lines through the camera centre (origin in front of the camera, direction away from it)."""
    c2n = torch.linalg.inv(batch["norm_to_cam"].double())  # (B, 4, 4) similarity
    cam_c = c2n[:, :3, 3]  # camera centre in the normalised frame (B, 3)
    b = cam_c.shape[0]
    pts_cam = torch.tensor([[0.0, 0.0, 0.5], [0.05, -0.03, 0.55], [-0.02, 0.04, 0.7]], dtype=torch.float64)[:n]
    o = transform_points(c2n, pts_cam.expand(b, n, 3))
    d = o - cam_c[:, None]
    return o.float(), (d / d.norm(dim=-1, keepdim=True)).float()


def test_rfa_shapes_and_degenerate_ray_is_patch_only(batch):
    enc = ImageEncoder("resnet18", feature_dim=32)
    pyr = enc(batch["image"])
    deg_o, deg_d = _degenerate_rays(batch)
    o = torch.cat((deg_o, batch["rays_o"]), 1)
    d = torch.cat((deg_d, batch["rays_d"]), 1)
    proj = project_rays(o, d, batch["K"], batch["norm_to_cam"], 64, 64)
    assert proj.degenerate[:, :3].all() and not proj.degenerate[:, 3:].any()
    # the first one is the optical axis itself: it projects to the principal point
    assert torch.allclose(proj.image.start_px[:, 0], torch.full((2, 2), 31.5), atol=1e-3)
    rfa = RayFeatureAggregation(32, rfa=True, num_points=8, num_heads=2)
    patch = RayFeatureAggregation(32, rfa=False)
    f = rfa(pyr, o, d, batch["K"], batch["norm_to_cam"], 64, 64)
    f_p = patch(pyr, o, d, batch["K"], batch["norm_to_cam"], 64, 64)
    assert f.shape == f_p.shape == (2, 3 + 16, 32)
    assert torch.isfinite(f).all()
    assert torch.allclose(f[:, :3], f_p[:, :3], atol=1e-6)
    assert not torch.allclose(f[:, 3:], f_p[:, 3:], atol=1e-4)


def test_global_hand_feature_matches_per_joint_loop(batch):
    g = global_hand_feature(batch["rays_o"], batch["rays_d"], batch["joint_frames_n"])
    assert g.shape == (2, 16, GLOBAL_HAND_DIM)
    T = batch["joint_frames_n"][1, 5]
    Rm, t = T[:3, :3], T[:3, 3]
    o = batch["rays_o"][1, 7]
    assert torch.allclose(g[1, 7, 30:33], Rm.T @ (o - t), atol=1e-5)
    assert torch.allclose(g[1, 7, 33:36], Rm.T @ batch["rays_d"][1, 7], atol=1e-5)


def _brute_closest(o, d, joints, s_max=5.0, ns=2501, nu=201):
    """Dense sampling of the ray and of every bone: (dist, P^S, bone, u)."""
    s = np.linspace(0.0, s_max, ns)
    ray = o[None] + s[:, None] * d[None]
    u = np.linspace(0.0, 1.0, nu)
    best = (np.inf, None, None, None)
    for bi, (a, b) in enumerate(BONES):
        seg = joints[a][None] + u[:, None] * (joints[b] - joints[a])[None]
        dd = np.linalg.norm(ray[:, None] - seg[None], axis=-1)
        i, j = np.unravel_index(np.argmin(dd), dd.shape)
        if dd[i, j] < best[0]:
            best = (dd[i, j], ray[i], bi, u[j])
    return best


def _brute_geodesic(joints, bone, u):
    """Geodesic distances from the point at fraction u of bone to the 16 MANO joints (networkx)."""
    g = nx.Graph()
    for bi, (a, b) in enumerate(BONES):
        length = float(np.linalg.norm(joints[b] - joints[a]))
        if bi == bone:
            g.add_edge(a, "x", weight=u * length)
            g.add_edge("x", b, weight=(1 - u) * length)
        else:
            g.add_edge(a, b, weight=length)
    dist = nx.single_source_dijkstra_path_length(g, "x")
    return np.array([dist[j] for j in range(NUM_JOINTS)])


def test_local_hand_feature_against_brute_force():
    gen = torch.Generator().manual_seed(3)
    joints, frames = synthetic_hand(1, gen, torch.float64)
    # rays aimed near random bone points, so the closest point is well inside the ray
    r = 6
    tgt = joints[0, 1:, :][torch.randint(0, 20, (r,), generator=gen)] + 0.1 * torch.randn(r, 3, generator=gen, dtype=torch.float64)
    d = torch.randn(r, 3, generator=gen, dtype=torch.float64)
    d = d / d.norm(dim=-1, keepdim=True)
    o = tgt - 1.5 * d
    k = 8
    res = local_hand_feature(o[None], d[None], joints, frames, k=k, with_distance=True)
    assert res.feature.shape == (1, r, 3 * k + 1)
    J, F = joints[0].numpy(), frames[0].numpy()
    for i in range(r):
        dist, ps, bone, u = _brute_closest(o[i].numpy(), d[i].numpy(), J)
        assert abs(res.closest.dist[0, i].item() - dist) < 2e-3
        assert np.linalg.norm(res.closest.p_ray[0, i].numpy() - ps) < 2e-2
        assert res.feature[0, i, -1].item() == pytest.approx(res.closest.dist[0, i].item())
        geo = _brute_geodesic(J, bone, u)
        order = np.argsort(geo, kind="stable")[:k]
        assert res.joints[0, i].tolist() == order.tolist()
        assert np.allclose(res.joint_dist[0, i].numpy(), geo[order], atol=2e-2)
        # nearest first
        assert (np.diff(res.joint_dist[0, i].numpy()) >= 0).all()
        # P^S (exact one) in each selected joint's frame, brute-force by inverting the 4x4
        p = np.append(res.closest.p_ray[0, i].numpy(), 1.0)
        want = np.concatenate([(np.linalg.inv(F[j]) @ p)[:3] for j in order])
        assert np.allclose(res.feature[0, i, :-1].numpy(), want, atol=1e-8)


def test_local_hand_feature_batched_equals_per_sample(batch):
    full = local_hand_feature(batch["rays_o"], batch["rays_d"], batch["joints_n"], batch["joint_frames_n"], k=5)
    one = local_hand_feature(batch["rays_o"][1:], batch["rays_d"][1:], batch["joints_n"][1:], batch["joint_frames_n"][1:], k=5)
    assert full.feature.shape == (2, 16, 16)
    assert torch.allclose(full.feature[1:], one.feature, atol=1e-6)
    assert torch.equal(full.joints[1:], one.joints)


def test_invert_frames_consistency():
    b = make_batch(b=1)
    inv = invert_transform(b["joint_frames_n"])
    eye = inv @ b["joint_frames_n"]
    assert torch.allclose(eye, torch.eye(4).expand_as(eye), atol=1e-5)
