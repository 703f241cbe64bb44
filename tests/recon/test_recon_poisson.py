"""Poisson meshing of the query views' oriented hits (ddfho.recon.poisson), the default
DDF-HO meshing: exact DDFs of analytic shapes, a part only some views see, stray hits,
and a surface no decimation keeps manifold.  The hand cut-back, the face budget and the
clear errors of no hits or mismatched answers are tested for every meshing in
tests/recon/test_recon_fusion.py."""

import numpy as np
import pytest
import trimesh

from ddfho.ddf.casting import RayCaster
from ddfho.errors import DdfhoError
from ddfho.metrics import sample_surface
from ddfho.recon.fusion import view_grids
from ddfho.recon.hygiene import is_closed_manifold
from ddfho.recon.poisson import mesh_by_poisson, oriented_hits, resolve_crossed
from tests.recon.test_recon_fusion import SHAPES, _bowl, _voxel, exact_ddf


@pytest.mark.parametrize("name", list(SHAPES))
def test_exact_ddf_meshes_within_a_voxel_and_closed(name):
    gt = SHAPES[name]()
    grids, vis, dist = exact_ddf(gt)
    m = mesh_by_poisson(grids, vis, dist, resolution=64, threshold=0.5)
    h = _voxel(grids, vis, dist, 64)
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and is_closed_manifold(m.faces)
    assert tm.volume == pytest.approx(gt.volume, rel=0.05)  # outward, and the bowl's cavity stays open
    _, d_mesh, _ = trimesh.proximity.closest_point(gt, sample_surface(tm, n=4000, seed=0))
    d_true = tm.nearest.on_surface(sample_surface(gt, n=4000, seed=1))[1]
    for d in (d_mesh, d_true):
        assert np.percentile(d, 95) < h and d.mean() < h / 3, (np.percentile(d, 95) / h, d.mean() / h)
    _, _, tri = trimesh.proximity.closest_point(gt, m.vertices)
    assert np.mean(np.einsum("ij,ij->i", m.normals, gt.face_normals[tri]) > 0.5) > 0.95


def test_each_hit_faces_its_viewer_and_the_views_sum_to_the_surface():
    gt = SHAPES["sphere"]()
    grids, vis, dist = exact_ddf(gt)
    points, area, rays = oriented_hits(grids, vis, dist, 0.5)
    assert np.all(np.einsum("ij,ij->i", area, grids.directions[rays]) < 0)  # towards the viewer
    outward = points / np.linalg.norm(points, axis=1, keepdims=True)
    n = area / np.linalg.norm(area, axis=1, keepdims=True)
    assert np.median(np.einsum("ij,ij->i", n, outward)) > 0.99
    # the views' elements add up to the sphere's area (each view covers what it sees)
    assert np.linalg.norm(area, axis=1).sum() == pytest.approx(gt.area, rel=0.03)


def test_the_inside_of_a_bowl_counts_only_the_views_that_see_it():
    gt = _bowl()
    grids, vis, dist = exact_ddf(gt)
    points, area, _ = oriented_hits(grids, vis, dist, 0.5)
    # the cavity's floor (normals up, below the rim): as much area as the views see of it
    # from above, not divided by the views below that the bowl hides it from
    assert np.linalg.norm(area, axis=1).sum() == pytest.approx(gt.area, rel=0.06)
    m = mesh_by_poisson(grids, vis, dist, resolution=64, threshold=0.5)
    assert not trimesh.Trimesh(m.vertices, m.faces, process=False).contains([[0.0, 0.0, -0.1]])[0]


def test_a_part_only_some_views_see_is_kept():
    # a sphere with a thin fin that five of the 16 views see and the others see through
    # (their rays answer as for the sphere alone): misses say nothing, so the fin stays
    sphere = SHAPES["sphere"]()
    fin = trimesh.creation.box((0.3, 0.3, 0.03))
    fin.apply_translation([0.5, 0.0, 0.0])
    gt = trimesh.util.concatenate([sphere, fin])
    grids, vis, dist = exact_ddf(gt)
    hit_s, dist_s = RayCaster(sphere)(grids.origins, grids.directions)
    view = np.repeat(np.arange(len(grids.dirs)), grids.mask.reshape(len(grids.dirs), -1).sum(1))
    blind = ~np.isin(view, [0, 3, 6, 9, 12])
    vis[blind], dist[blind] = hit_s[blind].astype(float), dist_s[blind]
    h = _voxel(grids, vis, dist, 64)
    m = mesh_by_poisson(grids, vis, dist, resolution=64, threshold=0.5)
    on_fin = sample_surface(fin, n=3000, seed=0)
    on_fin = on_fin[on_fin[:, 0] > 0.45]
    d = trimesh.Trimesh(m.vertices, m.faces).nearest.on_surface(on_fin)[1]
    assert np.percentile(d, 75) < 2 * h, np.percentile(d, 75) / h
    assert is_closed_manifold(m.faces)


