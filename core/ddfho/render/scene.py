"""Build the Blender scene of one sample from a factory-empty state.

:func:`build_scene` resets Blender (``read_factory_settings(use_empty=True)``) and
adds, from numpy data only:

* the hand and the object as smooth-shaded meshes, vertices in the **world** frame
  (metres), each in its own collection (so a view layer can exclude the hand) and
  with ``pass_index`` :data:`HAND` / :data:`OBJECT` (the Object Index pass);
* the camera from OpenCV ``K`` and world->camera ``(R, t)`` through
  :mod:`ddfho.geometry.blender_camera` (the one Blender <-> OpenCV conversion).
  ObMan's setting is ``R = I, t = 0``: the world frame is the OpenCV camera frame;
* the lights, world (ambient light + background) and materials of an
  :class:`~ddfho.render.appearance.Appearance`.

The background is a world shader seen by camera rays only (``Light Path: Is Camera
Ray``), mapped with the *Window* texture coordinate so that it fills the frame like
a backdrop. It is not geometry: it occludes nothing and never reaches the Object
Index or Depth passes.  bpy is imported inside the functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.geometry.blender_camera import blender_from_intrinsics, blender_matrix_world_from_opencv
from ddfho.render.appearance import (
    Appearance,
    BackgroundSpec,
    LightSpec,
    ObjectMaterialSpec,
    SkinSpec,
    TextureSpec,
    sample_appearance,
)

__all__ = [
    "BACKGROUND", "HAND", "OBJECT", "HAND_COLLECTION", "OBJECT_COLLECTION", "BuiltScene",
    "Appearance", "sample_appearance", "as_mesh", "check_camera", "build_scene", "reset_blender",
]

#: Segmentation labels (also the objects' ``pass_index``).
BACKGROUND, HAND, OBJECT = 0, 1, 2
HAND_COLLECTION, OBJECT_COLLECTION = "ddfho_hand", "ddfho_object"
CLIP_START, CLIP_END = 0.01, 100.0  # metres


@dataclass
class BuiltScene:
    """Handles to what :func:`build_scene` made (valid until the next reset)."""

    scene: object
    camera: object
    hand: object
    object: object
    lights: list
    width: int
    height: int
    subject_center: np.ndarray  # (3,) world frame, centre of the meshes' bounding box


# --------------------------------------------------------------------------- inputs

def as_mesh(mesh, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, faces (F, 3) int32)`` from a ``(vertices, faces)`` pair
    or anything with ``.vertices`` and ``.faces`` (trimesh); torch tensors are accepted."""
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        v, f = mesh.vertices, mesh.faces
    else:
        try:
            v, f = mesh
        except (TypeError, ValueError):
            raise DdfhoError(f"{name} must be (vertices, faces) or a mesh with .vertices/.faces") from None

    def arr(x, dtype):
        if hasattr(x, "detach"):
            x = x.detach().cpu().numpy()
        return np.asarray(x, dtype=dtype)

    try:
        v = arr(v, np.float64)
        f = arr(f, np.int64)
    except (TypeError, ValueError) as exc:
        raise DdfhoError(f"{name} vertices/faces are not numeric ({exc}); pass numpy arrays") from None
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise DdfhoError(f"{name} vertices have shape {v.shape}, expected (V, 3) with V >= 3")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 1:
        raise DdfhoError(f"{name} faces have shape {f.shape}, expected (F, 3) triangles")
    if not np.isfinite(v).all():
        raise DdfhoError(f"{name} vertices contain NaN or infinite values; fix the mesh")
    if f.min() < 0 or f.max() >= len(v):
        raise DdfhoError(f"{name} faces index vertices outside 0..{len(v) - 1}; fix the mesh")
    return v, f.astype(np.int32)


def check_camera(K, width, height, R=None, t=None):
    """Validate and return ``(K (3,3), width, height, R (3,3), t (3,))`` or raise DdfhoError."""
    for nm, x in (("width", width), ("height", height)):
        if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x <= 0:
            raise DdfhoError(f"{nm} = {x!r} must be a positive integer number of pixels")
    try:
        K = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        raise DdfhoError("K is not numeric; pass a (3, 3) intrinsic matrix") from None
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise DdfhoError(f"K must be a finite (3, 3) matrix, got shape {K.shape}; pass OpenCV intrinsics")
    R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
    t = np.zeros(3) if t is None else np.asarray(t, dtype=np.float64).reshape(-1)
    blender_from_intrinsics(K, int(width), int(height))  # raises DdfhoError on fx != fy, skew, ...
    blender_matrix_world_from_opencv(R, t)  # raises DdfhoError on a non-rotation R
    return K, int(width), int(height), R, t


