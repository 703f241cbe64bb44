"""Broken user meshes come out closed, outward-wound and on the original surface
(Chamfer under 1 % of the extent); wide openings as thin shells, thin parts solid;
unusable files are refused with a reason.  The meshes are made in broken_meshes.py."""

import numpy as np
import pytest
import trimesh

from broken_meshes import CASES, chamfer_fraction

from ddfho.errors import DdfhoError
from ddfho.shapes import load_object
from ddfho.shapes.watertight import rebuild_reason, rebuild_watertight


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    """{case: (ObjectMesh, file mesh, reference points)} read back from .ply files."""
    folder = tmp_path_factory.mktemp("broken")
    out = {}
    for name, make in CASES.items():
        mesh, reference = make()
        path = folder / f"{name}.ply"
        mesh.export(path)
        out[name] = (load_object(path), mesh, reference)
    return out


def _in_object_frame(obj, points):
    T = obj.file_to_object
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


@pytest.mark.parametrize("name", list(CASES))
def test_each_broken_mesh_comes_out_closed_and_on_its_surface(loaded, name):
    obj, mesh, reference = loaded[name]
    m = obj.to_trimesh()
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert obj.watertight
    file_mesh = trimesh.Trimesh(_in_object_frame(obj, mesh.vertices), mesh.faces, process=False)
    assert chamfer_fraction(obj.vertices, obj.faces, file_mesh, _in_object_frame(obj, reference)) < 0.01


def test_what_each_case_turns_into(loaded):
    def obj(name):
        return loaded[name][0]

    # rebuilt only where the light repair cannot close it
    assert {n: obj(n).rebuilt for n in CASES} == {
        "open_cylinder": "open", "sphere_with_holes": None, "box_flipped_faces": None, "two_disjoint_parts": None,
        "seams_and_small_holes": None, "single_sheet_bowl": "open", "overlapping_boxes": "overlapping parts"}
    # wide openings stay open, as thin walls: nothing inside the tube or the bowl
    for name, size in (("open_cylinder", 0.12), ("single_sheet_bowl", 0.12)):
        m = obj(name).to_trimesh()
        centre = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.2 * size]])
        assert not m.contains(centre).any()
        assert m.volume < 0.15 * m.convex_hull.volume  # a wall about 1 % of the size thick, not a fill
    # small holes closed: a solid sphere; flipped faces: the box's volume
    assert obj("sphere_with_holes").to_trimesh().volume == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.03)
    assert obj("box_flipped_faces").to_trimesh().volume == pytest.approx(0.12 * 0.06 * 0.04, rel=1e-6)
    two = obj("two_disjoint_parts").to_trimesh()
    assert len(two.split()) == 2
    assert len(obj("seams_and_small_holes").vertices) < len(loaded["seams_and_small_holes"][1].vertices) / 4
    # overlapping boxes: their union (the overlap counted once)
    union = 0.12 * 0.04 * 0.04 + 0.04 * 0.04 * 0.10 - 0.04 * 0.04 * 0.03
    assert obj("overlapping_boxes").to_trimesh().volume == pytest.approx(union, rel=0.02)


def test_small_holes_are_sealed_by_the_rebuild_itself():
    """Without the light repair's hole filling, the flood fill does not get in through
    scattered one-triangle holes: the sphere comes out solid."""
    sphere = trimesh.creation.icosphere(5, radius=0.05)
    keep = np.ones(len(sphere.faces), dtype=bool)
    keep[np.random.default_rng(0).choice(len(keep), 40, replace=False)] = False
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    assert rebuild_reason(holed) == "open"
    closed, info = rebuild_watertight(holed)
    assert closed.is_watertight and closed.volume == pytest.approx(sphere.volume, rel=0.02)
    assert info.sheet_fraction < 0.01


