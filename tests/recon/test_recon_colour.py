"""Vertex colours from the photo (ddfho.recon.colour) on a synthetic scene with a known
answer, and how they reach files and Blender."""

import numpy as np
import pytest
import trimesh

from ddfho.recon.colour import UNSEEN_GREY, vertex_colours

K = np.array([[300.0, 0.0, 79.5], [0.0, 300.0, 59.5], [0.0, 0.0, 1.0]])
W, H = 160, 120


def _box_scene():
    """A 6 cm cube 50 cm in front of the camera, its camera-facing face (-z) seen; a
    photo whose left half is red and right half green, a blue square in the middle."""
    box = trimesh.creation.box((0.06, 0.06, 0.06))
    box = box.subdivide().subdivide().subdivide().subdivide()
    box.apply_translation([0.0, 0.0, 0.5])
    photo = np.zeros((H, W, 3), dtype=np.uint8)
    photo[:, : W // 2] = (220, 30, 30)
    photo[:, W // 2:] = (30, 200, 40)
    photo[50:70, 70:90] = (20, 40, 230)
    return box, photo


def _colours(box, photo, occluders=()):
    normals = np.asarray(box.vertex_normals)
    return vertex_colours(box.vertices, box.faces, normals, photo, K, occluders=occluders)


def test_the_seen_face_takes_the_photo_s_colours_where_they_project():
    box, photo = _box_scene()
    c = _colours(box, photo)
    v = box.vertices
    front = np.isclose(v[:, 2], 0.47)  # the face towards the camera
    inner = front & (np.abs(v[:, 0]) < 0.025) & (np.abs(v[:, 1]) < 0.025)
    u = K[0, 0] * v[:, 0] / v[:, 2] + K[0, 2]
    row = K[1, 1] * v[:, 1] / v[:, 2] + K[1, 2]
    red = inner & (u < 68)
    green = inner & (u > 92)
    blue = inner & (u > 71) & (u < 88) & (row > 51) & (row < 68)
    assert red.sum() > 10 and green.sum() > 10 and blue.sum() > 3
    assert np.all(c[red, :3] == (220, 30, 30))
    assert np.all(c[green, :3] == (30, 200, 40))
    assert np.all(c[blue, :3] == (20, 40, 230))
    assert np.all(c[:, 3] == 255)


def test_the_unseen_side_takes_the_nearest_seen_colour():
    box, photo = _box_scene()
    c = _colours(box, photo)
    v = box.vertices
    back = np.nonzero(np.isclose(v[:, 2], 0.53))[0]  # the face turned away from the camera
    front = np.nonzero(np.isclose(v[:, 2], 0.47))[0]
    # the side faces are seen edge-on (not painted); each back vertex takes the colour of
    # the seen vertex nearest to it: the front vertex straight ahead of it
    key = {tuple(np.round(v[i, :2], 6)): i for i in front}
    ahead = np.array([key[tuple(np.round(v[i, :2], 6))] for i in back])
    assert np.array_equal(c[back], c[ahead])
    colours = {tuple(x) for x in c[back, :3]}
    assert (220, 30, 30) in colours and (30, 200, 40) in colours and tuple(UNSEEN_GREY[:3]) not in colours


def test_the_hand_hides_what_it_covers():
    box, photo = _box_scene()
    # a "finger" plate between the camera and the left half of the seen face
    finger = trimesh.creation.box((0.03, 0.08, 0.005))
    finger.apply_translation([-0.018, 0.0, 0.45])
    photo[:, : W // 2] = (250, 200, 170)  # what the photo shows there is skin
    c = _colours(box, photo, occluders=[(finger.vertices, finger.faces)])
    v = box.vertices
    hidden = np.isclose(v[:, 2], 0.47) & (v[:, 0] < -0.008) & (v[:, 0] > -0.028) & (np.abs(v[:, 1]) < 0.03)
    assert hidden.sum() > 10
    assert not np.any(np.all(c[hidden, :3] == (250, 200, 170), axis=1))  # never skin-coloured
    # without the hand mesh the same vertices would be painted with skin
    plain = _colours(box, photo)
    assert np.all(plain[hidden, :3] == (250, 200, 170))


def test_nothing_seen_is_grey_and_a_bad_photo_is_refused():
    box, photo = _box_scene()
    box.apply_translation([0.0, 0.0, -1.0])  # behind the camera
    c = _colours(box, photo)
    assert np.all(c == UNSEEN_GREY)
    from ddfho.errors import DdfhoError

    with pytest.raises(DdfhoError, match="RGB photo"):
        vertex_colours(box.vertices, box.faces, box.vertex_normals, photo[..., 0], K)


@pytest.mark.parametrize("suffix", ["ply", "glb"])
def test_colours_are_written_into_ply_and_glb(tmp_path, suffix):
    from ddfho.io_utils import write_mesh

    box, photo = _box_scene()
    c = _colours(box, photo)
    path = write_mesh(tmp_path / f"box.{suffix}", box.vertices, box.faces, colours=c)
    back = trimesh.load(path, force="mesh", process=False)
    assert back.visual.kind == "vertex"
    got = np.asarray(back.visual.vertex_colors)
    # glb may reorder nothing but may merge nothing either: compare per position
    order = np.lexsort(back.vertices.T), np.lexsort(box.vertices.T)
    assert np.array_equal(got[order[0]], c[order[1]])


@pytest.mark.bpy
def test_blender_shows_the_colours_through_a_material():
    import bpy

    from ddfho_addon.operators_reconstruct import COLOUR_MATERIAL_NAME, show_vertex_colours

    bpy.ops.wm.read_factory_settings(use_empty=True)
    box, photo = _box_scene()
    c = _colours(box, photo)
    mesh = bpy.data.meshes.new("box")
    mesh.from_pydata(box.vertices.tolist(), [], box.faces.tolist())
    obj = bpy.data.objects.new("box", mesh)
    bpy.context.scene.collection.objects.link(obj)
    show_vertex_colours(obj, c)
    attr = mesh.color_attributes["Col"]
    got = np.zeros(len(box.vertices) * 4, dtype=np.float32)
    attr.data.foreach_get("color_srgb", got)
    assert np.allclose(got.reshape(-1, 4)[:, :3] * 255.0, c[:, :3], atol=0.6)
    mat = mesh.materials[0]
    assert mat.name == COLOUR_MATERIAL_NAME
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    link = bsdf.inputs["Base Color"].links[0]
    assert link.from_node.bl_idname == "ShaderNodeVertexColor" and link.from_node.layer_name == "Col"
