"""Render one ObMan-like sample: RGB, hand/object segmentation, depth, full object mask.

Two Cycles renders of the same scene (:func:`render_sample`):

1. **beauty**: ``samples`` path-traced samples, Blackman-Harris pixel filter of width
   1.5 (Blender's default, as ObMan), Standard view transform, saved as an 8-bit PNG
   by Blender and read back -> ``rgb``.
2. **passes**: 1 sample with a Gaussian pixel filter of width 0.01 px, so that each
   pixel's single camera ray goes through its centre (within 0.005 px), a cheap
   override material and no bounces. Two view layers: the main one with the *Depth*
   (Z) and *Object Index* passes, and one with the hand's collection excluded (Object
   Index only). Saved as one multilayer EXR (32-bit float, uncompressed) and read with
   :mod:`ddfho.render.exr`. With one sample per pixel every pixel carries exactly one
   label and one depth (no blending at edges).

Conventions (see ``docs/render.md``): pixel ``(u, v)`` = ``image[v, u]`` with (0, 0)
the centre of the top-left pixel, as ``K`` (``docs/conventions.md``); ``segm`` labels
0 background, 1 hand, 2 object; ``depth`` is the OpenCV z-depth (distance along the
optical axis, metres; Cycles' Z pass is this z for perspective cameras), 0 where the
pixel's ray hits neither mesh.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.render.appearance import Appearance, sample_appearance
from ddfho.render.cycles import configure_cycles
from ddfho.render.exr import read_exr_channels
from ddfho.render.scene import (
    BACKGROUND,
    HAND,
    HAND_COLLECTION,
    OBJECT,
    as_mesh,
    build_scene,
    check_camera,
    ensure_nodes,
    reset_blender,
)


NOHAND_LAYER = "ddfho_nohand"
PASS_FILTER_WIDTH = 0.01  # px, Cycles' minimum


@dataclass
class RenderResult:
    """One rendered sample (H = height, W = width).

    rgb: (H, W, 3) uint8, sRGB (Standard view transform).
    segm: (H, W) uint8: 0 background, 1 hand, 2 object (one label per pixel: the
        surface hit by the ray through the pixel centre).
    depth: (H, W) float32 metres, OpenCV z-depth (along the optical axis, not along the
        ray) of the surface in ``segm``; 0 on background pixels.
    object_full_mask: (H, W) bool, the object's silhouette with the hand absent.
    visible_object_ratio: ``|segm == 2| / |object_full_mask|`` (0 when the object is
        not in view), counted inside the image.
    device: the Cycles device used (``'CPU'``, ``'OPTIX: ...'``).
    seconds: wall time of the whole sample.
    timings: seconds per stage (scene, configure, render_rgb, render_passes, read, reset).
    appearance: the :class:`Appearance` rendered (for the sample's metadata).
    """

    rgb: np.ndarray
    segm: np.ndarray
    depth: np.ndarray
    object_full_mask: np.ndarray
    visible_object_ratio: float
    device: str
    seconds: float
    timings: dict = field(default_factory=dict)
    appearance: Appearance | None = None


def _image_settings_png(scene):
    s = scene.render.image_settings
    s.media_type = "IMAGE"
    s.file_format = "PNG"
    s.color_mode = "RGB"
    s.color_depth = "8"
    s.compression = 0
    s.color_management = "FOLLOW_SCENE"


def _image_settings_multilayer_exr(scene):
    s = scene.render.image_settings
    s.media_type = "MULTI_LAYER_IMAGE"
    s.file_format = "OPEN_EXR_MULTILAYER"
    s.color_depth = "32"
    s.exr_codec = "NONE"


def _render_to(bpy, scene, path: Path):
    bpy.ops.render.render(write_still=False)
    result = bpy.data.images.get("Render Result")
    if result is None:
        raise DdfhoError("Cycles produced no render result; check Blender's log above")
    result.save_render(filepath=str(path), scene=scene)
    if not path.is_file():
        raise DdfhoError(f"Blender did not write '{path}'; check the disk and Blender's log")


def _render_rgb(bpy, scene, tmp: Path) -> np.ndarray:
    from PIL import Image

    _image_settings_png(scene)
    path = tmp / "rgb.png"
    _render_to(bpy, scene, path)
    with Image.open(path) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    return rgb


def _passes_material(bpy):
    """A black emission material: the passes render needs hits, not shading."""
    mat = bpy.data.materials.new("ddfho_passes")
    ensure_nodes(mat)
    nodes = mat.node_tree.nodes
    nodes.clear()
    emit = nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 0.0
    out = nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


def _setup_passes(bpy, scene):
    c = scene.cycles
    c.samples = 1
    c.use_denoising = False
    c.pixel_filter_type = "GAUSSIAN"
    c.filter_width = PASS_FILTER_WIDTH
    c.max_bounces = 0
    mat = _passes_material(bpy)
    main = bpy.context.view_layer
    main.use_pass_z = True
    main.use_pass_object_index = True
    main.material_override = mat
    nohand = scene.view_layers.new(NOHAND_LAYER)
    nohand.use_pass_combined = True
    nohand.use_pass_z = False
    nohand.use_pass_object_index = True
    nohand.material_override = mat
    nohand.layer_collection.children[HAND_COLLECTION].exclude = True
    return main.name, nohand.name


def _channel(channels: dict, layer: str, passes: tuple[str, ...]) -> np.ndarray:
    for p in passes:
        for key, value in channels.items():
            if key.startswith(f"{layer}.{p}."):
                return value
    raise DdfhoError(f"render pass {passes[0]!r} of view layer {layer!r} missing from the EXR "
                     f"(has {sorted(channels)}); this Blender version names passes differently")


def _labels(index: np.ndarray) -> np.ndarray:
    idx = np.rint(index).astype(np.int64)
    segm = np.full(idx.shape, BACKGROUND, dtype=np.uint8)
    segm[idx == HAND] = HAND
    segm[idx == OBJECT] = OBJECT
    return segm


def render_sample(hand_mesh, object_mesh, K, width: int, height: int, R=None, t=None,
                  appearance: Appearance | None = None, samples: int = 16, device: str = "auto",
                  denoise: bool = False, rng: np.random.Generator | None = None,
                  keep_scene: bool = False, object_surface=None) -> RenderResult:
    """Render rgb, segmentation, depth and the full object mask of one sample.

    Args:
        hand_mesh, object_mesh: ``(vertices (V, 3), faces (F, 3))`` or trimesh-likes,
            posed, world frame, metres.
        K: (3, 3) OpenCV intrinsics (pixel-centre convention, ``fx == fy``, no skew).
        width, height: image size, pixels.
        R, t: world->camera (``x_cam = R x_world + t``); default identity / zero (the
            meshes are in the OpenCV camera frame, as ObMan).
        appearance: the sample's look; default :func:`sample_appearance` of ``rng``
            (a fresh unseeded generator when ``rng`` is None too).
        samples, device, denoise: see :func:`ddfho.render.cycles.configure_cycles`.
        keep_scene: leave the built scene in Blender (for inspection); by default
            Blender is reset to factory-empty afterwards, also on errors.
        object_surface: the object file's own look (see :func:`build_scene`); None:
            the appearance's procedural object material.

    Returns:
        :class:`RenderResult`.
    """
    t_start = time.perf_counter()
    check_camera(K, width, height, R, t)
    hand_mesh, object_mesh = as_mesh(hand_mesh, "hand_mesh"), as_mesh(object_mesh, "object_mesh")
    if appearance is None:
        appearance = sample_appearance(rng if rng is not None else np.random.default_rng())
    import bpy

    timings: dict[str, float] = {}

    def lap(name, t0):
        now = time.perf_counter()
        timings[name] = now - t0
        return now

    try:
        t0 = time.perf_counter()
        built = build_scene(hand_mesh, object_mesh, K, width, height, R, t, appearance,
                            object_surface=object_surface)
        scene = built.scene
        t0 = lap("scene", t0)
        used = configure_cycles(scene, samples=samples, device=device, denoise=denoise)
        t0 = lap("configure", t0)
        with tempfile.TemporaryDirectory(prefix="ddfho-render-") as tmpdir:
            tmp = Path(tmpdir)
            rgb = _render_rgb(bpy, scene, tmp)
            t0 = lap("render_rgb", t0)
            main, nohand = _setup_passes(bpy, scene)
            _image_settings_multilayer_exr(scene)
            exr = tmp / "passes.exr"
            _render_to(bpy, scene, exr)
            t0 = lap("render_passes", t0)
            channels = read_exr_channels(exr)
        index = _channel(channels, main, ("Object Index", "IndexOB"))
        z = _channel(channels, main, ("Depth", "Z"))
        index_nohand = _channel(channels, nohand, ("Object Index", "IndexOB"))
        if index.shape != (height, width):
            raise DdfhoError(f"passes came back {index.shape[::-1]} px, expected {width}x{height}")
        segm = _labels(index)
        depth = np.where(segm != BACKGROUND, z, 0.0).astype(np.float32)
        full = _labels(index_nohand) == OBJECT
        n_full = int(full.sum())
        ratio = float(min(1.0, (segm == OBJECT).sum() / n_full)) if n_full else 0.0
        t0 = lap("read", t0)
    finally:
        if not keep_scene:
            t_reset = time.perf_counter()
            reset_blender()
            timings["reset"] = time.perf_counter() - t_reset
    seconds = time.perf_counter() - t_start
    timings["total"] = seconds
    return RenderResult(rgb=rgb, segm=segm, depth=depth, object_full_mask=full, visible_object_ratio=ratio,
                        device=used, seconds=seconds, timings=timings, appearance=appearance)