def _mug():
    """A single-sheet cup (open top, closed bottom) with a closed torus handle through its wall."""
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64).subdivide()
    cup = trimesh.Trimesh(cyl.vertices, cyl.faces[cyl.face_normals[:, 2] < 0.5], process=False)
    handle = trimesh.creation.torus(0.02, 0.006, major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.062, 0.0, 0.0])  # through the wall at x = 0.04
    return trimesh.util.concatenate([cup, handle])


def test_mug_handle_stays_solid_and_the_cup_hollow(tmp_path):
    path = tmp_path / "mug.ply"
    _mug().export(path)
    obj = load_object(path)
    assert obj.rebuilt == "open"
    m = obj.to_trimesh()
    handle_core = _in_object_frame(obj, [[0.082, 0.0, 0.0], [0.062, 0.0, 0.02], [0.062, 0.0, -0.02]])
    assert m.contains(handle_core).all()  # the handle's tube is solid
    assert not m.contains(_in_object_frame(obj, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.03]])).any()  # the cup is not filled


def test_thin_knife_blade_stays_solid(tmp_path):
    """A 1.5 mm blade (under two grid cells) on an open-ended handle tube."""
    blade = trimesh.creation.box([0.02, 0.0015, 0.12])
    blade.apply_translation([0.0, 0.0, 0.06])
    tube = trimesh.creation.cylinder(radius=0.01, height=0.08, sections=32)
    tube = trimesh.Trimesh(tube.vertices, tube.faces[np.abs(tube.face_normals[:, 2]) < 0.5], process=False)
    tube.apply_translation([0.0, 0.0, -0.04])
    path = tmp_path / "knife.ply"
    trimesh.util.concatenate([blade, tube]).export(path)
    obj = load_object(path)
    assert obj.rebuilt == "open"
    m = obj.to_trimesh()
    # rays across the blade, at a few heights, enter and leave it: it is there, thin and closed
    starts = _in_object_frame(obj, np.column_stack([np.zeros(5), np.full(5, -0.05), np.linspace(0.02, 0.1, 5)]))
    locs, rays, _ = m.ray.intersects_location(starts, np.tile([0.0, 1.0, 0.0], (5, 1)))
    assert sorted(set(rays.tolist())) == list(range(5))
    for r in range(5):
        ys = np.sort(locs[rays == r][:, 1])
        assert len(ys) == 2 and 0.001 < ys[1] - ys[0] < 0.006  # 1.5 mm plus the shell, closed


def test_unusable_meshes_are_refused_with_what_to_do(tmp_path):
    flat = trimesh.creation.box([0.1, 0.1, 0.01])
    flat.vertices[:, 2] = 0.0
    flat.export(tmp_path / "flat.ply")
    with pytest.raises(DdfhoError, match=r"flat.ply.*flat .*z.*Solidify"):
        load_object(tmp_path / "flat.ply")
    (tmp_path / "degenerate.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    with pytest.raises(DdfhoError, match="degenerate.obj.*degenerate triangles"):
        load_object(tmp_path / "degenerate.obj")


def test_scale_option(tmp_path):
    box = trimesh.creation.box([120.0, 60.0, 40.0])  # millimetres
    box.export(tmp_path / "mm.ply")
    obj = load_object(tmp_path / "mm.ply", scale="mm")
    np.testing.assert_allclose(obj.extents, [0.12, 0.06, 0.04], rtol=1e-9)
    np.testing.assert_allclose(load_object(tmp_path / "mm.ply", scale=0.001).vertices, obj.vertices)
    auto = load_object(tmp_path / "mm.ply", category="knife", rng=0)  # automatic: sized by category
    assert 0.15 <= auto.extents.max() <= 0.30
    with pytest.raises(DdfhoError, match="120 m across.*units"):
        load_object(tmp_path / "mm.ply", scale="m")
    with pytest.raises(DdfhoError, match="neither a number nor a unit"):
        load_object(tmp_path / "mm.ply", scale="furlong")
    with pytest.raises(DdfhoError, match="positive"):
        load_object(tmp_path / "mm.ply", scale=-1.0)
