"""Blender <-> OpenCV camera conversion, checked against a real Blender camera (bpy)."""

import math

import numpy as np
import pytest
import torch

from ddfho.errors import DdfhoError
from ddfho.geometry import (
    blender_from_intrinsics,
    blender_matrix_world_from_opencv,
    intrinsics_from_blender,
    opencv_from_blender_matrix_world,
    project,
    world_to_camera,
)


def test_known_camera_at_origin():
    """A Blender camera with identity matrix_world looks down -Z: OpenCV R = diag(1, -1, -1)."""
    R, t = opencv_from_blender_matrix_world(np.eye(4))
    assert np.allclose(R, np.diag([1.0, -1.0, -1.0])) and np.allclose(t, 0)
    # ObMan-like: 256x256, fx = 480, principal point centred
    K = intrinsics_from_blender(480 * 36 / 256, 36, 36, "AUTO", 0, 0, 256, 256)
    assert np.allclose(K, [[480, 0, 127.5], [0, 480, 127.5], [0, 0, 1]])


def test_pure_conversions_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        t = rng.normal(size=3)
        M = blender_matrix_world_from_opencv(q, t)
        M_scaled = M @ np.diag([2.0, 0.5, 3.0, 1.0])  # object scale is stripped
        R2, t2 = opencv_from_blender_matrix_world(M_scaled)
        assert np.allclose(R2, q) and np.allclose(t2, t)
    for W, H in ((320, 240), (240, 320)):
        K = np.array([[410.0, 0, 150.2], [0, 410.0, 130.7], [0, 0, 1]])
        d = blender_from_intrinsics(K, W, H)
        K2 = intrinsics_from_blender(d["lens"], d["sensor_width"], 1.0, d["sensor_fit"], d["shift_x"], d["shift_y"], W, H)
        assert np.allclose(K2, K)


def test_conversion_errors():
    with pytest.raises(DdfhoError, match="fx"):
        blender_from_intrinsics(np.array([[400.0, 0, 1], [0, 410, 1], [0, 0, 1]]), 10, 10)
    with pytest.raises(DdfhoError, match="sensor_fit"):
        intrinsics_from_blender(50, 36, 24, "WIDE", 0, 0, 10, 10)
    with pytest.raises(DdfhoError, match="shape"):
        opencv_from_blender_matrix_world(np.eye(3))
    with pytest.raises(DdfhoError, match="NaN"):
        opencv_from_blender_matrix_world(np.full((4, 4), np.nan))
    with pytest.raises(DdfhoError, match="rotation"):
        blender_matrix_world_from_opencv(2 * np.eye(3), np.zeros(3))


# (res_x, res_y, percent, sensor_fit, sensor_w, sensor_h, pixel_aspect_x, pixel_aspect_y)
CASES = [
    (320, 240, 100, "AUTO", 36.0, 24.0, 1.0, 1.0),
    (240, 320, 100, "AUTO", 32.0, 11.0, 1.0, 1.0),  # portrait: sensor_width spans the height
    (240, 320, 100, "HORIZONTAL", 30.0, 20.0, 1.0, 1.0),
    (320, 240, 100, "VERTICAL", 36.0, 20.0, 1.0, 1.0),
    (321, 199, 50, "AUTO", 36.0, 24.0, 1.0, 1.0),
    (320, 240, 100, "AUTO", 36.0, 24.0, 1.0, 1.4),  # non-square pixels
    (200, 260, 100, "VERTICAL", 36.0, 24.0, 1.3, 1.0),
]


def _blender_setup(bpy, case):
    from mathutils import Euler

    res_x, res_y, pct, fit, sw, sh, ax, ay = case
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    data = bpy.data.cameras.new("cam")
    obj = bpy.data.objects.new("cam", data)
    scene.collection.objects.link(obj)
    scene.camera = obj
    obj.location = (0.7, -2.1, 1.3)
    obj.rotation_euler = Euler((math.radians(70), math.radians(-10), math.radians(25)), "XYZ")
    obj.scale = (1.5, 0.8, 2.0)
    data.type = "PERSP"
    data.lens = 42.0
    data.sensor_width, data.sensor_height, data.sensor_fit = sw, sh, fit
    data.shift_x, data.shift_y = 0.07, -0.11
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = res_x, res_y, pct
    r.pixel_aspect_x, r.pixel_aspect_y = ax, ay
    bpy.context.view_layer.update()
    return scene, obj


def _blender_pixels(scene, obj, points, W, H):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    out = []
    for p in points:
        c = world_to_camera_view(scene, obj, Vector(p.tolist()))
        out.append((c.x * W - 0.5, (1.0 - c.y) * H - 0.5, c.z))
    return np.array(out)


def _ours(scene, obj):
    data, r = obj.data, scene.render
    K = intrinsics_from_blender(
        data.lens, data.sensor_width, data.sensor_height, data.sensor_fit, data.shift_x, data.shift_y,
        r.resolution_x, r.resolution_y, r.resolution_percentage, r.pixel_aspect_x, r.pixel_aspect_y,
    )
    R, t = opencv_from_blender_matrix_world(np.array(obj.matrix_world))
    return K, R, t