# --------------------------------------------------------------------------- bpy helpers

def reset_blender():
    """Factory-empty Blender state (no scene objects, factory preferences)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)


def _new_mesh_object(bpy, name: str, verts: np.ndarray, faces: np.ndarray, collection, pass_index: int):
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    me.loops.add(faces.size)
    me.loops.foreach_set("vertex_index", faces.ravel())
    me.polygons.add(len(faces))
    me.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    me.update()
    me.validate(clean_customdata=False)
    me.shade_smooth()
    obj = bpy.data.objects.new(name, me)
    collection.objects.link(obj)
    obj.pass_index = pass_index
    return obj


def ensure_nodes(idblock):
    """Make sure a material/world has its node tree (always there in Blender 5.0, where
    ``use_nodes`` is deprecated; older versions need it switched on)."""
    if getattr(idblock, "node_tree", None) is None:
        idblock.use_nodes = True
    return idblock.node_tree



def _socket(node, *names):
    """The first input socket of ``node`` among ``names`` (socket names differ between versions)."""
    for n in names:
        if n in node.inputs:
            return node.inputs[n]
    raise KeyError(f"{node.bl_idname} has none of the inputs {names}")


def _set_input(node, value, *names):
    try:
        _socket(node, *names).default_value = value
    except KeyError:
        pass  # an optional input this Blender does not have


def _ramp(nodes, color_a, color_b, lo=0.0, hi=1.0):
    ramp = nodes.new("ShaderNodeValToRGB")
    e = ramp.color_ramp.elements
    e[0].position, e[0].color = lo, (*color_a, 1.0)
    e[1].position, e[1].color = hi, (*color_b, 1.0)
    return ramp


def _texture_node(nodes, spec: TextureSpec):
    """A procedural texture node and its scalar output socket (roughly 0..1)."""
    if spec.kind == "noise":
        n = nodes.new("ShaderNodeTexNoise")
        _set_input(n, spec.detail, "Detail")
        _set_input(n, spec.distortion, "Distortion")
        out = n.outputs["Fac"]
    elif spec.kind == "voronoi":
        n = nodes.new("ShaderNodeTexVoronoi")
        _set_input(n, min(1.0, spec.distortion / 3.0), "Randomness")
        out = n.outputs["Distance"]
    elif spec.kind == "wave":
        n = nodes.new("ShaderNodeTexWave")
        _set_input(n, spec.detail, "Detail")
        _set_input(n, spec.distortion * 3.0, "Distortion")
        out = n.outputs["Fac"]
    elif spec.kind == "checker":
        n = nodes.new("ShaderNodeTexChecker")
        out = n.outputs["Fac"]
    else:
        raise DdfhoError(f"unknown texture kind {spec.kind!r}; use one of noise, voronoi, wave, checker")
    _set_input(n, spec.scale, "Scale")
    return n, out


def _skin_material(bpy, skin: SkinSpec):
    mat = bpy.data.materials.new("ddfho_skin")
    ensure_nodes(mat)
    nt = mat.node_tree
    nodes, links = nt.nodes, nt.links
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    base = np.array(skin.color)
    patch = base * np.array([1.0 - 0.6 * skin.variation, 1.0 - 1.2 * skin.variation, 1.0 - 1.2 * skin.variation])
    coord = nodes.new("ShaderNodeTexCoord")
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = skin.variation_scale
    _set_input(noise, 2.0, "Detail")
    ramp = _ramp(nodes, tuple(base), tuple(np.clip(patch, 0, 1)), 0.35, 0.75)
    links.new(coord.outputs["Object"], noise.inputs["Vector"])
    links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    # Random walk: at 16 samples Christensen-Burley is ~40 % faster but leaves coloured
    # speckle on light skin; random walk with a moderate weight and per-channel radii
    # not too far apart is about as smooth as Burley at 32 samples.
    bsdf.subsurface_method = "RANDOM_WALK"
    _set_input(bsdf, skin.subsurface_weight, "Subsurface Weight", "Subsurface")
    _set_input(bsdf, skin.subsurface_radius, "Subsurface Radius")
    _set_input(bsdf, skin.subsurface_scale, "Subsurface Scale")
    _set_input(bsdf, skin.roughness, "Roughness")
    _set_input(bsdf, skin.specular, "Specular IOR Level", "Specular")
    _set_input(bsdf, 1.4, "IOR")
    _set_input(bsdf, 0.0, "Metallic")
    return mat


def _object_material(bpy, spec: ObjectMaterialSpec):
    mat = bpy.data.materials.new("ddfho_object")
    ensure_nodes(mat)
    nt = mat.node_tree
    nodes, links = nt.nodes, nt.links
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    if spec.texture is None:
        bsdf.inputs["Base Color"].default_value = (*spec.color, 1.0)
    else:
        coord = nodes.new("ShaderNodeTexCoord")
        tex, out = _texture_node(nodes, spec.texture)
        ramp = _ramp(nodes, spec.color, spec.texture.color, 0.3, 0.7)
        links.new(coord.outputs["Generated"], tex.inputs["Vector"])
        links.new(out, ramp.inputs["Fac"])
        links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    _set_input(bsdf, spec.roughness, "Roughness")
    _set_input(bsdf, spec.metallic, "Metallic")
    return mat


def _background_mapping(bg: BackgroundSpec, width: int, height: int) -> tuple[tuple, tuple]:
    """Mapping-node (scale, location) taking window coordinates (0..1 across the frame,
    origin bottom-left) to image UVs: cover the frame keeping the image's aspect."""
    iw, ih = bg.image_size
    frame_aspect, image_aspect = width / height, iw / ih
    fu = min(1.0, frame_aspect / image_aspect) / bg.zoom  # visible fraction of the image, u
    fv = min(1.0, image_aspect / frame_aspect) / bg.zoom
    cu = 0.5 + bg.offset[0] * (1.0 - fu) / 2.0
    cv = 0.5 + bg.offset[1] * (1.0 - fv) / 2.0
    su = -fu if bg.flip else fu
    return (su, fv, 1.0), (cu - 0.5 * su, cv - 0.5 * fv, 0.0)


