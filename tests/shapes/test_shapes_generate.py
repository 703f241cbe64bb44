"""Procedural objects: closed solids of the right size in the canonical frame,
deterministic per seed, varied across seeds."""

import numpy as np
import pytest
import trimesh

from ddfho.errors import DdfhoError
from ddfho.shapes import CATEGORIES, SIZE_RANGES, ObjectMesh, generate

LATHE = ("bottle", "bowl", "can", "jar")
FLAT = ("cellphone", "remote", "knife")


def test_public_constants():
    assert CATEGORIES == ("bottle", "bowl", "camera", "can", "cellphone", "jar", "knife", "remote")
    assert set(SIZE_RANGES) == set(CATEGORIES)
    for lo, hi in SIZE_RANGES.values():
        assert 0.05 < lo < hi <= 0.3


@pytest.mark.parametrize("category", CATEGORIES)
def test_closed_solid_in_size_range_and_centred(procedural_objects, category):
    lo, hi = SIZE_RANGES[category]
    for obj in procedural_objects[category][:5]:
        assert isinstance(obj, ObjectMesh)
        assert obj.vertices.dtype == np.float64 and obj.vertices.shape[1] == 3
        assert obj.faces.dtype == np.int64 and obj.faces.shape[1] == 3
        assert obj.source == "procedural" and obj.category == category and obj.watertight
        mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
        assert mesh.is_watertight, obj.instance_id
        assert mesh.is_winding_consistent, obj.instance_id
        assert mesh.volume > 0, obj.instance_id  # outward normals
        assert len(mesh.split(only_watertight=False)) == 1, obj.instance_id
        assert lo - 1e-9 <= obj.extents.max() <= hi + 1e-9, (obj.instance_id, obj.extents)
        centre = 0.5 * (obj.vertices.min(axis=0) + obj.vertices.max(axis=0))
        np.testing.assert_allclose(centre, 0.0, atol=1e-9)
        assert 1000 <= len(obj.faces) <= 25000, (obj.instance_id, len(obj.faces))


def _first_hit_z(obj, origin, direction):
    mesh = obj.to_trimesh()
    locations, _, _ = mesh.ray.intersects_location([origin], [direction], multiple_hits=False)
    assert len(locations) == 1
    return locations[0, 2]


@pytest.mark.parametrize("category", LATHE)
def test_upright_objects_stand_along_z_opening_up(procedural_objects, category):
    for obj in procedural_objects[category][:5]:
        ex, ey, ez = obj.extents
        z0, z1 = obj.vertices[:, 2].min(), obj.vertices[:, 2].max()
        down = _first_hit_z(obj, [0.0, 0.0, z1 + 1.0], [0.0, 0.0, -1.0])  # along the axis, from above
        up = _first_hit_z(obj, [0.0, 0.0, z0 - 1.0], [0.0, 0.0, 1.0])
        if category == "bowl":
            assert max(ex, ey) == obj.extents.max() and ez < 0.6 * ex
            assert down < z0 + 0.5 * ez and up < z0 + 0.35 * ez  # open top, solid bottom
        else:
            assert down > z1 - 0.1 * ez and up < z0 + 0.15 * ez  # closed at both ends (lids are recessed)
        if category == "bottle":
            assert ez == obj.extents.max()
            top = obj.vertices[obj.vertices[:, 2] > z1 - 0.03 * ez]
            assert np.hypot(top[:, 0], top[:, 1]).max() < 0.35 * max(ex, ey)  # cap up, narrow


@pytest.mark.parametrize("category", FLAT)
def test_flat_objects_long_along_z_thin_along_y(procedural_objects, category):
    for obj in procedural_objects[category][:5]:
        ex, ey, ez = obj.extents
        assert ez > ex > ey, (obj.instance_id, obj.extents)


def test_camera_is_wide_along_x(procedural_objects):
    for obj in procedural_objects["camera"][:5]:
        ex, ey, ez = obj.extents
        assert ex == obj.extents.max() and ez > 0.4 * ex


