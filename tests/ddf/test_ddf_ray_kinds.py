"""The near-miss and test-like ray kinds, on analytic shapes, and the per-kind draws of a training step."""

import numpy as np
import pytest
import trimesh

from ddfho.ddf import KIND_NAMES, RayCaster, cast_rayset, grid_query_rays, sample_training_rays
from ddfho.ddf.rayset import KIND_NEAR_MISS, KIND_OFFSET_AIMED, KIND_TEST_LIKE
from ddfho.ddf.sampling import (
    NEAR_MISS_MIX,
    grid_like_rays,
    near_miss_rays,
    split_counts,
    training_ray_indices,
)
from ddfho.errors import DdfhoError

R_OBJ = 0.3  # a 6 cm-radius ball, normalised units
CENTRE = np.array([0.1, -0.05, 0.2])


@pytest.fixture(scope="module")
def ball_mesh():
    m = trimesh.creation.icosphere(subdivisions=4, radius=R_OBJ)
    m.apply_translation(CENTRE)
    return m


def _line_distance(o, d, c):
    """Distance from point c to each line o + t d (unit d)."""
    oc = c - o
    return np.linalg.norm(oc - np.einsum("ij,ij->i", oc, d)[:, None] * d, axis=1)


def test_near_miss_rays_miss_a_sphere_by_the_offset_asked():
    rng = np.random.default_rng(0)
    n = 5000
    normals = rng.standard_normal((n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = CENTRE + R_OBJ * normals  # on the analytic sphere, radial normals
    offsets = rng.uniform(0.001, 0.15, n)
    o, d = near_miss_rays(rng, points, normals, offsets, radius=1.0)
    np.testing.assert_allclose(np.linalg.norm(o, axis=1), 1.0, atol=1e-9)  # start on the domain sphere
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    # the line's closest approach to the sphere is the offset asked
    np.testing.assert_allclose(_line_distance(o, d, CENTRE) - R_OBJ, offsets, atol=1e-9)
    # ... and it passes beside the sphere in the ray's direction (the point q lies ahead of the origin)
    q = points + offsets[:, None] * normals
    assert (np.einsum("ij,ij->i", q - o, d) > 0).all()
    # cast against a tessellated sphere inside the analytic one: never a hit
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=R_OBJ)
    mesh.apply_translation(CENTRE)
    hit, _ = RayCaster(mesh).cast(o, d)
    assert not hit.any()
    # zero offset is a tangent line: distance 0 (and offsets are clipped to keep q in the ball)
    o0, d0 = near_miss_rays(rng, points[:10], normals[:10], np.zeros(10))
    np.testing.assert_allclose(_line_distance(o0, d0, CENTRE), R_OBJ, atol=1e-9)
    with pytest.raises(DdfhoError, match=">= 0"):
        near_miss_rays(rng, points[:3], normals[:3], -np.ones(3))


def test_near_miss_kind_in_the_mix_never_hits_a_convex_object(ball_mesh):
    rays = cast_rayset(sample_training_rays(ball_mesh, np.random.default_rng(1), n=4000, mix={"near_miss": 1.0}),
                       RayCaster(ball_mesh))
    assert (rays.kind == KIND_NEAR_MISS).all()
    assert not rays.hit.any()
    o, d = rays.origins.astype(np.float64), rays.dirs.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(o, axis=1), 1.0, atol=1e-5)
    miss = _line_distance(o, d, CENTRE) - R_OBJ  # offsets up to 3 cm, measured from the polytope's faces
    assert miss.min() > -1e-3 and 0.14 < miss.max() < 0.152
    assert 0.06 < np.median(miss) < 0.09  # U(0, 0.15)


def test_test_like_rays_hit_rate_matches_the_grid_geometry(ball_mesh):
    # a ball of radius r anywhere inside the domain covers (r / R)^2 of every view's disc
    expected = (R_OBJ / 1.0) ** 2
    o, d = grid_like_rays(np.random.default_rng(2), 40000, radius=1.0)
    np.testing.assert_allclose(np.linalg.norm(o, axis=1), 1.0, atol=1e-9)
    assert (np.einsum("ij,ij->i", o, d) <= 1e-9).all()  # pointing inward
    caster = RayCaster(ball_mesh)
    hit, _ = caster.cast(o, d)
    tol = 4 * np.sqrt(expected * (1 - expected) / len(o)) + 0.004  # sampling noise + the polytope's smaller area
    assert abs(hit.mean() - expected) < tol
    # the deterministic test grids of reconstruction agree
    g = grid_query_rays(views=12, resolution=48)
    g_hit, _ = caster.cast(g.origins, g.dirs)
    assert abs(g_hit.mean() - expected) < 0.01
    # an off-centre object has the same rate (the projection is a disc of radius r wherever it is)
    off = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    off.apply_translation([0.0, 0.7, 0.0])
    assert abs(RayCaster(off).cast(o, d)[0].mean() - 0.04) < 0.006


