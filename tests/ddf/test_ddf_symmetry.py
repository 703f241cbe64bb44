"""Mirror planes across frames, mirrored rays and the symmetric-mesh ground-truth agreement."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from ddfho.ddf import (
    RayCaster,
    generate_ground_truth,
    mirror_chamfer,
    mirror_points,
    mirror_rays,
    mirrored_pairs,
    plane_in_frame,
    query_rays,
)
from ddfho.ddf.symmetry import check_similarity
from ddfho.errors import DdfhoError


def _similarity(rng, scale):
    T = np.eye(4)
    T[:3, :3] = scale * Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    T[:3, 3] = rng.uniform(-0.2, 0.2, 3)
    return T


def _place(mesh_obj, T):
    m = mesh_obj.copy()
    m.apply_transform(T)
    return m


def test_mirror_twice_is_identity_and_dirs_stay_unit():
    rng = np.random.default_rng(0)
    o = rng.normal(size=(1000, 3))
    d = rng.normal(size=(1000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n, off = rng.normal(size=3), 0.3
    o2, d2 = mirror_rays(o, d, n, off)
    np.testing.assert_allclose(np.linalg.norm(d2, axis=1), 1.0, atol=1e-12)
    o3, d3 = mirror_rays(o2, d2, n, off)
    np.testing.assert_allclose(o3, o, atol=1e-12)
    np.testing.assert_allclose(d3, d, atol=1e-12)
    # the mid-point of a point and its mirror lies on the plane; the segment is along n
    nu = n / np.linalg.norm(n)
    np.testing.assert_allclose((0.5 * (o + o2)) @ n, off, atol=1e-12)  # plane n.x = d, any length of n
    assert np.abs(np.cross(o2 - o, nu)).max() < 1e-12
    # the paper's B2 for the z = 0 plane: (x, y, -z), (a, b, -g)
    o4, d4 = mirror_rays(o, d, [0, 0, 1], 0.0)
    np.testing.assert_allclose(o4, o * [1, 1, -1], atol=1e-15)
    np.testing.assert_allclose(d4, d * [1, 1, -1], atol=1e-15)
    # float32 in, float32 out
    o5, d5 = mirror_rays(o.astype(np.float32), d.astype(np.float32), n, off)
    assert o5.dtype == np.float32 and d5.dtype == np.float32


def test_plane_transform_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(10):
        T = _similarity(rng, rng.uniform(0.2, 5.0))
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        d = rng.uniform(-1, 1)
        n2, d2 = plane_in_frame(n, d, T)
        assert np.linalg.norm(n2) == pytest.approx(1.0)
        # points on the plane map onto the new plane
        a = np.cross(n, rng.normal(size=3))
        b = np.cross(n, a)
        pts = n * d + rng.normal(size=(20, 1)) * a + rng.normal(size=(20, 1)) * b
        pts_t = pts @ T[:3, :3].T + T[:3, 3]
        np.testing.assert_allclose(pts_t @ n2, d2, atol=1e-10)
        n3, d3 = plane_in_frame(n2, d2, np.linalg.inv(T))
        np.testing.assert_allclose(n3, n, atol=1e-10)
        assert d3 == pytest.approx(d, abs=1e-10)
        # mirroring commutes with the similarity
        p = rng.normal(size=(5, 3))
        lhs = mirror_points(p, n, d) @ T[:3, :3].T + T[:3, 3]
        rhs = mirror_points(p @ T[:3, :3].T + T[:3, 3], n2, d2)
        np.testing.assert_allclose(lhs, rhs, atol=1e-10)


def test_plane_transform_rejects_shear_and_bad_planes():
    T = np.eye(4)
    T[0, 1] = 0.3
    with pytest.raises(DdfhoError, match="uniform scale"):
        plane_in_frame([0, 0, 1], 0, T)
    with pytest.raises(DdfhoError, match="uniform scale"):
        check_similarity(np.diag([1.0, 2.0, 1.0, 1.0]))
    with pytest.raises(DdfhoError, match="zero length"):
        plane_in_frame([0, 0, 0], 0, np.eye(4))
    with pytest.raises(DdfhoError, match="4x4"):
        plane_in_frame([0, 0, 1], 0, np.eye(3))


@pytest.fixture(scope="module")
def placed_meshes():
    """A z-symmetric bottle-like cylinder and an asymmetric cone, object frame -> normalised frame."""
    rng = np.random.default_rng(2)
    T = _similarity(rng, 1.0)
    T[:3, 3] = [0.1, 0.05, -0.1]
    cyl = trimesh.creation.cylinder(radius=0.15, height=0.5, sections=48)  # symmetric about z = 0
    cone = trimesh.creation.cone(radius=0.2, height=0.5, sections=48)  # z in [0, 0.5]: not symmetric about z = 0.25
    cone.apply_translation([0, 0, -0.25])
    return T, _place(cyl, T), _place(cone, T)


def test_symmetric_mesh_mirrored_gt_agrees(placed_meshes):
    T, cyl, _ = placed_meshes
    plane = plane_in_frame([0, 0, 1], 0.0, T)
    caster = RayCaster(cyl)
    rays = generate_ground_truth(cyl, np.random.default_rng(3), n=8000, caster=caster)
    b1, b2 = mirrored_pairs(rays, plane, np.random.default_rng(4), 4000, caster)
    assert len(b1) == len(b2) == 4000 and b2.has_gt
    o2, d2 = mirror_rays(b1.origins, b1.dirs, *plane)
    np.testing.assert_allclose(b2.origins, o2, atol=1e-6)
    assert (np.linalg.norm(b2.origins.astype(np.float64), axis=1) <= 1 + 1e-5).all()
    agree = b1.hit == b2.hit
    assert agree.mean() > 0.995 and b1.hit.mean() > 0.5
    both = b1.hit & b2.hit
    diff = np.abs(b1.dist[both].astype(np.float64) - b2.dist[both])
    assert np.median(diff) < 1e-6
    assert np.quantile(diff, 0.99) < 1e-4
    # mirror chamfer: tiny for the symmetric object
    assert mirror_chamfer(cyl, plane, np.random.default_rng(5), 4000) < 1e-3


def test_asymmetric_mesh_mirrored_gt_differs(placed_meshes):
    T, _, cone = placed_meshes
    plane = plane_in_frame([0, 0, 1], 0.0, T)
    caster = RayCaster(cone)
    rays = generate_ground_truth(cone, np.random.default_rng(6), n=8000, caster=caster)
    b1, b2 = mirrored_pairs(rays, plane, np.random.default_rng(7), 4000, caster)
    both = b1.hit & b2.hit
    diff = np.abs(b1.dist[both].astype(np.float64) - b2.dist[both])
    differs = (b1.hit != b2.hit) | (np.abs(b1.dist.astype(np.float64) - b2.dist) > 1e-3)
    assert differs.mean() > 0.3 and np.median(diff) > 1e-3
    assert mirror_chamfer(cone, plane, np.random.default_rng(5), 4000) > 10 * mirror_chamfer(
        placed_meshes[1], plane, np.random.default_rng(5), 4000)


def test_mirrored_pairs_casts_b1_without_gt_and_checks_counts(placed_meshes):
    T, cyl, _ = placed_meshes
    plane = plane_in_frame([0, 0, 1], 0.0, T)
    q = query_rays(np.random.default_rng(8), 500)
    b1, b2 = mirrored_pairs(q, plane, np.random.default_rng(9), 100, cyl)
    assert b1.has_gt and b2.has_gt and len(b1) == 100
    with pytest.raises(DdfhoError, match="mirrored pairs"):
        mirrored_pairs(q, plane, np.random.default_rng(9), 501, cyl)
    # an off-centre plane: keep_in_domain picks only rays whose mirror stays in the ball
    off_plane = (np.array([1.0, 0, 0]), 0.5)
    b1, b2 = mirrored_pairs(q, off_plane, np.random.default_rng(9), 30, cyl)
    assert (np.linalg.norm(b2.origins.astype(np.float64), axis=1) <= 1 + 1e-5).all()
