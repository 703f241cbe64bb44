"""Training ray mix, ground truth and test-time rays (normalised frame)."""

import inspect

import numpy as np
import pytest
import trimesh

from ddfho.ddf import (
    KIND_AIMED,
    KIND_SPHERE_AIMED,
    KIND_SPHERE_INWARD,
    KIND_TANGENT,
    KIND_UNIFORM,
    RayCaster,
    generate_ground_truth,
    grid_query_rays,
    query_rays,
    sample_training_rays,
)
from ddfho.ddf.sampling import split_counts
from ddfho.errors import DdfhoError

R_OBJ = 0.3  # a 6 cm-radius ball in normalised units


@pytest.fixture(scope="module")
def ball_mesh():
    m = trimesh.creation.icosphere(subdivisions=4, radius=R_OBJ)
    m.apply_translation([0.1, -0.05, 0.2])
    return m


@pytest.fixture(scope="module")
def gt(ball_mesh):
    return generate_ground_truth(ball_mesh, np.random.default_rng(0), n=48000)


def _analytic_hit(o, d, c, r):
    oc = o - c
    b = np.einsum("ij,ij->i", oc, d)
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - r * r)
    return (disc >= 0) & (-b + np.sqrt(np.maximum(disc, 0)) >= 0)


def test_shapes_dtypes_unit_dirs_in_ball(gt):
    assert len(gt) == 48000
    assert gt.origins.shape == (48000, 3) and gt.origins.dtype == np.float32
    assert gt.dirs.shape == (48000, 3) and gt.dirs.dtype == np.float32
    assert gt.kind.dtype == np.uint8 and gt.hit.dtype == bool and gt.dist.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(gt.dirs.astype(np.float64), axis=1), 1.0, atol=1e-6)
    assert (np.linalg.norm(gt.origins.astype(np.float64), axis=1) <= 1.0 + 1e-6).all()
    assert (gt.dist[~gt.hit] == 0).all() and (gt.dist[gt.hit] > 0).all()
    assert gt.domain_radius == 1.0


def test_kind_proportions(gt):
    assert gt.counts() == {"uniform": 12000, "aimed": 12000, "tangent": 12000, "sphere_aimed": 12000}
    rays = sample_training_rays(trimesh.creation.box(extents=(0.3, 0.3, 0.3)), np.random.default_rng(1), n=1001,
                                mix=(0.5, 0.2, 0.2, 0.1))
    assert np.bincount(rays.kind, minlength=4).tolist() == [501, 200, 200, 100]  # largest remainder
    assert split_counts(10, (1, 1, 1, 1)).tolist() == [3, 3, 2, 2]
    assert not rays.has_gt


def test_kinds_geometry(gt, ball_mesh):
    k = gt.kind
    c = np.array([0.1, -0.05, 0.2])
    o, d = gt.origins.astype(np.float64), gt.dirs.astype(np.float64)
    # (b), (d): aimed at the surface, nearly all hit
    assert gt.hit[k == KIND_AIMED].mean() > 0.9
    assert gt.hit[k == KIND_SPHERE_AIMED].mean() > 0.9
    # (d) origins on the bounding sphere
    np.testing.assert_allclose(np.linalg.norm(o[k == KIND_SPHERE_AIMED], axis=1), 1.0, atol=1e-6)
    # (a) hit as often as the geometry says (analytic sphere test on the same rays)
    ua = k == KIND_UNIFORM
    expected = _analytic_hit(o[ua], d[ua], c, R_OBJ).mean()
    assert 0.02 < expected < 0.2
    assert abs(gt.hit[ua].mean() - expected) < 0.005
    # (c) near-tangent: the ray passes through a surface point, close to tangent there
    tc = k == KIND_TANGENT
    assert gt.hit[tc].mean() > 0.99
    x = o[tc] + gt.dist[tc, None] * d[tc]  # first hit point
    nrm = (x - c) / np.linalg.norm(x - c, axis=1, keepdims=True)
    grazing = np.abs(np.einsum("ij,ij->i", nrm, d[tc]))
    # the first hit is at or before the sampled point: mostly shallow incidence
    assert np.median(grazing) < 0.35
    # overall: hit distance matches the analytic sphere within tessellation
    hit_points = o[gt.hit] + gt.dist[gt.hit, None] * d[gt.hit]
    r = np.linalg.norm(hit_points - c, axis=1)
    assert (np.abs(r - R_OBJ) < 2e-3).all()


