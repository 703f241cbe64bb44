"""Blender/Cycles rendering of ObMan-like samples: the only part of ddfho that uses bpy.

``bpy`` is imported inside the functions that need it, so importing
:mod:`ddfho.render` (for instance to draw an :class:`Appearance`) works without
Blender. Nothing else in ddfho imports this package at import time.

Main entry point: :func:`render_sample` -> :class:`RenderResult` (rgb, segm, depth,
object_full_mask, visible_object_ratio). See ``docs/render.md``.
"""

from ddfho.render.appearance import (
    Appearance,
    BackgroundSpec,
    LightSpec,
    ObjectMaterialSpec,
    SkinSpec,
    TextureSpec,
    list_background_images,
    sample_appearance,
)
from ddfho.render.cycles import configure_cycles, select_device
from ddfho.render.render import RenderResult, render_sample
from ddfho.render.scene import BACKGROUND, HAND, OBJECT, BuiltScene, build_scene, reset_blender

__all__ = [
    "Appearance", "BackgroundSpec", "LightSpec", "ObjectMaterialSpec", "SkinSpec", "TextureSpec",
    "list_background_images", "sample_appearance", "configure_cycles", "select_device",
    "RenderResult", "render_sample", "BACKGROUND", "HAND", "OBJECT", "BuiltScene", "build_scene",
    "reset_blender",
]
