"""The mirror-plane test on shapes whose symmetry is known analytically."""

import numpy as np
import pytest
import trimesh

from ddfho.errors import DdfhoError
from ddfho.shapes import SYMMETRY_THRESHOLD, Symmetry, find_symmetry
from ddfho.shapes.symmetry import surface_moments


def _sym(mesh, **kwargs) -> Symmetry:
    return find_symmetry(mesh.vertices, mesh.faces, **kwargs)


def _box_with_bump(bump_size, bump_centre):
    box = trimesh.creation.box([0.1, 0.06, 0.04])
    bump = trimesh.creation.box([bump_size] * 3)
    bump.apply_translation(bump_centre)
    return trimesh.util.concatenate([box, bump])


def _axis_index(normal):
    k = int(np.argmax(np.abs(normal)))
    np.testing.assert_allclose(np.abs(normal), np.eye(3)[k], atol=1e-6)
    return k


def test_box_and_cylinder_are_symmetric():
    box = _sym(trimesh.creation.box([0.1, 0.06, 0.04]))
    assert box.symmetric and box.chamfer < 0.2 * SYMMETRY_THRESHOLD
    _axis_index(box.normal)
    assert abs(box.offset) < 1e-9
    cylinder = _sym(trimesh.creation.cylinder(0.03, 0.12, sections=64))
    assert cylinder.symmetric and cylinder.chamfer < 0.2 * SYMMETRY_THRESHOLD


def test_box_with_a_corner_bump_is_not_symmetric():
    result = _sym(_box_with_bump(0.03, [0.05, 0.03, 0.02]))
    assert not result.symmetric
    assert result.chamfer > 3 * SYMMETRY_THRESHOLD


def test_bump_off_centre_on_top_leaves_only_the_y_plane():
    mesh = _box_with_bump(0.02, [0.03, 0.0, 0.025])  # breaks the x and z planes, not y
    result = _sym(mesh)
    assert result.symmetric
    assert _axis_index(result.normal) == 1
    np.testing.assert_allclose(result.normal, [0.0, 1.0, 0.0], atol=1e-9)
    assert abs(result.offset) < 1e-9
    # the reflection maps the surface onto itself: mirrored vertices are on the mesh
    mirrored = result.reflect_points(mesh.vertices)
    _, distance, _ = trimesh.proximity.closest_point(mesh, mirrored[::7])
    assert distance.max() < 1e-9


def test_plane_follows_translation_rotation_and_is_scale_free():
    mesh = _box_with_bump(0.02, [0.03, 0.0, 0.025])
    base = _sym(mesh)
    moved = mesh.copy()
    moved.apply_translation([0.5, 0.2, -0.1])
    m = _sym(moved)
    np.testing.assert_allclose(m.normal, [0.0, 1.0, 0.0], atol=1e-9)
    assert m.offset == pytest.approx(0.2, abs=1e-9)
    assert m.chamfer == pytest.approx(base.chamfer, rel=1e-6)

    scaled = mesh.copy()
    scaled.apply_scale(1000.0)  # millimetres: the verdict and chamfer do not change
    s = _sym(scaled)
    assert s.symmetric and s.chamfer == pytest.approx(base.chamfer, rel=1e-6)

    turned = mesh.copy()
    turned.apply_transform(trimesh.transformations.rotation_matrix(np.radians(30), [0, 0, 1]))
    r = _sym(turned)  # found through the principal axes
    assert r.symmetric
    expected = np.array([-np.sin(np.radians(30)), np.cos(np.radians(30)), 0.0])
    assert abs(abs(r.normal @ expected) - 1.0) < 1e-6


def test_reflect_directions_and_points():
    s = Symmetry(normal=np.array([0.0, 0.0, 1.0]), offset=0.5, chamfer=0.0, symmetric=True)
    np.testing.assert_allclose(s.reflect_points([[1.0, 2.0, 0.0]]), [[1.0, 2.0, 1.0]])
    np.testing.assert_allclose(s.reflect_directions([0.0, 0.6, 0.8]), [0.0, 0.6, -0.8])


def test_deterministic_per_rng():
    mesh = _box_with_bump(0.03, [0.05, 0.03, 0.02])
    a, b = _sym(mesh, rng=3), _sym(mesh, rng=3)
    assert a.chamfer == b.chamfer and np.array_equal(a.normal, b.normal)
    assert _sym(mesh, rng=4).chamfer != a.chamfer


def test_threshold_is_applied():
    mesh = trimesh.creation.box([0.1, 0.06, 0.04])
    assert not _sym(mesh, threshold=1e-8).symmetric


def test_surface_moments_of_a_box():
    box = trimesh.creation.box([2.0, 1.0, 1.0])
    centroid, cov = surface_moments(box.vertices, box.faces)
    np.testing.assert_allclose(centroid, 0.0, atol=1e-12)
    # area-weighted second moment of the surface, x: faces x = +-1 (area 1 each) and
    # four 2x1 faces with x uniform on [-1, 1]
    expected_xx = (2 * 1.0 * 1.0 + 4 * 2.0 * (1.0 / 3.0)) / 10.0
    assert cov[0, 0] == pytest.approx(expected_xx)
    assert abs(cov[0, 1]) < 1e-12


@pytest.mark.parametrize(
    "vertices, faces, match",
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "vertices"),
        (np.ones((3, 2)), [[0, 1, 2]], "vertices"),
        (np.eye(3), [[0, 1, 5]], "faces"),
        (np.zeros((3, 3)), [[0, 1, 2]], "zero size|no surface"),
        ([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0]], [[0, 1, 2]], "finite"),
    ],
)
def test_bad_input(vertices, faces, match):
    with pytest.raises(DdfhoError, match=match):
        find_symmetry(vertices, faces)
