"""User meshes: formats, repair, units, centring, folder scanning, bad files."""

import logging

import numpy as np
import pytest
import trimesh

from ddfho.errors import DdfhoError
from ddfho.shapes import GENERIC_SIZE_RANGE, SIZE_RANGES, generate, load_object, save_object, scan_objects


def _unit_mesh():
    """A closed, asymmetric-in-z mesh about 1 unit across, off the origin (ShapeNet-like)."""
    cone = trimesh.creation.cone(radius=0.3, height=1.0, sections=32)
    cone.apply_translation([0.2, -0.1, 0.4])
    return cone


def _write(mesh, path):
    mesh.export(path)
    return path


def _centred(obj):
    centre = 0.5 * (obj.vertices.min(axis=0) + obj.vertices.max(axis=0))
    return np.allclose(centre, 0.0, atol=1e-9)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".glb", ".gltf", ".off"])
def test_unit_mesh_is_centred_and_rescaled_into_the_category_range(tmp_path, suffix):
    path = _write(_unit_mesh(), tmp_path / f"thing{suffix}")
    obj = load_object(path, category="bottle", rng=0)
    lo, hi = SIZE_RANGES["bottle"]
    assert lo <= obj.extents.max() <= hi
    assert _centred(obj)
    assert obj.watertight and obj.category == "bottle" and obj.instance_id == "thing"
    assert obj.source == str(path)
    mesh = obj.to_trimesh()
    assert mesh.is_watertight and mesh.volume > 0
    # shape kept: proportions of the cone survive
    np.testing.assert_allclose(obj.extents / obj.extents.max(), [0.6, 0.6, 1.0], atol=0.02)
    assert obj.symmetry is not None and obj.symmetry.symmetric


def test_rescale_is_deterministic_per_rng(tmp_path):
    path = _write(_unit_mesh(), tmp_path / "a.ply")
    a, b = load_object(path, "can", rng=5), load_object(path, "can", rng=5)
    assert np.array_equal(a.vertices, b.vertices)
    assert not np.array_equal(a.vertices, load_object(path, "can", rng=6).vertices)
    assert np.array_equal(load_object(path, "can").vertices, load_object(path, "can").vertices)  # rng=None


def test_category_from_the_parent_folder_or_generic_range(tmp_path):
    (tmp_path / "remote_control").mkdir()
    (tmp_path / "misc").mkdir()
    a = load_object(_write(_unit_mesh(), tmp_path / "remote_control" / "r.obj"), rng=1)
    assert a.category == "remote"
    assert SIZE_RANGES["remote"][0] <= a.extents.max() <= SIZE_RANGES["remote"][1]
    b = load_object(_write(_unit_mesh(), tmp_path / "misc" / "m.obj"), rng=1)
    assert b.category == "unknown"
    assert GENERIC_SIZE_RANGE[0] <= b.extents.max() <= GENERIC_SIZE_RANGE[1]
    with pytest.raises(DdfhoError, match="unknown object category"):
        load_object(tmp_path / "misc" / "m.obj", category="teapot")


def test_millimetre_mesh_is_rescaled_and_metre_mesh_kept(tmp_path):
    mm = _unit_mesh()
    mm.apply_scale(150.0)  # a 150 mm bottle written in millimetres
    obj = load_object(_write(mm, tmp_path / "mm.stl"), category="bottle", rng=0)
    assert SIZE_RANGES["bottle"][0] <= obj.extents.max() <= SIZE_RANGES["bottle"][1]

    metre = _unit_mesh()
    metre.apply_scale(0.12)
    obj = load_object(_write(metre, tmp_path / "m.ply"), category="bottle", rng=0)
    np.testing.assert_allclose(obj.extents, metre.extents, rtol=1e-6)  # kept (0.12 m, outside the bottle range)
    assert _centred(obj)
    np.testing.assert_allclose(obj.vertices.min(axis=0), -0.5 * metre.extents, atol=1e-6)


def test_up_axis_turns_y_up_models_to_z_up(tmp_path):
    cone = trimesh.creation.cone(radius=0.03, height=0.1, sections=32)  # apex +z
    cone.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # apex +y
    obj = load_object(_write(cone, tmp_path / "y_up.obj"), category="bottle", up="y")
    np.testing.assert_allclose(obj.extents, [0.06, 0.06, 0.1], atol=1e-3)
    apex = obj.vertices[np.argmax(obj.vertices[:, 2])]
    np.testing.assert_allclose(apex[:2], 0.0, atol=1e-6)
    with pytest.raises(DdfhoError, match="up axis"):
        load_object(tmp_path / "y_up.obj", up="w")


