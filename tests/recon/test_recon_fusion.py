"""Depth-fusion meshing (ddfho.recon.fusion) on exact DDFs of analytic shapes, the
shared mesh hygiene (ddfho.recon.hygiene), and degenerate inputs; the tests of what every
DDF meshing promises (the hand cut-back, the face budget, clear errors) run on both the
fusion and the Poisson meshing (ddfho.recon.poisson)."""

import numpy as np
import pytest
import trimesh
from skimage.measure import marching_cubes

from ddfho.ddf.casting import RayCaster
from ddfho.errors import DdfhoError
from ddfho.metrics import sample_surface
from ddfho.recon.fusion import MIN_HITS, mesh_from_views, view_grids
from ddfho.recon.hygiene import is_closed_manifold, penetration_volume
from ddfho.recon.poisson import mesh_by_poisson

#: Every DDF meshing: (grids, vis, dist, **options) -> SurfaceMesh.
MESHINGS = {"fusion": mesh_from_views, "poisson": mesh_by_poisson}


def _bowl(radius=0.35, wall=0.06, rim=0.05):
    """A bowl-like open shape (normalised units): a spherical shell cut open at the top,
    a closed solid of wall thickness ``wall`` around a cavity open to one side."""
    h = 0.01
    ax = np.arange(-0.5, 0.5 + h, h)
    p = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1)
    shell = np.abs(np.linalg.norm(p, axis=-1) - radius) - wall / 2
    sdf = np.maximum(shell, p[..., 2] - rim)
    v, f, _, _ = marching_cubes(np.pad(sdf, 1, constant_values=1.0), 0.0, spacing=(h, h, h), allow_degenerate=False)
    mesh = trimesh.Trimesh(v - 0.5 - h, f)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


SHAPES = {
    "sphere": lambda: trimesh.creation.icosphere(5, radius=0.4),
    "box": lambda: trimesh.creation.box((0.6, 0.4, 0.25)),
    "bowl": _bowl,
}


def exact_ddf(mesh, views=16, size=46):
    """Query views around the object's bounding ball (as the reconstructor's coarse pass
    finds it) with the true object's answers."""
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    grids = view_grids(views, size, centre=centre, half=np.linalg.norm(mesh.vertices - centre, axis=1).max() + 0.05)
    hit, dist = RayCaster(mesh)(grids.origins, grids.directions)
    return grids, hit.astype(float), dist


def _voxel(grids, vis, dist, resolution):
    hit = vis > 0.5
    pts = grids.origins[hit] + dist[hit, None] * grids.directions[hit]
    return float((pts.max(0) - pts.min(0)).max()) / resolution


@pytest.mark.parametrize("name", list(SHAPES))
def test_exact_ddf_meshes_within_a_voxel_and_closed(name):
    gt = SHAPES[name]()
    assert gt.is_watertight
    grids, vis, dist = exact_ddf(gt)
    m = mesh_from_views(grids, vis, dist, resolution=64, threshold=0.5)
    h = _voxel(grids, vis, dist, 64)
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and is_closed_manifold(m.faces)
    assert tm.volume > 0  # outward
    # both ways within a voxel: mesh -> truth and truth -> mesh
    _, d_mesh, _ = trimesh.proximity.closest_point(gt, sample_surface(tm, n=4000, seed=0))
    d_true = tm.nearest.on_surface(sample_surface(gt, n=4000, seed=1))[1]
    for d in (d_mesh, d_true):
        assert np.percentile(d, 95) < h and d.mean() < h / 3, (np.percentile(d, 95), d.mean(), h)
    # normals point outwards: along the true surface's normal at the nearest point
    _, _, tri = trimesh.proximity.closest_point(gt, m.vertices)
    assert np.mean(np.einsum("ij,ij->i", m.normals, gt.face_normals[tri]) > 0.5) > 0.95


def test_the_bowl_keeps_its_cavity():
    gt = _bowl()
    grids, vis, dist = exact_ddf(gt)
    m = mesh_from_views(grids, vis, dist, resolution=64, threshold=0.5)
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert tm.volume == pytest.approx(gt.volume, rel=0.15)  # a filled cavity would double it
    assert not tm.contains([[0.0, 0.0, -0.1]])[0]  # the cavity's centre stays empty


