"""Grasps hold their objects: thumb + two fingers touching, no deep penetration,
palm toward the object; checked against analytic signed distances and, for every
procedural category, against an independent signed distance (exact closest points on
all triangles, inside by the winding number): the synthesiser's own figures come from
surface samples and Embree ray parity, so neither judges itself."""

import numpy as np
import pytest
import torch
import trimesh

from ddfho.errors import DdfhoError
from ddfho.geometry.rotations import axis_angle_to_matrix
from ddfho.grasp import GraspSynthesizer, ObjectSDF
from ddfho.grasp.hand_regions import hand_regions


def _cylinder_sdf(p, r, h):
    dx = np.linalg.norm(p[:, :2], axis=1) - r
    dz = np.abs(p[:, 2]) - h / 2
    return np.minimum(np.maximum(dx, dz), 0) + np.hypot(np.maximum(dx, 0), np.maximum(dz, 0))


def _box_sdf(p, extents):
    q = np.abs(p) - np.asarray(extents) / 2
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


OBJECTS = {
    "bottle-like cylinder": (trimesh.creation.cylinder(radius=0.033, height=0.2, sections=128), "bottle",
                             lambda p: _cylinder_sdf(p, 0.033, 0.2)),
    "phone-like slab": (trimesh.creation.box((0.07, 0.009, 0.145)), "cellphone",
                        lambda p: _box_sdf(p, (0.07, 0.009, 0.145))),
    "remote-like bar": (trimesh.creation.box((0.045, 0.025, 0.18)), "remote",
                        lambda p: _box_sdf(p, (0.045, 0.025, 0.18))),
}


def _winding_number(points, mesh, chunk=256):
    """Generalised winding number (N,) of points (N, 3) w.r.t. a closed mesh: 1 inside,
    0 outside (sum of the triangles' signed solid angles, Van Oosterom & Strackee)."""
    tris = mesh.triangles
    w = np.zeros(len(points))
    for s in range(0, len(tris), chunk):
        a, b, c = (tris[s:s + chunk, i][None] - points[:, None] for i in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        num = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nfi,nfi->nf", a, b) * lc + np.einsum("nfi,nfi->nf", a, c) * lb
               + np.einsum("nfi,nfi->nf", b, c) * la)
        w += 2.0 * np.arctan2(num, den).sum(1)
    return w / (4.0 * np.pi)


def _crossings(points, mesh, direction):
    """How many times the ray from each point along ``direction`` crosses the mesh (Embree)."""
    d = np.broadcast_to(np.asarray(direction, float) / np.linalg.norm(direction), points.shape)
    _, ray = mesh.ray.intersects_id(points, d, multiple_hits=True)
    return np.bincount(ray, minlength=len(points))


def _independent_signed_distance(points, mesh, needed=()):
    """Signed distance (N,), metres, negative inside: exact distance to the nearest
    triangle (trimesh.proximity) and inside by the parity of two opposite rays of our
    own (Embree), the winding number deciding where the two disagree.

    Computed for the inside points and the ``needed`` indices within 1 cm of the
    surface (found with 200K surface samples of our own); the rest get +inf (outside
    and not close: nothing a contact or penetration bound looks at)."""
    from scipy.spatial import cKDTree

    up, down = (_crossings(points, mesh, s * np.array([0.31, -0.52, 0.79])) % 2 for s in (1.0, -1.0))
    inside = up == 1
    unsure = np.nonzero(up != down)[0]
    inside[unsure] = _winding_number(points[unsure], mesh) > 0.5
    near = np.asarray(needed, dtype=int)
    samples = trimesh.sample.sample_surface(mesh, 200_000, seed=123)[0]
    near = near[cKDTree(samples).query(points[near], distance_upper_bound=0.01)[0] < 0.01]
    ids = np.union1d(np.nonzero(inside)[0], near)
    d = np.full(len(points), np.inf)
    d[ids] = trimesh.proximity.closest_point(mesh, points[ids])[1]
    return np.where(inside, -d, d)