def test_knife_blade_is_a_proper_solid(procedural_objects):
    for obj in procedural_objects["knife"][:5]:
        v = obj.vertices
        z0, z1 = v[:, 2].min(), v[:, 2].max()
        # a slice through the middle of the blade (past the handle) is at least 2 mm thick
        blade = v[(v[:, 2] > z0 + 0.7 * (z1 - z0)) & (v[:, 2] < z0 + 0.75 * (z1 - z0))]
        assert 0.0019 <= np.ptp(blade[:, 1]) <= 0.0045, obj.instance_id
        assert np.ptp(blade[:, 0]) > 0.003


def test_same_seed_is_byte_identical(procedural_objects):
    for category in CATEGORIES:
        again = generate(category, 3)
        first = procedural_objects[category][3]
        assert again.vertices.tobytes() == first.vertices.tobytes()
        assert again.faces.tobytes() == first.faces.tobytes()
        assert again.instance_id == first.instance_id == f"{category}-3"
        assert again.symmetry.chamfer == first.symmetry.chamfer


def test_generator_matches_its_seed_and_gets_an_id():
    a = generate("jar", np.random.default_rng(7))
    b = generate("jar", 7)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert a.instance_id.startswith("jar-") and a.instance_id != b.instance_id
    assert generate("jar", 7, instance_id="mine").instance_id == "mine"


def test_different_seeds_give_different_shapes(procedural_objects):
    for category in CATEGORIES:
        extents = np.array([o.extents for o in procedural_objects[category]])
        assert len({tuple(np.round(e, 6)) for e in extents}) == len(extents), category


def _spread(values):
    values = np.asarray(values)
    return (values.max() - values.min()) / values.mean()


@pytest.mark.parametrize("category", CATEGORIES)
def test_variety_of_proportions(procedural_objects, category):
    objs = procedural_objects[category]
    ext = np.array([o.extents for o in objs])
    sizes = ext.max(axis=1)
    second = np.sort(ext, axis=1)[:, 1] / sizes  # second-largest extent / largest
    third = np.sort(ext, axis=1)[:, 0] / sizes
    volumes = np.array([o.to_trimesh().volume for o in objs]) / sizes**3
    assert _spread(sizes) > 0.15, category
    assert _spread(second) > 0.15 or _spread(third) > 0.15, category
    assert _spread(volumes) > 0.2, category


def test_lathe_objects_are_mostly_symmetric(procedural_objects):
    for category in LATHE:
        verdicts = [o.symmetry.symmetric for o in procedural_objects[category]]
        assert sum(verdicts) >= 8, category
        for o in procedural_objects[category]:
            n = o.symmetry.normal
            assert abs(n[2]) < 1e-3, (o.instance_id, n)  # a plane through the axis
            assert abs(np.linalg.norm(n) - 1.0) < 1e-9


def test_knife_mirror_plane_is_the_blade_plane(procedural_objects):
    for o in procedural_objects["knife"]:
        assert o.symmetry.symmetric
        np.testing.assert_allclose(o.symmetry.normal, [0.0, 1.0, 0.0], atol=1e-6)


def test_some_cameras_are_not_symmetric(procedural_objects):
    assert not all(o.symmetry.symmetric for o in procedural_objects["camera"])


def test_category_alias_and_errors():
    assert generate("remote_control", 1).category == "remote"
    assert generate("Remote Control", 1).faces.tobytes() == generate("remote", 1).faces.tobytes()
    with pytest.raises(DdfhoError, match="unknown object category 'mug'"):
        generate("mug", 0)
    with pytest.raises(DdfhoError, match="rng"):
        generate("can", 1.5)
    with pytest.raises(DdfhoError, match="non-negative"):
        generate("can", -1)
    with pytest.raises(DdfhoError):
        generate("can", True)


def test_to_trimesh_copies(procedural_objects):
    obj = procedural_objects["can"][0]
    mesh = obj.to_trimesh()
    mesh.vertices[0] += 1.0
    assert not np.allclose(mesh.vertices[0], obj.vertices[0])