def test_determinism(ball_mesh):
    a = generate_ground_truth(ball_mesh, np.random.default_rng(42), n=4000)
    b = generate_ground_truth(ball_mesh, np.random.default_rng(42), n=4000)
    c = generate_ground_truth(ball_mesh, np.random.default_rng(43), n=4000)
    for name in ("origins", "dirs", "kind", "hit", "dist"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.origins, c.origins)


def test_domain_radius_and_unshuffled(ball_mesh):
    rays = sample_training_rays(ball_mesh, np.random.default_rng(2), n=2000, domain_radius=0.5, shuffle=False)
    assert (np.linalg.norm(rays.origins.astype(np.float64), axis=1) <= 0.5 + 1e-6).all()
    assert (np.diff(rays.kind.astype(int)) >= 0).all()  # grouped by kind
    assert rays.domain_radius == 0.5


def test_object_partly_outside_ball_and_fully_outside():
    big = trimesh.creation.box(extents=(3.0, 0.2, 0.2))  # sticks out of the unit ball
    rays = generate_ground_truth(big, np.random.default_rng(3), n=2000)
    assert (np.linalg.norm(rays.origins.astype(np.float64), axis=1) <= 1 + 1e-6).all()
    far = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    far.apply_translation([5.0, 0, 0])
    with pytest.raises(DdfhoError, match="inside the sampling ball"):
        sample_training_rays(far, np.random.default_rng(3), n=100)


def test_caster_reuse(ball_mesh):
    caster = RayCaster(ball_mesh)
    a = generate_ground_truth(ball_mesh, np.random.default_rng(5), n=500, caster=caster)
    b = generate_ground_truth(ball_mesh, np.random.default_rng(5), n=500)
    assert np.array_equal(a.dist, b.dist)
    with pytest.raises(DdfhoError, match="different mesh"):
        generate_ground_truth(ball_mesh.copy(), np.random.default_rng(5), n=10, caster=caster)


def test_query_rays_depend_on_the_domain_only():
    params = inspect.signature(query_rays).parameters
    assert "mesh" not in " ".join(params) and list(params)[:3] == ["rng", "n", "domain_radius"]
    assert not any("mesh" in p for p in inspect.signature(grid_query_rays).parameters)
    q = query_rays(np.random.default_rng(0), 10000, domain_radius=0.8)
    assert q.counts() == {"uniform": 5000, "sphere_inward": 5000}
    o, d = q.origins.astype(np.float64), q.dirs.astype(np.float64)
    assert (np.linalg.norm(o, axis=1) <= 0.8 + 1e-6).all()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-6)
    s = q.kind == KIND_SPHERE_INWARD
    np.testing.assert_allclose(np.linalg.norm(o[s], axis=1), 0.8, atol=1e-6)
    assert (np.einsum("ij,ij->i", o[s], d[s]) < 0).all()  # pointing inward
    assert not q.has_gt
    q2 = query_rays(np.random.default_rng(0), 10000, domain_radius=0.8)
    assert np.array_equal(q.origins, q2.origins)


def test_grid_query_rays():
    g = grid_query_rays(views=6, resolution=16, domain_radius=1.0)
    per_view = len(g) // 6
    assert len(g) == 6 * per_view and per_view > 150
    o, d = g.origins.astype(np.float64), g.dirs.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(o, axis=1), 1.0, atol=1e-6)
    assert (np.einsum("ij,ij->i", o, d) <= 1e-6).all()
    assert (g.kind == KIND_SPHERE_INWARD).all()
    assert np.array_equal(g.origins, grid_query_rays(6, 16).origins)


def test_bad_sampler_input(ball_mesh):
    rng = np.random.default_rng(0)
    with pytest.raises(DdfhoError, match="Generator"):
        sample_training_rays(ball_mesh, 0, n=10)
    with pytest.raises(DdfhoError, match="4 fractions"):
        sample_training_rays(ball_mesh, rng, n=10, mix=(0.5, 0.5))
    with pytest.raises(DdfhoError, match="non-negative"):
        sample_training_rays(ball_mesh, rng, n=10, mix=(1, -1, 0, 0))
    with pytest.raises(DdfhoError, match="domain_radius"):
        query_rays(rng, 10, domain_radius=0)
    with pytest.raises(DdfhoError, match="integer"):
        query_rays(rng, 2.5)
