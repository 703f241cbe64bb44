"""Ray casting against analytic intersections: sphere, box, single triangle."""

import sys

import numpy as np
import pytest
import trimesh

from ddfho.ddf import RayCaster
from ddfho.ddf.sampling import uniform_ball, uniform_directions
from ddfho.errors import DdfhoError


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=5, radius=1.0)


@pytest.fixture(scope="module")
def sphere_caster(sphere):
    return RayCaster(sphere)


def _ray_sphere(o, d, r):
    """Analytic ray/sphere (centre 0): first t >= 0 or nan, per ray. d unit."""
    b = np.einsum("ij,ij->i", o, d)
    c = np.einsum("ij,ij->i", o, o) - r * r
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0))
    t0, t1 = -b - sq, -b + sq
    t = np.where(t0 >= 0, t0, t1)
    return np.where((disc >= 0) & (t >= 0), t, np.nan)


def _convex_first_hit(mesh, o, d, chunk=200):
    """Exact first hit t >= 0 of rays with a convex closed polytope (half-space slabs), nan for miss."""
    if len(o) > chunk:
        return np.concatenate([_convex_first_hit(mesh, o[i:i + chunk], d[i:i + chunk]) for i in range(0, len(o), chunk)])
    n = mesh.face_normals
    off = np.einsum("ij,ij->i", n, mesh.triangles[:, 0])
    nd = d @ n.T  # (R, F)
    num = off[None] - o @ n.T  # n.(v0 - o)
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = num / nd
    t_enter = np.where(nd < 0, tt, -np.inf).max(axis=1)
    t_exit = np.where(nd > 0, tt, np.inf).min(axis=1)
    inside = (num >= 0).all(axis=1)
    t = np.where(inside, t_exit, t_enter)
    ok = (t_enter <= t_exit) & (t_exit >= 0)
    return np.where(ok, t, np.nan)


def _unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_sphere_from_outside_matches_analytic_within_tessellation(sphere, sphere_caster):
    rng = np.random.default_rng(0)
    n = 20000
    o = uniform_directions(rng, n) * rng.uniform(1.2, 3.0, n)[:, None]
    d = _unit(-o + rng.normal(scale=0.5, size=(n, 3)))
    hit, dist = sphere_caster.cast(o, d)
    # The icosphere lies between the sphere of radius rho (smallest face-plane distance) and 1.
    rho = np.einsum("ij,ij->i", sphere.face_normals, sphere.triangles[:, 0]).min()
    assert 0.999 < rho < 1.0
    t_out, t_in = _ray_sphere(o, d, 1.0), _ray_sphere(o, d, rho)
    sure_hit = ~np.isnan(_ray_sphere(o, d, rho - 1e-6))
    sure_miss = np.isnan(_ray_sphere(o, d, 1.0 + 1e-6))
    assert sure_hit.sum() > 5000 and sure_miss.sum() > 2000
    assert hit[sure_hit].all()
    assert not hit[sure_miss].any()
    assert (dist[~hit] == 0).all()
    # exact bracket: t(unit sphere) <= t(mesh) <= t(inner sphere)
    assert (dist[sure_hit] >= t_out[sure_hit] - 1e-6).all()
    assert (dist[sure_hit] <= t_in[sure_hit] + 1e-6).all()
    # and the mesh is exact as a polytope (non-grazing hits)
    sub = np.flatnonzero(sure_hit)[:1500]
    exact = _convex_first_hit(sphere, o[sub], d[sub])
    cosang = -np.einsum("ij,ij->i", o[sub] + exact[:, None] * d[sub], d[sub])
    ok = cosang > 0.05
    assert ok.sum() > 1000
    assert np.abs(dist[sub][ok] - exact[ok]).max() < 1e-6