def _world(bpy, bg: BackgroundSpec, width: int, height: int):
    world = bpy.data.worlds.new("ddfho_world")
    ensure_nodes(world)
    # The light from the world is uniform (ambient), so Cycles' world importance map
    # buys nothing; building it costs ~0.5 s per render for a textured world.
    world.cycles.sampling_method = "NONE"
    nt = world.node_tree
    nodes, links = nt.nodes, nt.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputWorld")
    ambient = nodes.new("ShaderNodeBackground")
    ambient.inputs["Color"].default_value = (*bg.ambient_color, 1.0)
    ambient.inputs["Strength"].default_value = bg.ambient_strength
    seen = nodes.new("ShaderNodeBackground")  # what camera rays see, at strength 1 (Standard view: as is)
    seen.inputs["Strength"].default_value = 1.0
    coord = nodes.new("ShaderNodeTexCoord")
    mapping = nodes.new("ShaderNodeMapping")
    links.new(coord.outputs["Window"], mapping.inputs["Vector"])
    if bg.kind == "image":
        try:
            image = bpy.data.images.load(bg.path, check_existing=False)
        except RuntimeError as exc:
            raise DdfhoError(f"Blender cannot read background image '{bg.path}' ({exc}); remove or convert it") from None
        if image.size[0] == 0 or image.size[1] == 0:
            raise DdfhoError(f"Blender read background image '{bg.path}' as empty; remove or convert it")
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.extension = "EXTEND"
        tex.interpolation = "Linear"
        scale, loc = _background_mapping(bg, width, height)
        mapping.inputs["Scale"].default_value = scale
        mapping.inputs["Location"].default_value = loc
        links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], seen.inputs["Color"])
    elif bg.kind == "procedural":
        mapping.inputs["Scale"].default_value = (width / height, 1.0, 1.0)  # square pattern cells
        tex, fac = _texture_node(nodes, bg.texture)
        ramp = _ramp(nodes, bg.color, bg.texture.color, 0.3, 0.7)
        links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        links.new(fac, ramp.inputs["Fac"])
        links.new(ramp.outputs["Color"], seen.inputs["Color"])
    else:
        raise DdfhoError(f"unknown background kind {bg.kind!r}; use 'image' or 'procedural'")
    path = nodes.new("ShaderNodeLightPath")
    mix = nodes.new("ShaderNodeMixShader")
    links.new(path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    links.new(ambient.outputs["Background"], mix.inputs[1])
    links.new(seen.outputs["Background"], mix.inputs[2])
    links.new(mix.outputs["Shader"], out.inputs["Surface"])
    return world


def _light(bpy, scene, spec: LightSpec, index: int, center_w: np.ndarray, R: np.ndarray, t: np.ndarray):
    from mathutils import Vector

    if spec.kind not in ("POINT", "AREA"):
        raise DdfhoError(f"unknown light kind {spec.kind!r}; use 'POINT' or 'AREA'")
    data = bpy.data.lights.new(f"ddfho_light{index}", type=spec.kind)
    data.energy = spec.power
    data.color = spec.color
    if spec.kind == "POINT":
        data.shadow_soft_size = spec.size
    else:
        data.shape = "SQUARE"
        data.size = spec.size
    obj = bpy.data.objects.new(f"ddfho_light{index}", data)
    scene.collection.objects.link(obj)
    center_c = R @ center_w + t
    pos_c = center_c + spec.distance * np.asarray(spec.direction, dtype=np.float64)
    pos_w = R.T @ (pos_c - t)
    obj.location = pos_w.tolist()
    obj.rotation_mode = "QUATERNION"
    obj.rotation_quaternion = Vector((center_w - pos_w).tolist()).to_track_quat("-Z", "Y")
    obj.visible_camera = False  # lights are never seen directly
    return obj


# --------------------------------------------------------------------------- public

def build_scene(hand_mesh, object_mesh, K, width: int, height: int, R=None, t=None,
                appearance: Appearance | None = None, reset: bool = True, object_surface=None) -> BuiltScene:
    """Reset Blender and build one sample's scene (Cycles settings are separate:
    :func:`ddfho.render.cycles.configure_cycles`).

    Args:
        hand_mesh, object_mesh: ``(vertices (V, 3), faces (F, 3))`` or trimesh-likes,
            posed, world frame, metres.
        K: (3, 3) OpenCV intrinsics, pixel-centre convention, ``fx == fy``, no skew.
        width, height: image size in pixels.
        R, t: world->camera extrinsics (``x_cam = R x_world + t``); default identity /
            zero, i.e. the meshes are given in the OpenCV camera frame (ObMan).
        appearance: the random look; default: :func:`sample_appearance` of a fresh generator.
        reset: start from ``read_factory_settings(use_empty=True)`` (leave True).
        object_surface: the object file's own texture / vertex colours
            (:class:`ddfho.shapes.surface.ObjectSurface`, aligned with ``object_mesh``'s
            faces) used instead of the procedural object material; None: procedural.
    """
    K, width, height, R, t = check_camera(K, width, height, R, t)
    hv, hf = as_mesh(hand_mesh, "hand_mesh")
    ov, of = as_mesh(object_mesh, "object_mesh")
    if appearance is None:
        appearance = sample_appearance(np.random.default_rng())
    import bpy
    from mathutils import Matrix

    if reset:
        reset_blender()
    scene = bpy.context.scene
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0

    cam_data = bpy.data.cameras.new("ddfho_camera")
    cam_data.type = "PERSP"
    settings = blender_from_intrinsics(K, width, height)
    cam_data.sensor_fit = settings["sensor_fit"]
    cam_data.sensor_width = settings["sensor_width"]
    cam_data.lens = settings["lens"]
    cam_data.shift_x, cam_data.shift_y = settings["shift_x"], settings["shift_y"]
    cam_data.clip_start, cam_data.clip_end = CLIP_START, CLIP_END
    camera = bpy.data.objects.new("ddfho_camera", cam_data)
    scene.collection.objects.link(camera)
    camera.matrix_world = Matrix(blender_matrix_world_from_opencv(R, t).tolist())
    scene.camera = camera

    hand_coll = bpy.data.collections.new(HAND_COLLECTION)
    obj_coll = bpy.data.collections.new(OBJECT_COLLECTION)
    scene.collection.children.link(hand_coll)
    scene.collection.children.link(obj_coll)
    hand = _new_mesh_object(bpy, "ddfho_hand", hv, hf, hand_coll, HAND)
    obj = _new_mesh_object(bpy, "ddfho_object", ov, of, obj_coll, OBJECT)
    hand.data.materials.append(_skin_material(bpy, appearance.skin))
    own = None
    if object_surface is not None:
        from ddfho.render.object_material import object_surface_material

        own = object_surface_material(bpy, obj, object_surface, appearance.object_material, ensure_nodes, _set_input)
    obj.data.materials.append(own or _object_material(bpy, appearance.object_material))

    allv = np.concatenate([hv, ov])
    center = 0.5 * (allv.min(0) + allv.max(0))
    lights = [_light(bpy, scene, spec, i, center, R, t) for i, spec in enumerate(appearance.lights)]
    scene.world = _world(bpy, appearance.background, width, height)
    scene.cycles.seed = int(appearance.cycles_seed)
    bpy.context.view_layer.update()
    return BuiltScene(scene=scene, camera=camera, hand=hand, object=obj, lights=lights,
                      width=width, height=height, subject_center=center)