def _project(K, R, t, points):
    K, R, t, p = (torch.as_tensor(a, dtype=torch.float64) for a in (K, R, t, points))
    uv, z = project(world_to_camera(p, R, t), K, return_depth=True)
    return np.concatenate([uv.numpy(), z.numpy()[:, None]], 1)


def _points_in_front(obj, n, seed):
    rng = np.random.default_rng(seed)
    M = np.array(obj.matrix_world.normalized())
    # Blender camera-local points: looking down -Z, spread across (and beyond) the frame
    local = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), -rng.uniform(0.3, 6.0, n)], 1)
    local[:, :2] *= -local[:, 2:3] * 0.8
    return local @ M[:3, :3].T + M[:3, 3]


@pytest.mark.bpy
@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}x{c[1]}-{c[2]}%-{c[3]}-asp{c[6]}:{c[7]}" for c in CASES])
def test_projection_matches_blender(case):
    import bpy
    scene, obj = _blender_setup(bpy, case)
    W = case[0] * case[2] // 100
    H = case[1] * case[2] // 100
    pts = _points_in_front(obj, 200, seed=sum(map(int, case[:3])))
    K, R, t = _ours(scene, obj)
    if case[2] != 100:
        # Blender renders res * percent // 100 pixels (here 160x99): the same image as
        # that resolution at 100 %. world_to_camera_view uses the unrounded aspect, so
        # take the reference at the rendered resolution (checked against Cycles below).
        scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = W, H, 100
        bpy.context.view_layer.update()
        K100, _, _ = _ours(scene, obj)
        assert np.allclose(K100, K)
    ref = _blender_pixels(scene, obj, pts, W, H)
    mine = _project(K, R, t, pts)
    assert np.abs(mine[:, :2] - ref[:, :2]).max() < 1e-3
    assert np.allclose(mine[:, 2], ref[:, 2], atol=1e-6)  # depth along the optical axis

    # Write our OpenCV camera back into Blender (square pixels only) and re-check.
    if case[6] != case[7]:
        return
    M = blender_matrix_world_from_opencv(R, t)
    settings = blender_from_intrinsics(K, W, H)
    from mathutils import Matrix

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    data = bpy.data.cameras.new("cam2")
    obj2 = bpy.data.objects.new("cam2", data)
    scene.collection.objects.link(obj2)
    obj2.matrix_world = Matrix(M.tolist())
    data.lens = settings["lens"]
    data.sensor_width = settings["sensor_width"]
    data.sensor_height = 7.0  # unused with AUTO
    data.sensor_fit = settings["sensor_fit"]
    data.shift_x, data.shift_y = settings["shift_x"], settings["shift_y"]
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    ref2 = _blender_pixels(scene, obj2, pts, W, H)
    assert np.abs(ref2[:, :2] - ref[:, :2]).max() < 1e-3
    assert np.allclose(ref2[:, 2], ref[:, 2], atol=1e-6)
    K2, R2, t2 = _ours(scene, obj2)
    assert np.allclose(K2, K, atol=1e-6) and np.allclose(R2, R, atol=1e-9) and np.allclose(t2, t, atol=1e-9)


@pytest.mark.bpy
def test_pixel_centres_match_a_cycles_render():
    """Rendering and K agree on where pixel centres are: the centroid of a rendered
    fronto-parallel emissive square is the projection of its centre (< 0.02 px)."""
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    obj = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(obj)
    scene.camera = obj
    obj.data.lens, obj.data.shift_x, obj.data.shift_y = 30.0, 0.06, -0.04
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = 90, 64, 100
    center = (0.41, 0.37, -4.0)  # off-centre, up and right
    bpy.ops.mesh.primitive_plane_add(size=0.6, location=center)
    mat = bpy.data.materials.new("emit")
    nodes = mat.node_tree.nodes
    nodes.clear()
    emit, out = nodes.new("ShaderNodeEmission"), nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(emit.outputs[0], out.inputs[0])
    bpy.context.object.data.materials.append(mat)
    r.engine = "CYCLES"
    scene.cycles.samples = 64
    scene.cycles.use_denoising = False
    scene.cycles.device = "CPU"
    bpy.context.view_layer.update()
    bpy.ops.render.render()
    result = bpy.data.images["Render Result"]
    import tempfile, os

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "r.exr")
        r.image_settings.file_format = "OPEN_EXR"
        result.save_render(filepath=path)
        img = bpy.data.images.load(path)
        W, H = img.size
        px = np.array(img.pixels[:]).reshape(H, W, 4)[::-1, :, 0]  # row 0 = top
        bpy.data.images.remove(img)
    px = np.clip(px - np.median(px), 0, None)
    v, u = np.mgrid[0:H, 0:W]
    centroid = np.array([(px * u).sum(), (px * v).sum()]) / px.sum()
    K, R, t = _ours(scene, obj)
    mine = _project(K, R, t, np.array([center]))[0, :2]
    assert (W, H) == (90, 64)
    assert np.abs(centroid - mine).max() < 0.02