def test_rays_from_inside_hit_the_far_side(sphere, sphere_caster):
    rng = np.random.default_rng(1)
    n = 1500
    o = uniform_ball(rng, n, 0.9)
    d = uniform_directions(rng, n)
    hit, dist = sphere_caster.cast(o, d)
    assert hit.all()  # back faces count
    exact = _convex_first_hit(sphere, o, d)
    assert np.abs(dist - exact).max() < 1e-6
    rho = np.einsum("ij,ij->i", sphere.face_normals, sphere.triangles[:, 0]).min()
    assert (dist >= _ray_sphere(o, d, rho) - 1e-6).all() and (dist <= _ray_sphere(o, d, 1.0) + 1e-6).all()


def test_rays_pointing_away_miss(sphere_caster):
    rng = np.random.default_rng(2)
    o = uniform_directions(rng, 3000) * rng.uniform(1.01, 5.0, 3000)[:, None]
    d = _unit(o + rng.normal(scale=0.1, size=o.shape))  # outward, away from the sphere
    hit, dist = sphere_caster.cast(o, d)
    assert not hit.any() and (dist == 0).all()
    # the sphere is behind these rays: only t >= 0 counts
    hit, _ = sphere_caster.cast(o, -d)
    assert hit.all()


def _box_slabs(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    t = np.where(tmin >= 0, tmin, tmax)
    return np.where((tmin <= tmax) & (tmax >= 0), t, np.nan)


def test_box_exact():
    ext = np.array([0.3, 0.5, 0.2])
    box = trimesh.creation.box(extents=ext)
    caster = RayCaster(box)
    rng = np.random.default_rng(3)
    n = 20000
    o = uniform_ball(rng, n, 1.5)
    d = _unit(rng.uniform(-0.3, 0.3, (n, 3)) - o)  # roughly towards the box
    hit, dist = caster.cast(o, d)
    lo, hi = -ext / 2, ext / 2
    t = _box_slabs(o, d, lo, hi)
    robust_hit = ~np.isnan(_box_slabs(o, d, lo + 1e-4, hi - 1e-4))
    robust_miss = np.isnan(_box_slabs(o, d, lo - 1e-4, hi + 1e-4))
    assert robust_hit.sum() > 1000 and robust_miss.sum() > 1000
    assert hit[robust_hit].all() and not hit[robust_miss].any()
    assert np.abs(dist[robust_hit] - t[robust_hit]).max() < 1e-6
    # rays from inside the box hit its far side exactly
    oi = rng.uniform(lo * 0.9, hi * 0.9, (2000, 3))
    di = uniform_directions(rng, 2000)
    hit, dist = caster.cast(oi, di)
    assert hit.all()
    assert np.abs(dist - _box_slabs(oi, di, lo, hi)).max() < 1e-6


def test_single_triangle_front_and_back_faces():
    tri = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
    caster = RayCaster(tri)
    o = np.array([[0.2, 0.2, 1.0], [0.2, 0.2, -2.0], [0.2, 0.2, 1.0], [0.2, 0.2, -2.0], [2.0, 2.0, 1.0]])
    d = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, 0, 1.0], [0, 0, -1.0], [0, 0, -1.0]])
    hit, dist = caster.cast(o, d)
    assert hit.tolist() == [True, True, False, False, False]
    np.testing.assert_allclose(dist, [1.0, 2.0, 0, 0, 0], atol=1e-12)
    # directions need not be unit: they are normalised, dist stays Euclidean
    hit, dist = caster.cast(o[:2], d[:2] * 7.0)
    np.testing.assert_allclose(dist, [1.0, 2.0], atol=1e-12)


def test_rays_starting_on_the_surface_report_the_next_hit():
    """Documented behaviour: hits closer than t_min are ignored, so an origin on the
    surface reports the next crossing beyond t_min (never t = 0)."""
    ext = np.array([1.0, 2.0, 3.0])
    box = trimesh.creation.box(extents=ext)
    caster = RayCaster(box)
    assert caster.t_min == pytest.approx(1e-5 * box.scale)
    rng = np.random.default_rng(4)
    n = 3000
    # origins on the +x face, away from its edges
    o = np.column_stack([np.full(n, 0.5), rng.uniform(-0.9, 0.9, n), rng.uniform(-1.4, 1.4, n)])
    d = uniform_directions(rng, n)
    d[:, 0] = -np.abs(d[:, 0]) - 0.05  # inward (at least ~3 degrees off the face)
    d = _unit(d)
    hit, dist = caster.cast(o, d)
    assert hit.all() and (dist > caster.t_min).all()
    np.testing.assert_allclose(dist, _box_slabs(o + 1e-9 * d, d, -ext / 2, ext / 2), atol=1e-6)
    d_out = d.copy()
    d_out[:, 0] *= -1  # outward: convex box, nothing further along
    hit, dist = caster.cast(o, d_out)
    assert not hit.any()


