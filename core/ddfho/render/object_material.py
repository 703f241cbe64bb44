"""The object's own look in Blender: a user mesh's texture (UV map + image) or its
vertex colours (:class:`ddfho.shapes.surface.ObjectSurface`) on a Principled BSDF,
instead of the procedural object material.  Roughness and metallic still come from
the sample's :class:`~ddfho.render.appearance.ObjectMaterialSpec` (metallic is 0:
a file's colours are an albedo).

bpy is imported by the caller (``build_scene``); nothing here imports it.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

UV_LAYER, COLOR_LAYER = "ddfho_uv", "ddfho_color"


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _image(bpy, rgba: np.ndarray):
    """A Blender image (8-bit sRGB) holding ``rgba`` (H, W, 4) uint8, rows top to bottom."""
    h, w = rgba.shape[:2]
    image = bpy.data.images.new("ddfho_object_texture", width=w, height=h, alpha=True)
    image.colorspace_settings.name = "sRGB"
    # Blender's pixel rows run bottom to top
    image.pixels.foreach_set((np.flipud(rgba).astype(np.float32) / 255.0).ravel())
    image.update()
    return image


def object_surface_material(bpy, obj, surface, spec, ensure_nodes, set_input):
    """Put ``surface`` on the Blender mesh object ``obj`` (its loops are the faces'
    corners in order) and return its material; None when the mesh's polygons no
    longer match the surface's faces (Blender dropped some on validation), in which
    case the caller falls back to the procedural material.

    Args:
        obj: the object built from the same faces ``surface`` is aligned with.
        surface: :class:`ddfho.shapes.surface.ObjectSurface`.
        spec: the sample's :class:`ObjectMaterialSpec` (its roughness is used).
        ensure_nodes, set_input: the scene module's node helpers.
    """
    me = obj.data
    if len(me.polygons) != surface.num_faces or len(me.loops) != 3 * surface.num_faces:
        log.warning("object mesh lost faces in Blender (%d of %d left); its own texture is not used",
                    len(me.polygons), surface.num_faces)
        return None
    mat = bpy.data.materials.new("ddfho_object_own")
    ensure_nodes(mat)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    if surface.kind == "texture":
        uv = me.uv_layers.new(name=UV_LAYER)
        uv.data.foreach_set("uv", surface.corner_uv.astype(np.float32).ravel())
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = _image(bpy, surface.image)
        tex.interpolation = "Linear"
        tex.extension = "REPEAT"
        uvmap = nodes.new("ShaderNodeUVMap")
        uvmap.uv_map = UV_LAYER
        links.new(uvmap.outputs["UV"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        attr = me.color_attributes.new(name=COLOR_LAYER, type="FLOAT_COLOR", domain="CORNER")
        rgba = surface.corner_color.reshape(-1, 4).astype(np.float64)
        rgba[:, :3] = _srgb_to_linear(rgba[:, :3])  # FLOAT_COLOR stores linear values
        attr.data.foreach_set("color", rgba.astype(np.float32).ravel())
        node = nodes.new("ShaderNodeVertexColor")
        node.layer_name = COLOR_LAYER
        links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    set_input(bsdf, spec.roughness, "Roughness")
    set_input(bsdf, 0.0, "Metallic")  # the file gives an albedo; a metal would tint it with reflections
    return mat