def test_views_around_the_object_only_ask_rays_there():
    g = view_grids(8, 20, centre=(0.2, 0.0, 0.1), half=0.3)
    # every ray passes within the bounding ball of radius half around the centre
    rel = g.centre - g.origins
    along = np.einsum("ij,ij->i", rel, g.directions)
    closest = np.linalg.norm(rel - along[:, None] * g.directions, axis=1)
    assert closest.max() <= 0.3 + 1e-9
    assert np.allclose(np.linalg.norm(g.origins, axis=1), 1.0)  # starting on the domain ball
    assert len(g.origins) == g.mask.sum() and len(g.height0) == len(g.origins)


def test_a_stray_hit_is_outvoted():
    gt = SHAPES["sphere"]()
    grids, vis, dist = exact_ddf(gt)
    # ten rays of one view, far from the sphere, claim a hit in empty space
    miss = np.nonzero(vis < 0.5)[0][:10]
    vis[miss], dist[miss] = 1.0, 0.1
    m = mesh_from_views(grids, vis, dist, resolution=64, threshold=0.5)
    assert np.linalg.norm(m.vertices, axis=1).max() < 0.45  # nothing but the sphere


def test_a_part_only_some_views_see_is_kept_from_the_points():
    # a sphere with a thin fin; five of the 16 views see the fin, the others see
    # through it (their rays answer as for the sphere alone): the vote carves it away
    sphere = SHAPES["sphere"]()
    fin = trimesh.creation.box((0.3, 0.3, 0.03))
    fin.apply_translation([0.5, 0.0, 0.0])
    gt = trimesh.util.concatenate([sphere, fin])
    grids, vis, dist = exact_ddf(gt)
    hit_s, dist_s = RayCaster(sphere)(grids.origins, grids.directions)
    view = np.repeat(np.arange(len(grids.dirs)), grids.mask.reshape(len(grids.dirs), -1).sum(1))
    blind = ~np.isin(view, [0, 3, 6, 9, 12])
    vis[blind], dist[blind] = hit_s[blind].astype(float), dist_s[blind]
    hit = vis > 0.5
    points = grids.origins[hit] + dist[hit, None] * grids.directions[hit]
    h = _voxel(grids, vis, dist, 64)
    without = mesh_from_views(grids, vis, dist, resolution=64, threshold=0.5)
    kept = mesh_from_views(grids, vis, dist, resolution=64, threshold=0.5, points=points)
    on_fin = sample_surface(fin, n=3000, seed=0)
    on_fin = on_fin[on_fin[:, 0] > 0.45]  # the part that sticks out of the sphere
    d_without = trimesh.Trimesh(without.vertices, without.faces).nearest.on_surface(on_fin)[1]
    d_kept = trimesh.Trimesh(kept.vertices, kept.faces).nearest.on_surface(on_fin)[1]
    assert np.percentile(d_without, 75) > 3 * h, np.percentile(d_without, 75) / h  # carved away
    assert np.percentile(d_kept, 75) < 1.5 * h, np.percentile(d_kept, 75) / h  # kept from the points
    assert is_closed_manifold(kept.faces)
    # where the views agree the points change nothing
    below = sample_surface(sphere, n=3000, seed=1)
    below = below[below[:, 0] < 0.0]
    d_below = trimesh.Trimesh(kept.vertices, kept.faces).nearest.on_surface(below)[1]
    assert np.percentile(d_below, 95) < h


