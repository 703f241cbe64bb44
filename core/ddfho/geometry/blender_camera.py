"""The one Blender <-> OpenCV camera conversion (pure numpy, never imports bpy).

The functions take plain numbers read off a Blender camera (``obj.matrix_world``,
``cam.data.lens``, ``scene.render.resolution_x`` ...) so they run anywhere; the
Blender add-on and :mod:`ddfho.render` read the values and call these.

Extrinsics
    Blender's ``matrix_world`` of a camera object is camera-to-world; the camera
    looks down its local **-Z** with **+Y** up (OpenGL style). OpenCV's camera looks
    down +Z with +Y down. The two camera frames differ by ``F = diag(1, -1, -1)``
    (``x_blender_cam = F x_opencv_cam``), applied only in :func:`flip_camera_axes`.
    OpenCV extrinsics here are world->camera: ``x_cam = R x_world + t``.
    Any object scale in ``matrix_world`` is stripped (Blender ignores it for
    projection too).

Intrinsics (perspective cameras)
    Blender fits the sensor to the image: ``sensor_fit`` ``'HORIZONTAL'`` uses
    ``sensor_width`` across the image width, ``'VERTICAL'`` uses ``sensor_height``
    across the height, ``'AUTO'`` uses ``sensor_width`` across the *larger* of the
    two (pixel-aspect-corrected) dimensions. Shifts are in units of that fitted
    dimension; positive ``shift_x`` moves the frustum right (the principal point
    moves left in pixels), positive ``shift_y`` moves it up (principal point moves
    up, i.e. smaller ``v``). ``K`` is in ddfho's pixel-centre convention: pixel
    ``(0, 0)`` is the centre of the top-left pixel (see :mod:`ddfho.geometry.camera`).
"""

from __future__ import annotations

import numpy as np

from ddfho.errors import DdfhoError

#: OpenCV camera axes expressed in Blender camera axes (and back: F is its own inverse).
BLENDER_FROM_OPENCV_AXES = np.diag([1.0, -1.0, -1.0])

SENSOR_FITS = ("AUTO", "HORIZONTAL", "VERTICAL")


