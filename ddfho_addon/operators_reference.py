"""``ddfho.set_reference``: show the photo behind the camera view and match the camera
to it, so the hand can be posed over the image."""


import math
import os

import bpy
import numpy as np
from bpy.props import FloatProperty, StringProperty
from ddfho.errors import DdfhoError
from ddfho.geometry.blender_camera import blender_from_intrinsics
from ddfho.recon.inputs import read_camera

from .reference_image import panel_image, read_image_size
from .scene_camera import find_camera

CAMERA_NAME = "DDF-HO Camera"


def _reference_image(props, filepath: str):
    """The image data-block to show (loaded from ``filepath`` or the panel's input)."""
    path, img = (bpy.path.abspath(filepath), None) if filepath else panel_image(props)
    if img is not None:
        return img, tuple(img.size)
    size = read_image_size(path)  # checks before any data-block is made
    return bpy.data.images.load(path, check_existing=True), size


def _new_camera(context):
    """A camera at the world origin looking along +Y (Blender's front view)."""
    data = bpy.data.cameras.new(CAMERA_NAME)
    cam = bpy.data.objects.new(CAMERA_NAME, data)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    context.scene.collection.objects.link(cam)
    context.scene.camera = cam
    return cam


class DDFHO_OT_set_reference(bpy.types.Operator):
    """Show the reference image as the camera's background and match the render size (and focal length) to it"""

    bl_idname = "ddfho.set_reference"
    bl_label = "Set Reference"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Image", subtype="FILE_PATH", default="",
                             description="Image file (empty: the panel's reference image)")
    camera_file: StringProperty(name="Camera JSON", subtype="FILE_PATH", default="",
                                description='Intrinsics of the photo: {"K": 3x3} or fx, fy, cx, cy')
    focal_px: FloatProperty(name="Focal (px)", default=0.0, min=0.0,
                            description="Focal length in pixels when no camera file is given (0: keep the lens)")
    opacity: FloatProperty(name="Opacity", default=0.6, min=0.0, max=1.0)

    def execute(self, context):
        scene = context.scene
        props = scene.ddfho
        try:
            cam = find_camera(scene, props.camera) if (props.camera or scene.camera) else None
            img, size = _reference_image(props, self.filepath)
            K = None
            if self.camera_file:
                K = read_camera(bpy.path.abspath(self.camera_file), *size)
            elif self.focal_px > 0:
                K = np.array([[self.focal_px, 0, size[0] / 2 - 0.5], [0, self.focal_px, size[1] / 2 - 0.5], [0, 0, 1]])
            settings = blender_from_intrinsics(K, *size) if K is not None else None
        except DdfhoError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if cam is None:
            cam = _new_camera(context)
        if self.filepath:
            props.image_source, props.image_path = "FILE", self.filepath
        r = scene.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = size[0], size[1], 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        if settings is not None:
            for key, value in settings.items():
                setattr(cam.data, key, value)
        data = cam.data
        bg = next((b for b in data.background_images if b.image == img), None) or data.background_images.new()
        bg.image, bg.alpha, bg.frame_method, bg.display_depth = img, self.opacity, "FIT", "BACK"
        data.show_background_images = True
        self.report({"INFO"}, f"reference {os.path.basename(img.filepath or img.name)}: {size[0]}x{size[1]} px")
        return {"FINISHED"}


def register() -> None:
    bpy.utils.register_class(DDFHO_OT_set_reference)


def unregister() -> None:
    bpy.utils.unregister_class(DDFHO_OT_set_reference)