def test_sphere_surface_origins(sphere, sphere_caster):
    rng = np.random.default_rng(5)
    p, face = trimesh.sample.sample_surface(sphere, 2000, seed=5)
    nrm = sphere.face_normals[face]
    d = uniform_directions(rng, 2000)
    cos = np.einsum("ij,ij->i", d, nrm)
    keep = np.abs(cos) > 0.02  # leave out rays within ~1 degree of the face plane
    p, nrm, d, cos = p[keep], nrm[keep], d[keep], cos[keep]
    hit, dist = sphere_caster.cast(p, d)
    assert not hit[cos > 0].any()  # outward from a convex surface: miss
    inward = cos < 0
    assert hit[inward].all() and (dist[inward] > sphere_caster.t_min).all()
    exact = _convex_first_hit(sphere, p[inward] - 1e-9 * nrm[inward], d[inward])
    assert np.abs(dist[inward] - exact).max() < 1e-6


def test_chunking_gives_identical_results(sphere):
    rng = np.random.default_rng(6)
    o = uniform_ball(rng, 3000, 2.0)
    d = uniform_directions(rng, 3000)
    h1, d1 = RayCaster(sphere).cast(o, d)
    h2, d2 = RayCaster(sphere, chunk_size=257).cast(o, d)
    assert np.array_equal(h1, h2) and np.array_equal(d1, d2)
    h, dd = RayCaster(sphere).cast(np.zeros((0, 3)), np.zeros((0, 3)))
    assert h.shape == (0,) and dd.shape == (0,)


def test_triangle_engine_agrees_with_embree():
    box = trimesh.creation.box(extents=(0.4, 0.3, 0.2))
    rng = np.random.default_rng(7)
    o = uniform_ball(rng, 300, 1.0)
    d = _unit(-o + rng.normal(scale=0.2, size=o.shape))
    he, de = RayCaster(box).cast(o, d)
    ht, dt = RayCaster(box, engine="triangle").cast(o, d)
    assert he.mean() > 0.2
    assert (he == ht).mean() > 0.99
    both = he & ht
    assert np.abs(de[both] - dt[both]).max() < 1e-6


def test_missing_embreex_is_an_error_not_a_silent_fallback(monkeypatch):
    monkeypatch.setitem(sys.modules, "embreex", None)
    monkeypatch.delitem(sys.modules, "trimesh.ray.ray_pyembree", raising=False)
    with pytest.raises(DdfhoError, match="embreex"):
        RayCaster(trimesh.creation.box())
    RayCaster(trimesh.creation.box(), engine="triangle")  # explicit opt-in still works


def test_bad_input():
    box = trimesh.creation.box()
    caster = RayCaster(box)
    with pytest.raises(DdfhoError, match="expected \\(N, 3\\)"):
        caster.cast(np.zeros(3), np.ones(3))
    with pytest.raises(DdfhoError, match="one direction per origin"):
        caster.cast(np.zeros((2, 3)), np.ones((3, 3)))
    with pytest.raises(DdfhoError, match="zero length"):
        caster.cast(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(DdfhoError, match="NaN"):
        caster.cast(np.full((1, 3), np.nan), np.ones((1, 3)))
    with pytest.raises(DdfhoError, match="unknown ray engine"):
        RayCaster(box, engine="optix")
    with pytest.raises(DdfhoError, match="no faces"):
        RayCaster(trimesh.Trimesh(np.zeros((3, 3)), np.zeros((0, 3), int)))
    with pytest.raises(DdfhoError, match="trimesh.Trimesh"):
        RayCaster(np.zeros((3, 3)))
