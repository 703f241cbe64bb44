"""Left hands, mirrored at the input boundary.

ddfho's models are right hands.  A left hand seen in an image is handled by
mirroring the whole observation across the camera's vertical plane x = 0 (OpenCV
camera frame): the image is flipped left-right, the intrinsics follow, and the
left-hand pose becomes the pose of the mirror-image right hand.  Results computed
for the mirrored input (meshes, points) are mirrored back the same way.

With the reflection M = diag(-1, 1, 1), a left hand defined as the mirror of the right
model (as MANO's left model is) posed by (R, t) equals M applied to the right hand
posed by (M R M, M t); for axis-angle, M R M is the rotation of (x, -y, -z).
"""

from __future__ import annotations

import numpy as np
import torch

_FLIP_AA = (1.0, -1.0, -1.0)


def mirror_axis_angle(aa):
    """Axis-angle rotations (..., 3k) conjugated by the x-reflection (torch or numpy)."""
    flip = _FLIP_AA * (aa.shape[-1] // 3)
    if isinstance(aa, torch.Tensor):
        return aa * torch.tensor(flip, dtype=aa.dtype, device=aa.device)
    return np.asarray(aa) * np.asarray(flip)


def mirror_points(points):
    """Reflect points or directions (..., 3) across x = 0: (x, y, z) -> (-x, y, z)."""
    if isinstance(points, torch.Tensor):
        return points * torch.tensor([-1.0, 1.0, 1.0], dtype=points.dtype, device=points.device)
    return np.asarray(points) * np.array([-1.0, 1.0, 1.0])


def mirror_faces(faces):
    """Reverse triangle winding (F, 3) so mirrored meshes keep outward normals."""
    return faces[..., [0, 2, 1]]


def left_to_right_pose(global_orient, pose, transl):
    """Pose of the right hand that is the mirror image of a posed left hand.

    Args:
        global_orient (..., 3), pose (..., 45), transl (..., 3): the left hand's
        MANO parameters in the (OpenCV) camera frame.
    Returns:
        (global_orient, pose, transl) of the mirrored right hand.  The mapping is
        its own inverse, so it also turns a right pose into the mirrored left one.
    """
    return mirror_axis_angle(global_orient), mirror_axis_angle(pose), mirror_points(transl)


def mirror_intrinsics(K, width: int):
    """Intrinsics (..., 3, 3) of the left-right flipped image of width ``width`` pixels.

    Pixel centres are integers from 0 (docs/conventions.md), so u -> width - 1 - u and
    the principal point moves the same way; fx keeps its sign because the camera-frame
    points are mirrored too.
    """
    if isinstance(K, torch.Tensor):
        out = K.clone()
    else:
        out = np.array(K, dtype=np.float64, copy=True)
    out[..., 0, 2] = (width - 1) - out[..., 0, 2]
    out[..., 0, 1] = -out[..., 0, 1]
    return out


def mirror_image(image):
    """Flip an image (H, W, ...) numpy array or (..., H, W) torch tensor left-right."""
    if isinstance(image, torch.Tensor):
        return torch.flip(image, dims=(-1,))
    return np.ascontiguousarray(np.asarray(image)[:, ::-1])