def test_offset_aimed_rays_pass_the_offset_point(ball_mesh):
    rays = cast_rayset(sample_training_rays(ball_mesh, np.random.default_rng(3), n=4000,
                                            mix={"offset_aimed": 1.0}, miss_offset=(0.05, 0.05)),
                       RayCaster(ball_mesh))
    o, d = rays.origins.astype(np.float64), rays.dirs.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(o, axis=1), 1.0, atol=1e-5)
    # every ray passes within the offset of the sphere (it is aimed 0.05 outside a surface point)
    assert (_line_distance(o, d, CENTRE) < R_OBJ + 0.05 + 1e-4).all()
    assert 0.2 < rays.hit.mean() < 0.9  # hits from the front and back, misses near the silhouette


def test_shares_respected_and_mix_near_half_hits(ball_mesh):
    n = 20000
    rays = cast_rayset(sample_training_rays(ball_mesh, np.random.default_rng(4), n=n, mix=NEAR_MISS_MIX),
                       RayCaster(ball_mesh))
    want = split_counts(n, [NEAR_MISS_MIX.get(name, 0.0) for name in KIND_NAMES])
    assert np.bincount(rays.kind, minlength=len(KIND_NAMES)).tolist() == want.tolist()
    assert 0.4 < rays.hit.mean() < 0.6
    assert rays.hit[rays.kind == KIND_TEST_LIKE].mean() < 0.15
    assert 0.2 < rays.hit[rays.kind == KIND_OFFSET_AIMED].mean() < 0.9


def test_original_mix_as_a_mapping_gives_the_same_rays(ball_mesh):
    tup = sample_training_rays(ball_mesh, np.random.default_rng(5), n=3001, mix=(0.4, 0.3, 0.2, 0.1))
    dic = sample_training_rays(ball_mesh, np.random.default_rng(5), n=3001,
                               mix={"uniform": 0.4, "aimed": 0.3, "tangent": 0.2, "sphere_aimed": 0.1,
                                    "near_miss": 0.0})
    for name in ("origins", "dirs", "kind"):
        assert np.array_equal(getattr(tup, name), getattr(dic, name)), name
    with pytest.raises(DdfhoError, match="unknown ray kinds"):
        sample_training_rays(ball_mesh, np.random.default_rng(5), n=10, mix={"near_misses": 1.0})
    with pytest.raises(DdfhoError, match="unknown ray kinds"):
        sample_training_rays(ball_mesh, np.random.default_rng(5), n=10, mix={"sphere_inward": 1.0})


def test_training_ray_indices():
    kind = np.array([0, 1, 2, 3] * 25 + [KIND_NEAR_MISS] * 30 + [KIND_TEST_LIKE] * 20, dtype=np.uint8)
    # no mix: the original kinds only, as earlier versions drew them
    rng_a, rng_b = np.random.default_rng(0), np.random.default_rng(0)
    idx = training_ray_indices(kind, 64, None, rng_a)
    assert np.array_equal(idx, rng_b.choice(100, size=64, replace=False))  # the stored prefix of kinds 0-3
    assert np.array_equal(training_ray_indices(kind[:100], 64, None, np.random.default_rng(0)), idx)
    assert np.array_equal(training_ray_indices(kind, 5, None, None), np.arange(5))
    # a mix: the shares of each kind
    idx = training_ray_indices(kind, 40, {"near_miss": 0.5, "test_like": 0.25, "uniform": 0.25},
                               np.random.default_rng(1))
    assert np.bincount(kind[idx], minlength=8).tolist() == [10, 0, 0, 0, 0, 20, 0, 10]
    assert len(set(idx[kind[idx] == KIND_NEAR_MISS])) == 20  # without replacement when enough
    first = training_ray_indices(kind, 8, {"test_like": 1.0}, None)
    assert np.array_equal(first, np.flatnonzero(kind == KIND_TEST_LIKE)[:8])
    with pytest.raises(DdfhoError, match="ddfho rays DIR --add offset_aimed"):
        training_ray_indices(kind, 8, {"offset_aimed": 1.0}, None)
    assert KIND_NAMES[KIND_OFFSET_AIMED] == "offset_aimed"

