"""A user mesh's own look reaches the Cycles render: OBJ + MTL textures, GLB images and
PLY vertex colours colour the object's pixels; meshes without any get the procedural
material.  Files are written here (no downloads)."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from ddfho.render import render_sample, sample_appearance
from ddfho.shapes import load_object

K64 = np.array([[150.0, 0.0, 31.5], [0.0, 150.0, 31.5], [0.0, 0.0, 1.0]])
GREEN, BLUE, RED = (40, 170, 60), (40, 70, 200), (200, 50, 40)


def _linear(c):
    c = np.asarray(c, dtype=np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _chroma(rgb):
    """(3,) linear-light chromaticity (sums to one): what white light leaves unchanged."""
    lin = _linear(rgb)
    return lin / lin.sum()


def _textured_box_obj(folder, color, open_top=False):
    """A 6 cm cube as an OBJ with UVs, an MTL and a PNG texture: ``color`` with a thin
    dark grid (so the image is a real texture, not a flat colour); ``open_top``: its
    top side missing (a wide opening)."""
    image = np.empty((64, 64, 3), np.uint8)
    image[:] = color
    image[::16] = image[:, ::16] = (20, 20, 20)
    Image.fromarray(image).save(folder / "wood.png")
    (folder / "box.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd wood.png\n")
    box = trimesh.creation.box([0.06, 0.06, 0.06])
    if open_top:
        box = box.subdivide().subdivide()
        box.update_faces(box.face_normals[:, 2] < 0.5)
    lines = ["mtllib box.mtl", "usemtl skin"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in box.vertices]
    lines += ["vt 0.1 0.1", "vt 0.9 0.1", "vt 0.9 0.9"]
    lines += [f"f {a + 1}/1 {b + 1}/2 {c + 1}/3" for a, b, c in box.faces]
    path = folder / "box.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


def _textured_sphere_glb(folder, color):
    sphere = trimesh.creation.uv_sphere(radius=0.035, count=[24, 24])
    uv = np.column_stack([0.5 + 0.4 * sphere.vertices[:, 0] / 0.035, 0.5 + 0.4 * sphere.vertices[:, 2] / 0.035])
    material = trimesh.visual.material.PBRMaterial(
        baseColorTexture=Image.fromarray(np.full((32, 32, 3), color, np.uint8)), baseColorFactor=[255, 255, 255, 255])
    sphere.visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    path = folder / "ball.glb"
    sphere.export(path)
    return path


def _coloured_ply(folder, color):
    box = trimesh.creation.box([0.06, 0.06, 0.06])
    box.visual.vertex_colors = np.tile([*color, 255], (len(box.vertices), 1))
    path = folder / "painted.ply"
    box.export(path)
    return path


def _render_object(obj, posed_hand):
    """Render ``obj`` right of the hand, in front of the camera; (pixels of the object, rgb)."""
    v = obj.vertices @ trimesh.transformations.rotation_matrix(0.5, [1, 1, 0])[:3, :3].T + [0.05, 0.0, 0.45]
    hand_v, hand_f = posed_hand
    app = sample_appearance(np.random.default_rng(3))
    result = render_sample((hand_v + [-0.04, 0, 0], hand_f), (v, obj.faces), K64, 64, 64, appearance=app, samples=8,
                           device="cpu", object_surface=obj.surface)
    mask = result.segm == 2
    assert mask.sum() > 100, "the object should fill a good part of the frame"
    return result.rgb[mask].astype(np.float64), result


@pytest.mark.bpy
@pytest.mark.parametrize("kind", ["obj+mtl", "glb", "ply vertex colours"])
def test_the_files_own_colour_appears_in_the_render(tmp_path, posed_hand, kind):
    make, color, look = {"obj+mtl": (_textured_box_obj, GREEN, "texture"), "glb": (_textured_sphere_glb, BLUE, "texture"),
                         "ply vertex colours": (_coloured_ply, RED, "colors")}[kind]
    obj = load_object(make(tmp_path, color), up="y" if kind == "glb" else "z")
    assert obj.surface is not None and obj.surface.kind == look
    pixels, _ = _render_object(obj, posed_hand)
    seen = _chroma(np.median(pixels, axis=0))
    # lighting (tinted ambient light, highlights, the hand's bounce light) desaturates it a little
    gap = {c: np.abs(seen - _chroma(c)).max() for c in (GREEN, BLUE, RED)}
    assert gap[color] < 0.12 and gap[color] == min(gap.values()), (seen, gap)


@pytest.mark.bpy
def test_a_mesh_without_texture_gets_the_procedural_material(tmp_path, posed_hand):
    path = tmp_path / "plain.ply"
    trimesh.creation.box([0.06, 0.06, 0.06]).export(path)
    obj = load_object(path)
    assert obj.surface is None
    pixels, result = _render_object(obj, posed_hand)
    procedural = result.appearance.object_material.color  # linear; the median pixel follows it, not a texture
    assert np.abs(_chroma(np.median(pixels, axis=0)) - np.asarray(procedural) / np.sum(procedural)).max() < 0.15


def test_texture_survives_the_volumetric_rebuild(tmp_path):
    """An open textured mesh is rebuilt closed; its new faces still show the texture."""
    obj = load_object(_textured_box_obj(tmp_path, GREEN, open_top=True))
    assert obj.rebuilt == "open" and obj.surface is not None
    assert obj.surface.num_faces == len(obj.faces)
    shown = obj.surface.corner_colors().reshape(-1, 3)
    green = np.abs(shown - np.array(GREEN) / 255).max(axis=1) < 0.02
    assert green.mean() > 0.75  # the rest on the texture's dark grid lines