def test_glb_scene_parts_are_concatenated(tmp_path):
    a = trimesh.creation.box([0.05, 0.05, 0.05])
    b = trimesh.creation.icosphere(2, radius=0.02)
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a")
    scene.add_geometry(b, node_name="b", transform=trimesh.transformations.translation_matrix([0.1, 0, 0]))
    path = tmp_path / "scene.glb"
    scene.export(path)
    obj = load_object(path, category="camera")
    assert len(obj.faces) == len(a.faces) + len(b.faces)
    np.testing.assert_allclose(obj.extents, [0.145, 0.05, 0.05], atol=1e-6)
    assert obj.watertight


def test_seams_are_merged_and_small_hole_filled(tmp_path):
    sphere = trimesh.creation.icosphere(3, radius=0.05)
    # unshared vertices per face (as an exporter with per-face normals writes them)
    soup = trimesh.Trimesh(sphere.vertices[sphere.faces].reshape(-1, 3), np.arange(len(sphere.faces) * 3).reshape(-1, 3),
                           process=False)
    obj = load_object(_write(soup, tmp_path / "soup.stl"), category="jar")
    assert obj.watertight and len(obj.vertices) == len(sphere.vertices)

    holed = sphere.copy()
    near_pole = np.argsort(-holed.triangles_center[:, 2])[:6]  # a small hole at the top
    holed.update_faces(np.setdiff1d(np.arange(len(holed.faces)), near_pole))
    holed.remove_unreferenced_vertices()
    assert not holed.is_watertight
    obj = load_object(_write(holed, tmp_path / "holed.ply"), category="jar")
    assert obj.watertight
    mesh = obj.to_trimesh()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0


def test_big_opening_is_rebuilt_as_a_closed_shell(tmp_path, caplog):
    sphere = trimesh.creation.icosphere(3, radius=0.05)
    keep = sphere.triangles_center[:, 2] < 0.02  # a bowl-like cap with a wide opening
    sphere.update_faces(keep)
    sphere.remove_unreferenced_vertices()
    path = _write(sphere, tmp_path / "open.obj")
    with caplog.at_level(logging.INFO, logger="ddfho.shapes"):
        obj = load_object(path, category="bowl")
    assert obj.watertight and obj.rebuilt == "open"
    mesh = obj.to_trimesh()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert any("open.obj" in r.getMessage() and "rebuilt" in r.getMessage() for r in caplog.records)
    assert _centred(obj)


def test_inside_out_mesh_is_turned_outward(tmp_path):
    box = trimesh.creation.box([0.1, 0.05, 0.03])
    box.invert()
    obj = load_object(_write(box, tmp_path / "inv.ply"), category="cellphone")
    assert obj.to_trimesh().volume > 0


@pytest.mark.parametrize(
    "name, content",
    [
        ("garbage.ply", b"\x00\x01 definitely not a ply file \xff" * 20),
        ("garbage.glb", b"glTF? no" * 50),
        ("garbage.obj", b"hello\nthis is not a mesh\n"),
        ("garbage.off", b"OFF\nnonsense here\n"),
        ("garbage.stl", b"\x13\x37" * 300),
        ("points.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
        ("empty.obj", b""),
        ("empty.stl", b""),
    ],
)
def test_unreadable_or_empty_file_raises_naming_it(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(DdfhoError) as info:
        load_object(path)
    message = str(info.value)
    assert name in message and "\n" not in message


def test_missing_or_unsupported_file(tmp_path):
    with pytest.raises(DdfhoError, match="does not exist"):
        load_object(tmp_path / "nope.obj")
    (tmp_path / "notes.txt").write_text("v 0 0 0")
    with pytest.raises(DdfhoError, match="notes.txt"):
        load_object(tmp_path / "notes.txt")


def test_scan_objects(tmp_path):
    mesh = _unit_mesh()
    (tmp_path / "b" / "deep").mkdir(parents=True)
    (tmp_path / ".hidden").mkdir()
    for rel in ["z.obj", "a.PLY", "b/deep/c.stl", "b/m.glb", ".hidden/x.obj", "b/.y.obj"]:
        _write(mesh, tmp_path / rel)
    (tmp_path / "readme.txt").write_text("not a mesh")
    found = scan_objects(tmp_path)
    assert [p.relative_to(tmp_path).as_posix() for p in found] == ["a.PLY", "b/deep/c.stl", "b/m.glb", "z.obj"]


def test_scan_objects_empty_or_missing_folder(tmp_path):
    with pytest.raises(DdfhoError, match="holds no meshes"):
        scan_objects(tmp_path)
    with pytest.raises(DdfhoError, match="does not exist"):
        scan_objects(tmp_path / "missing")


def test_save_object_round_trip(tmp_path):
    obj = generate("can", 2)
    path = save_object(obj, tmp_path / "out" / "can.ply")
    assert path.exists() and not [p for p in path.parent.iterdir() if p.name.startswith(".")]
    back = load_object(path, category="can")
    np.testing.assert_allclose(back.vertices, obj.vertices, atol=1e-6)  # metres and centred: kept
    assert np.array_equal(back.faces, obj.faces) and back.watertight