def _thin_slab():
    """A phone-like slab, 0.6 x 0.4 x 0.03 and tilted: thinner than two ray spacings."""
    gt = trimesh.creation.box((0.6, 0.4, 0.03))
    gt.apply_transform(trimesh.transformations.euler_matrix(0.4, 0.7, 0.2))
    return gt


def _crossed_slab():
    """The thin slab with every hit on its far side: the points lie on the true surface,
    but each faces a viewer on the other side (a thin part whose DDF distances overshoot
    by its thickness)."""
    gt = _thin_slab()
    grids, vis, dist = exact_ddf(gt)
    hit = vis > 0.5
    start = grids.origins[hit] + (dist[hit, None] + 1e-4) * grids.directions[hit]
    through, chord = RayCaster(gt)(start, grids.directions[hit])  # on to the far side
    far = dist.copy()
    far[np.nonzero(hit)[0][through]] += 1e-4 + chord[through]
    return gt, grids, vis, far


def test_a_thin_part_with_crossed_sides_meshes_as_the_part_not_a_balloon():
    gt, grids, vis, dist = _crossed_slab()
    points, area, _ = oriented_hits(grids, vis, dist, 0.5)
    _, _, tri = trimesh.proximity.closest_point(gt, points)
    facing = np.einsum("ij,ij->i", area, gt.face_normals[tri]) > 0
    assert facing.mean() < 0.2  # as given: nearly every hit faces into the slab
    turned_area, turned = resolve_crossed(points, area, grids.spacing)
    assert np.mean(np.einsum("ij,ij->i", turned_area, gt.face_normals[tri]) > 0) > 0.9
    assert np.allclose(np.linalg.norm(turned_area, axis=1), np.linalg.norm(area, axis=1))
    m = mesh_by_poisson(grids, vis, dist, resolution=64, threshold=0.5)
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert is_closed_manifold(m.faces) and tm.volume > 0
    h = _voxel(grids, vis, dist, 64)
    _, d_mesh, _ = trimesh.proximity.closest_point(gt, sample_surface(tm, n=4000, seed=0))
    assert np.percentile(d_mesh, 90) < 3 * h, np.percentile(d_mesh, 90) / h  # no surface off the part (a balloon: 40 h)
    assert tm.area == pytest.approx(gt.area, rel=0.25)


def test_the_sides_of_a_thin_part_seen_right_are_left_as_they_face():
    # the exact DDFs of the thin slab, a box and a bowl: nothing crosses, nothing turns
    for shape in (_thin_slab(), SHAPES["box"](), _bowl()):
        grids, vis, dist = exact_ddf(shape)
        points, area, _ = oriented_hits(grids, vis, dist, 0.5)
        _, turned = resolve_crossed(points, area, grids.spacing)
        assert turned.mean() < 0.02, turned.mean()


def test_a_stray_hit_far_away_is_dropped():
    gt = SHAPES["sphere"]()
    grids, vis, dist = exact_ddf(gt)
    miss = np.nonzero(vis < 0.5)[0][:10]
    vis[miss], dist[miss] = 1.0, 0.1
    m = mesh_by_poisson(grids, vis, dist, resolution=64, threshold=0.5)
    assert np.linalg.norm(m.vertices, axis=1).max() < 0.45


def test_scattered_stray_hits_give_an_error_or_a_closed_mesh_never_a_crash():
    grids = view_grids(12, 44)
    rng = np.random.default_rng(1)
    vis = np.zeros(len(grids.origins))
    vis[rng.choice(len(vis), 400, replace=False)] = 0.99
    dist = rng.uniform(0.2, 1.8, len(vis))
    for radius in (0.05, None):  # with and without the outlier filter
        try:
            m = mesh_by_poisson(grids, vis, dist, threshold=0.5, outlier_radius=radius)
        except DdfhoError as exc:
            assert "object" in str(exc)
        else:
            assert is_closed_manifold(m.faces)


def test_a_porous_surface_that_no_decimation_keeps_manifold_still_meets_the_face_budget():
    from scipy import ndimage
    from skimage.measure import marching_cubes

    from ddfho.recon.hygiene import finish_mesh, level_set_mesh

    # a ball riddled with thin tunnels, as a noisy model's indicator can be
    noise = ndimage.gaussian_filter(np.random.default_rng(2).normal(size=(48, 48, 48)), 1.5)
    ax = np.linspace(-1, 1, 48)
    x, y, z = np.meshgrid(ax, ax, ax, indexing="ij")
    values = np.maximum(5 * (np.sqrt(x**2 + y**2 + z**2) - 0.8), -noise / noise.std()).astype(np.float32)
    values[[0, -1]] = values[:, [0, -1]] = values[:, :, [0, -1]] = 1.0
    v, f, _, _ = marching_cubes(values, 0.0, allow_degenerate=False)
    assert len(finish_mesh(v, f, 3000)[1]) > 3000  # decimation alone gives up
    verts, faces, normals = level_set_mesh(values, np.zeros(3), 1.0, 3000)
    assert len(faces) <= 3000 and is_closed_manifold(faces)
    assert trimesh.Trimesh(verts, faces, process=False).volume > 0
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