def finite_array(x, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` as a float64 array of ``shape`` with finite values, or a one-line
    DdfhoError naming ``name`` (for numbers that come from users or Blender)."""
    try:
        a = np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DdfhoError(f"{name} is not numeric ({exc}); pass an array of numbers") from None
    if a.shape != shape:
        raise DdfhoError(f"{name} has shape {a.shape}, expected {shape}; pass a {shape} array")
    if not np.isfinite(a).all():
        raise DdfhoError(f"{name} contains NaN or infinite values; pass finite numbers")
    return a


def _positive(x, name: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise DdfhoError(f"{name} = {x!r} is not a number; pass a positive number") from None
    if not np.isfinite(v) or v <= 0:
        raise DdfhoError(f"{name} = {x!r} must be a positive finite number; fix the camera setting")
    return v


def _finite(x, name: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise DdfhoError(f"{name} = {x!r} is not a number; pass a finite number") from None
    if not np.isfinite(v):
        raise DdfhoError(f"{name} = {x!r} is not finite; fix the camera setting")
    return v


def flip_camera_axes(rot_cam_to_world: np.ndarray) -> np.ndarray:
    """Swap a camera-to-world rotation between Blender and OpenCV camera axes.

    ``rot_cam_to_world @ diag(1, -1, -1)``: the only place the flip is applied. The
    flip is its own inverse, so the same call converts in both directions.
    (3, 3) -> (3, 3).
    """
    return np.asarray(rot_cam_to_world, dtype=np.float64) @ BLENDER_FROM_OPENCV_AXES


def _rotation_without_scale(m3: np.ndarray) -> np.ndarray:
    """Nearest rotation to a 3x3 (scale and shear removed) via SVD polar decomposition."""
    u, s, vt = np.linalg.svd(m3)
    if s.min() <= 1e-12 * max(s.max(), 1e-300):
        raise DdfhoError("camera matrix_world has a zero scale; give the camera object a non-zero scale")
    r = u @ vt
    if np.linalg.det(r) < 0:
        raise DdfhoError("camera matrix_world is mirrored (negative scale); remove the negative scale from the camera")
    return r


def opencv_from_blender_matrix_world(matrix_world) -> tuple[np.ndarray, np.ndarray]:
    """World->camera OpenCV extrinsics from a Blender camera's ``matrix_world``.

    Args:
        matrix_world: (4, 4) camera-to-world matrix (``obj.matrix_world``; a
            ``mathutils.Matrix`` or nested lists work). Scale is stripped.

    Returns:
        ``(R (3, 3), t (3,))`` float64 with ``x_cam_opencv = R @ x_world + t``,
        ``t`` in the scene's units (metres in ddfho scenes).
    """
    m = finite_array(matrix_world, "matrix_world", (4, 4))
    rot_bl = _rotation_without_scale(m[:3, :3])
    center = m[:3, 3]
    R = flip_camera_axes(rot_bl).T
    t = -R @ center
    return R, t


def blender_matrix_world_from_opencv(R, t) -> np.ndarray:
    """Blender camera ``matrix_world`` (4, 4, camera-to-world) from OpenCV extrinsics.

    Args:
        R: (3, 3) world->camera rotation (orthonormal, det +1).
        t: (3,) world->camera translation (``x_cam = R x_world + t``).

    Returns:
        (4, 4) float64, unit scale; assign with ``obj.matrix_world = Matrix(M.tolist())``.
    """
    R = finite_array(R, "R", (3, 3))
    t = finite_array(t, "t", (3,))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise DdfhoError("R is not a rotation matrix (orthonormal, det +1); orthonormalise it first")
    m = np.eye(4)
    m[:3, :3] = flip_camera_axes(R.T)
    m[:3, 3] = -R.T @ t
    return m


def blender_resolution(res_x: int, res_y: int, res_percent: float = 100) -> tuple[int, int]:
    """Rendered image size in pixels, as Blender computes it: ``res * percent // 100``."""
    rx, ry = int(res_x), int(res_y)
    if rx <= 0 or ry <= 0 or rx != res_x or ry != res_y:
        raise DdfhoError(f"resolution {res_x}x{res_y} must be positive integers; fix the render resolution")
    pct = _positive(res_percent, "res_percent")
    if pct == int(pct):
        w, h = rx * int(pct) // 100, ry * int(pct) // 100
    else:
        w, h = int(rx * pct / 100.0), int(ry * pct / 100.0)
    if w <= 0 or h <= 0:
        raise DdfhoError(f"resolution {res_x}x{res_y} at {res_percent}% is empty; raise the resolution percentage")
    return w, h


def _resolve_fit(sensor_fit: str, size_x: float, size_y: float) -> str:
    if sensor_fit not in SENSOR_FITS:
        raise DdfhoError(f"sensor_fit {sensor_fit!r} is not one of {SENSOR_FITS}; use a Blender sensor_fit value")
    if sensor_fit == "AUTO":
        return "HORIZONTAL" if size_x >= size_y else "VERTICAL"
    return sensor_fit


def intrinsics_from_blender(
    lens_mm: float,
    sensor_width_mm: float,
    sensor_height_mm: float,
    sensor_fit: str,
    shift_x: float,
    shift_y: float,
    res_x: int,
    res_y: int,
    res_percent: float = 100,
    pixel_aspect_x: float = 1.0,
    pixel_aspect_y: float = 1.0,
) -> np.ndarray:
    """OpenCV intrinsics ``K`` (3, 3) of a perspective Blender camera, pixel-centre convention.

    Args:
        lens_mm: ``cam.data.lens`` (focal length, mm).
        sensor_width_mm, sensor_height_mm: ``cam.data.sensor_width`` / ``sensor_height``.
        sensor_fit: ``cam.data.sensor_fit``: ``'AUTO'``, ``'HORIZONTAL'`` or ``'VERTICAL'``.
        shift_x, shift_y: ``cam.data.shift_x`` / ``shift_y`` (fractions of the fitted dimension).
        res_x, res_y: ``scene.render.resolution_x`` / ``resolution_y`` (pixels).
        res_percent: ``scene.render.resolution_percentage``; K is for the rendered size
            (:func:`blender_resolution`).
        pixel_aspect_x, pixel_aspect_y: ``scene.render.pixel_aspect_x`` / ``_y``.

    Returns:
        K (3, 3) float64, pixels: ``u = fx x/z + cx``, ``v = fy y/z + cy`` (OpenCV axes).
    """
    lens = _positive(lens_mm, "lens_mm")
    aspx = _positive(pixel_aspect_x, "pixel_aspect_x")
    aspy = _positive(pixel_aspect_y, "pixel_aspect_y")
    w, h = blender_resolution(res_x, res_y, res_percent)
    shift_x, shift_y = _finite(shift_x, "shift_x"), _finite(shift_y, "shift_y")
    fit = _resolve_fit(sensor_fit, aspx * w, aspy * h)
    ycor = aspy / aspx
    # AUTO and HORIZONTAL use sensor_width; VERTICAL uses sensor_height.
    if sensor_fit == "VERTICAL":
        sensor = _positive(sensor_height_mm, "sensor_height_mm")
    else:
        sensor = _positive(sensor_width_mm, "sensor_width_mm")
    viewfac = float(w) if fit == "HORIZONTAL" else ycor * h
    # Blender's view plane at unit depth is [-(w/2) + dx, w/2 + dx] x [-(ycor h/2) + dy, ...]
    # times pixsize, with dx = shift_x * viewfac, dy = shift_y * viewfac.
    pixsize = sensor / lens / viewfac  # view-plane units per (horizontal) pixel at unit depth
    fx = 1.0 / pixsize
    fy = 1.0 / (pixsize * ycor)
    cx = w / 2.0 - shift_x * viewfac - 0.5
    cy = h / 2.0 + shift_y * viewfac / ycor - 0.5
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def blender_from_intrinsics(K, res_x: int, res_y: int, sensor_width_mm: float = 36.0) -> dict:
    """Blender camera settings that reproduce ``K`` at resolution ``res_x x res_y``.

    Assumes square pixels (pixel aspect 1, 100 %), so ``fx`` must equal ``fy`` and the
    skew must be zero. Uses ``sensor_fit = 'AUTO'`` (sensor width across the larger
    image dimension).

    Args:
        K: (3, 3) intrinsics, pixel-centre convention.
        res_x, res_y: image size in pixels (set as the scene's resolution, 100 %).
        sensor_width_mm: sensor width to use; ``lens`` scales with it.

    Returns:
        ``dict(lens=mm, shift_x=..., shift_y=..., sensor_fit='AUTO', sensor_width=mm)``.
    """
    K = finite_array(K, "K", (3, 3))
    w, h = blender_resolution(res_x, res_y, 100)
    sw = _positive(sensor_width_mm, "sensor_width_mm")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
        raise DdfhoError("K is not an intrinsic matrix (last row [0, 0, 1], K[1, 0] = 0); pass an upper-triangular K")
    if abs(K[0, 1]) > 1e-9 * abs(fx):
        raise DdfhoError("K has a non-zero skew K[0, 1], which Blender cameras cannot represent; use a zero-skew K")
    if fx <= 0 or fy <= 0:
        raise DdfhoError("K has a non-positive focal length; pass fx, fy > 0 (OpenCV axes)")
    if not np.isclose(fx, fy, rtol=1e-5, atol=0.0):
        raise DdfhoError(f"K has fx = {fx} != fy = {fy} (non-square pixels); resample the image to square pixels")
    viewfac = float(max(w, h))
    return dict(
        lens=float(fx * sw / viewfac),
        shift_x=float((w / 2.0 - 0.5 - cx) / viewfac),
        shift_y=float((cy - h / 2.0 + 0.5) / viewfac),
        sensor_fit="AUTO",
        sensor_width=sw,
    )