@pytest.mark.parametrize("meshing", list(MESHINGS))
def test_the_object_is_cut_back_where_it_enters_the_hand(meshing):
    mesh_fn = MESHINGS[meshing]
    gt = SHAPES["box"]()
    hand = trimesh.creation.icosphere(4, radius=0.15)
    hand.apply_translation([0.3, 0.0, 0.0])  # a "finger" sunk 15 cm into the box's side
    grids, vis, dist = exact_ddf(gt)
    before = mesh_fn(grids, vis, dist, resolution=64, threshold=0.5)
    after = mesh_fn(grids, vis, dist, resolution=64, threshold=0.5, hand=(hand.vertices, hand.faces))
    h = _voxel(grids, vis, dist, 64)
    vol_before = penetration_volume(before.vertices, before.faces, hand.vertices, hand.faces, step=h / 2)
    vol_after = penetration_volume(after.vertices, after.faces, hand.vertices, hand.faces, step=h / 2)
    assert vol_before > 0.5 * 0.5 * hand.volume  # about half the ball was inside the box
    assert vol_after < 0.05 * vol_before
    assert trimesh.Trimesh(after.vertices, after.faces, process=False).is_watertight
    assert is_closed_manifold(after.faces)
    # no vertex deeper than a voxel inside the hand
    d = np.linalg.norm(after.vertices - [0.3, 0.0, 0.0], axis=1)
    assert d.min() > 0.15 - h


@pytest.mark.parametrize("meshing", list(MESHINGS))
def test_the_face_budget_is_kept_and_the_mesh_stays_closed(meshing):
    gt = SHAPES["sphere"]()
    grids, vis, dist = exact_ddf(gt)
    m = MESHINGS[meshing](grids, vis, dist, resolution=96, threshold=0.5, max_faces=3000)
    assert len(m.faces) <= 3000 and is_closed_manifold(m.faces)
    assert np.abs(np.linalg.norm(m.vertices, axis=1) - 0.4).max() < 0.02


@pytest.mark.parametrize("meshing", list(MESHINGS))
@pytest.mark.parametrize("n_hits", [0, 5, MIN_HITS - 1])
def test_no_or_a_handful_of_hits_is_a_clear_error(n_hits, meshing):
    grids = view_grids(12, 44)
    vis = np.zeros(len(grids.origins))
    dist = np.full(len(grids.origins), 0.5)
    vis[np.random.default_rng(0).choice(len(vis), n_hits, replace=False)] = 0.99
    with pytest.raises(DdfhoError, match=rf"found no object surface: {n_hits} of \d+ rays hit"):
        MESHINGS[meshing](grids, vis, dist, threshold=0.5)


def test_scattered_stray_hits_give_an_error_or_a_closed_mesh_never_a_crash():
    grids = view_grids(12, 44)
    rng = np.random.default_rng(1)
    vis = np.zeros(len(grids.origins))
    vis[rng.choice(len(vis), 40, replace=False)] = 0.99
    dist = rng.uniform(0.2, 1.8, len(vis))
    try:
        m = mesh_from_views(grids, vis, dist, threshold=0.5)
    except DdfhoError as exc:
        assert "object" in str(exc)
    else:
        assert is_closed_manifold(m.faces)


@pytest.mark.parametrize("meshing", list(MESHINGS))
def test_mismatched_answers_are_refused(meshing):
    grids = view_grids(4, 10)
    with pytest.raises(DdfhoError, match="one visibility and one distance per query ray"):
        MESHINGS[meshing](grids, np.ones(3), np.ones(3))


def test_the_sdf_baseline_keeps_marching_cubes_with_the_same_hygiene():
    import torch

    from ddfho.config import load_config
    from ddfho.recon.reconstruct import Reconstructor
    from tests.fixed_models import ROOT

    class TwoSpheres(torch.nn.Module):
        """The exact SDF of a sphere (r 0.4) and a far small blob (r 0.05, a stray part)."""

        def encode_image(self, batch):
            return None

        def query(self, pyramid, batch, points):
            a = points.norm(dim=-1) - 0.4
            b = (points - torch.tensor([0.0, 0.0, 0.8])).norm(dim=-1) - 0.05
            return {"sdf": torch.minimum(a, b)}

    cfg = load_config(ROOT / "configs" / "test.yaml", ["model.kind=sdf"])
    rec = Reconstructor(TwoSpheres(), cfg, quality="draft", chunk=50000)
    points, mesh = rec._sdf_mesh({}, None, None)
    assert is_closed_manifold(mesh.faces) and len(mesh.faces) <= 8000
    r = np.linalg.norm(mesh.vertices, axis=1)
    assert r.max() < 0.45 and np.abs(r - 0.4).max() < 2.0 / 63  # the blob is gone, the sphere within a voxel
    assert np.linalg.norm(points - [0, 0, 0.8], axis=1).min() < 0.06  # the raw level set still had it
