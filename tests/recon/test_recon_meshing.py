"""Meshing of DDF surface points on analytic shapes: closed meshes, F@5mm > 0.9."""


import numpy as np
import pytest
import trimesh

from ddfho.errors import DdfhoError
from ddfho.metrics import evaluate_points, sample_surface
from ddfho.recon.meshing import mesh_from_points, points_from_ddf

SHAPES = {
    "sphere": lambda: trimesh.creation.icosphere(5, radius=0.04),
    "box": lambda: trimesh.creation.box((0.08, 0.05, 0.03)),
    "ring": lambda: trimesh.creation.torus(0.04, 0.012),  # non-convex, with a hole
    "cylinder": lambda: trimesh.creation.cylinder(0.03, 0.12, sections=128),
}


def reconstruct(gt, n=20000, noise=0.0, keep=None, **kw):
    pts = sample_surface(gt, n=n, seed=1)
    if keep is not None:
        pts = pts[keep(pts)]
    pts = pts + np.random.default_rng(0).normal(0.0, noise, pts.shape)
    m = mesh_from_points(pts, **kw)
    return m, trimesh.Trimesh(m.vertices, m.faces, process=False)


def score(mesh, gt_points):
    return evaluate_points(sample_surface(mesh, n=12000, seed=3), gt_points)


@pytest.mark.parametrize("name", list(SHAPES))
def test_analytic_shapes_closed_and_accurate(name):
    gt = SHAPES[name]()
    m, tm = reconstruct(gt)
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume > 0  # outward winding
    assert tm.volume == pytest.approx(gt.volume, rel=0.05)
    r = score(tm, sample_surface(gt, n=12000, seed=2))
    assert r["f@5mm"] > 0.9 and r["cd_x1e4"] < 0.05
    # normals point outwards: away from the centroid for these star-shaped-ish cases
    if name != "ring":
        c = m.vertices - m.vertices.mean(axis=0)
        assert np.mean(np.einsum("ij,ij->i", c, m.normals) > 0) > 0.95


def test_ring_keeps_its_hole():
    m, tm = reconstruct(SHAPES["ring"]())
    assert tm.is_watertight and tm.euler_number == 0  # genus 1
    assert len(tm.split(only_watertight=False)) == 1


def test_noisy_points_still_score():
    gt = SHAPES["sphere"]()
    _, tm = reconstruct(gt, noise=0.001)
    assert tm.is_watertight
    assert score(tm, sample_surface(gt, n=12000, seed=2))["f@5mm"] > 0.8


def test_partial_cloud_gives_closed_mesh():
    gt = SHAPES["sphere"]()
    visible = lambda p: p[:, 2] < 0  # noqa: E731 - only the lower hemisphere was hit
    vis_gt = sample_surface(gt, n=24000, seed=2)
    vis_gt = vis_gt[visible(vis_gt)]
    # default fill: a closed sheet wrapping the visible points
    _, tm = reconstruct(gt, keep=visible)
    assert tm.is_watertight and tm.volume > 0
    assert score(tm, vis_gt)["recall@5mm"] > 0.9
    # fill="slices" closes the open side with a flat cap: about a half ball
    _, tm2 = reconstruct(gt, keep=visible, fill="slices")
    assert tm2.is_watertight
    assert tm2.volume == pytest.approx(gt.volume / 2, rel=0.1)
    assert score(tm2, vis_gt)["recall@5mm"] > 0.9


def test_units_and_frame_are_kept():
    gt = SHAPES["box"]()
    shift = np.array([0.3, -0.2, 0.5])
    pts = sample_surface(gt, n=8000, seed=1)
    m_metric = mesh_from_points(pts + shift)
    m_norm = mesh_from_points((pts + shift) / 0.2)  # normalised frame
    assert np.allclose(m_metric.vertices.mean(0), shift, atol=1e-3)
    # same grid up to rounding at voxel boundaries
    assert evaluate_points(m_norm.vertices * 0.2, m_metric.vertices)["cd"] < 1e-10


def test_too_few_points_raise():
    with pytest.raises(DdfhoError, match=r"too few surface points \(3\); the model saw no object"):
        mesh_from_points(np.random.default_rng(0).normal(size=(3, 3)))
    with pytest.raises(DdfhoError, match=r"too few surface points \(0\)"):
        mesh_from_points(np.zeros((0, 3)))
    with pytest.raises(DdfhoError, match="fill"):
        mesh_from_points(sample_surface(SHAPES["box"](), n=500), fill="hull")


def test_points_from_ddf_numpy_and_torch():
    o = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    d = np.array([[0.0, 0, 1], [0, 0, 1], [1, 0, 0]])
    vis = np.array([0.9, 0.2, 0.6])
    dist = np.array([[2.0], [5.0], [0.5]])
    p = points_from_ddf(o, d, vis, dist)
    assert np.allclose(p, [[0, 0, 2], [0.5, 1, 0]])
    assert points_from_ddf(o, d, vis, dist, threshold=0.95).shape == (0, 3)
    import torch
    t = torch.tensor(dist[:, 0], requires_grad=True)
    pt = points_from_ddf(torch.tensor(o)[None], torch.tensor(d)[None], torch.tensor(vis)[None], t[None])
    assert torch.allclose(pt, torch.tensor(p))
    pt.sum().backward()
    assert t.grad is not None
    with pytest.raises(DdfhoError, match="same shape"):
        points_from_ddf(o, d[:2], vis, dist)
    with pytest.raises(DdfhoError, match="dist"):
        points_from_ddf(o, d, vis, dist[:2])