def _check_holds(hand, g, d):
    """Thumb + two fingers within 3.5 mm of the surface, no skin deeper than 3.5 mm, and
    the reported contact and penetration figures equal the independent ones (0.5 mm)."""
    regions = hand_regions(hand)
    touching = [f for f, ids in regions.fingers.items() if d[ids].min() <= 0.0035]
    assert "thumb" in touching and len(touching) >= 3, touching
    assert -d.min() <= 0.0035  # deepest skin point inside the object
    assert abs(g.max_penetration_mm - max(0.0, -d.min()) * 1000) < 0.5
    for f in g.fingers_in_contact:
        assert abs(g.contact_mm[f] - d[regions.fingers[f]].min() * 1000) < 0.5, f


@pytest.fixture(scope="module")
def synthesizer(hand32):
    return GraspSynthesizer(hand32)


def _posed(hand, g):
    f = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    return hand(f(g.global_orient), f(g.pose), f(g.transl)).vertices[0].numpy().astype(np.float64)


@pytest.mark.parametrize("name", list(OBJECTS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grasp_meets_contact_and_penetration_bounds(synthesizer, hand32, name, seed):
    mesh, category, analytic = OBJECTS[name]
    g = synthesizer.grasp(mesh, np.random.default_rng(seed), category=category)
    assert g.success, g
    verts = _posed(hand32, g)
    d = analytic(verts)  # independent of the grasp code's own distance field
    _check_holds(hand32, g, d)  # the reported figures match to the tessellation error
    regions = hand_regions(hand32)
    # the palm faces the object: its normal (hand -y) points toward the object's centre
    R = axis_angle_to_matrix(torch.as_tensor(g.global_orient)).numpy()
    palm = verts[regions.palm].mean(0)
    assert (R @ np.array([0.0, -1.0, 0.0])) @ (mesh.bounding_box.centroid - palm) > 0


def test_grasps_are_deterministic_and_vary_with_the_seed(synthesizer):
    mesh = OBJECTS["bottle-like cylinder"][0]
    a = synthesizer.grasp(mesh, np.random.default_rng(5), category="bottle")
    b = synthesizer.grasp(mesh, np.random.default_rng(5), category="bottle")
    c = synthesizer.grasp(mesh, np.random.default_rng(6), category="bottle")
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.transl, b.transl)
    assert not np.allclose(a.transl, c.transl)


def test_object_sdf_matches_analytic_distance():
    mesh, _, analytic = OBJECTS["remote-like bar"]
    sdf = ObjectSDF(mesh)
    p = np.random.default_rng(0).uniform(-0.06, 0.06, (5000, 3)) * [1, 1, 2]
    near = np.abs(analytic(p)) < 0.01
    np.testing.assert_allclose(sdf.exact(p)[near], analytic(p)[near], atol=2e-4)
    grid = sdf.grid(torch.as_tensor(p, dtype=torch.float32)).numpy()
    assert np.abs(grid - analytic(p))[near].max() < 1.5e-3


def test_unholdable_or_broken_objects_are_reported(synthesizer):
    open_box = trimesh.creation.box((0.05, 0.05, 0.1))
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)
    with pytest.raises(DdfhoError, match="watertight"):
        synthesizer.grasp(open_box, np.random.default_rng(0))
    huge = trimesh.creation.box((0.8, 0.8, 0.8))  # no plan fits a hand around it
    with pytest.raises(DdfhoError, match="larger than a hand can hold"):
        synthesizer.grasp(huge, np.random.default_rng(0), max_attempts=3)


@pytest.mark.parametrize("category", ["bottle", "bowl", "camera", "can", "cellphone", "jar", "knife", "remote"])
def test_grasps_of_procedural_objects_meet_the_bounds(synthesizer, hand32, category):
    from ddfho.shapes import generate

    mesh = generate(category, 11).to_trimesh()
    g = synthesizer.grasp(mesh, np.random.default_rng(0), category=category)
    assert g.success, (category, g.fingers_in_contact, g.max_penetration_mm)
    assert "thumb" in g.fingers_in_contact and len(g.fingers_in_contact) >= 3
    assert all(g.contact_mm[f] <= 3.0 for f in g.fingers_in_contact)
    assert g.max_penetration_mm <= 3.0
    fingers = np.concatenate(list(hand_regions(hand32).fingers.values()))
    _check_holds(hand32, g, _independent_signed_distance(_posed(hand32, g), mesh, needed=fingers))
