"""The scene camera as ddfho sees it: OpenCV intrinsics K for an image size, and the
camera's pose.  All conversions go through :mod:`ddfho.geometry.blender_camera`."""

from __future__ import annotations

import numpy as np
from ddfho.errors import DdfhoError
from ddfho.geometry.blender_camera import blender_resolution, intrinsics_from_blender


def find_camera(scene, explicit=None):
    """The camera object to use: ``explicit`` if given, else the scene camera.

    Raises:
        DdfhoError: when there is none or it is not a perspective camera.
    """
    cam = explicit if explicit is not None else scene.camera
    if cam is None:
        raise DdfhoError("the scene has no camera; add one (Add > Camera) and make it the scene camera, "
                         "or click Set Reference, which adds one")
    if cam.type != "CAMERA":
        raise DdfhoError(f"'{cam.name}' is not a camera object; pick a camera in the DDF-HO panel")
    if cam.data.type != "PERSP":
        raise DdfhoError(f"camera '{cam.name}' is {cam.data.type.lower()}; ddfho needs a perspective camera")
    return cam


def render_size(scene) -> tuple[int, int]:
    """(W, H) in pixels that the scene renders at."""
    r = scene.render
    return blender_resolution(r.resolution_x, r.resolution_y, r.resolution_percentage)


def camera_intrinsics(scene, cam, image_size: tuple[int, int]) -> np.ndarray:
    """K (3, 3) of ``cam`` for an image of ``image_size`` (W, H) pixels.

    K is computed at the scene's render size and scaled to the image when the two have
    the same aspect ratio (the reference may be a larger or smaller copy).

    Raises:
        DdfhoError: when the aspect ratios differ (the camera frame would not match
            the photo).
    """
    r, d = scene.render, cam.data
    K = intrinsics_from_blender(d.lens, d.sensor_width, d.sensor_height, d.sensor_fit, d.shift_x, d.shift_y,
                                r.resolution_x, r.resolution_y, r.resolution_percentage,
                                r.pixel_aspect_x, r.pixel_aspect_y)
    w, h = render_size(scene)
    iw, ih = image_size
    if abs(iw / ih - w / h) > 0.01 * (w / h):
        raise DdfhoError(f"the image is {iw}x{ih} px but the scene renders {w}x{h}; the aspect ratios differ, so the "
                         "camera does not frame the photo: click Set Reference to match the render size to the image")
    s = np.array([iw / w, ih / h])
    K = K.copy()
    K[0, 0] *= s[0]
    K[1, 1] *= s[1]
    # pixel-centre convention: centres scale about the image corner, not pixel (0, 0)
    K[0, 2] = (K[0, 2] + 0.5) * s[0] - 0.5
    K[1, 2] = (K[1, 2] + 0.5) * s[1] - 0.5
    return K


def camera_matrix_world(cam) -> np.ndarray:
    """(4, 4) camera-to-world matrix of the Blender camera object (Blender convention)."""
    return np.array(cam.matrix_world, dtype=np.float64)
