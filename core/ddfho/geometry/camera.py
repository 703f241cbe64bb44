"""Pinhole camera: intrinsics, projection, extrinsics, grid_sample coordinates.

Conventions (the only ones used in ddfho; see ``docs/conventions.md``):

* **Camera frame: OpenCV** -- x right, y down, z forward (points in front of the
  camera have z > 0). Units: metres.
* **Pixels**: ``(u, v)`` = (column, row). ``(0, 0)`` is the *centre* of the
  top-left pixel; pixel ``(i, j)`` covers ``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]``,
  so a ``W x H`` image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` and
  ``image[v, u]`` is the value at integer pixel ``(u, v)``. ``K`` is expressed in
  this convention (a centred principal point is ``cx = (W - 1) / 2``).
* **Extrinsics** ``(R, t)`` map world to camera: ``x_cam = R @ x_world + t``. The
  camera centre in world coordinates is ``C = -R^T t``. The 4x4 form is
  ``T = [[R, t], [0, 1]]`` (world -> camera).
* **grid_sample**: :func:`pixel_to_grid` gives the ``[-1, 1]`` coordinates of
  :func:`torch.nn.functional.grid_sample` with ``align_corners=False`` (-1 and +1
  are the outer *edges* of the border pixels): ``g = (2u + 1) / W - 1``.

Batching: matrices carry leading dims that broadcast against the points' leading
dims by ordinary torch broadcasting (``K`` (3, 3) with points (N, 3) is fine; for a
per-image ``K`` (B, 3, 3) and points (B, N, 3) pass ``K[:, None]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ddfho.errors import DdfhoError
from ddfho.geometry._checks import as_tensor, broadcast_batch, check_finite, check_last


def intrinsics(fx, fy, cx, cy) -> torch.Tensor:
    """Intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (..., 3, 3).

    Args:
        fx, fy: focal lengths in pixels (floats or tensors (...), broadcast).
        cx, cy: principal point in pixels, pixel-centre convention (module doc).
    """
    vals = [as_tensor(v, name) for v, name in ((fx, "fx"), (fy, "fy"), (cx, "cx"), (cy, "cy"))]
    dtype = torch.promote_types(torch.promote_types(vals[0].dtype, vals[1].dtype),
                                torch.promote_types(vals[2].dtype, vals[3].dtype))
    fx, fy, cx, cy = torch.broadcast_tensors(*[v.to(dtype) for v in vals])
    o, one = torch.zeros_like(fx), torch.ones_like(fx)
    return torch.stack((fx, o, cx, o, fy, cy, o, o, one), -1).reshape(fx.shape + (3, 3))


def project(points_cam: torch.Tensor, K: torch.Tensor, return_depth: bool = False):
    """Project camera-frame points to pixels.

    Args:
        points_cam: (..., 3) points in the OpenCV camera frame, metres.
        K: (..., 3, 3) intrinsics (broadcast against the points' leading dims).
        return_depth: also return the depth ``z`` (..., ) in metres.

    Returns:
        pixels (..., 2) ``(u, v)`` in the pixel-centre convention, or
        ``(pixels, depth)``. Points with ``z = 0`` give inf/NaN and points behind
        the camera (``z < 0``) project mirrored: mask them with ``depth``.
    """
    check_last(points_cam, "points_cam", 3)
    check_last(K, "K", 3, 3)
    p = (K @ points_cam[..., None])[..., 0]
    z = points_cam[..., 2]
    pix = p[..., :2] / p[..., 2:3]
    return (pix, z) if return_depth else pix


def backproject(pixels: torch.Tensor, depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Lift pixels with depth to camera-frame points (inverse of :func:`project`).

    Args:
        pixels: (..., 2) ``(u, v)`` pixel-centre convention.
        depth: (...) z-depth in metres (distance along the optical axis, *not*
            along the ray).
        K: (..., 3, 3) intrinsics (a non-zero skew ``K[0, 1]`` is honoured).

    Returns:
        (..., 3) points in the OpenCV camera frame, metres.
    """
    check_last(pixels, "pixels", 2)
    check_last(K, "K", 3, 3)
    depth = as_tensor(depth, "depth", like=pixels)
    ones = torch.ones_like(pixels[..., :1])
    homog = torch.cat((pixels, ones), -1)
    rays = (torch.linalg.inv(K) @ homog[..., None])[..., 0]  # z component is 1
    return rays * depth[..., None]


def world_to_camera(points: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``x_cam = R @ x_world + t``. points (..., 3), R (..., 3, 3), t (..., 3) -> (..., 3)."""
    check_last(points, "points", 3)
    check_last(R, "R", 3, 3)
    check_last(t, "t", 3)
    return (R @ points[..., None])[..., 0] + t


def camera_to_world(points_cam: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``x_world = R^T (x_cam - t)``, inverse of :func:`world_to_camera` (same shapes)."""
    check_last(points_cam, "points_cam", 3)
    check_last(R, "R", 3, 3)
    check_last(t, "t", 3)
    return (R.transpose(-1, -2) @ (points_cam - t)[..., None])[..., 0]


def camera_center(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Camera centre in world coordinates, ``C = -R^T t``. (..., 3, 3), (..., 3) -> (..., 3)."""
    check_last(R, "R", 3, 3)
    check_last(t, "t", 3)
    return -(R.transpose(-1, -2) @ t[..., None])[..., 0]


def make_transform(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """4x4 rigid transform ``[[R, t], [0, 0, 0, 1]]`` from R (..., 3, 3) and t (..., 3)."""
    check_last(R, "R", 3, 3)
    check_last(t, "t", 3)
    batch = broadcast_batch("R", R.shape[:-2], "t", t.shape[:-1])
    top = torch.cat((R.expand(batch + (3, 3)), t.expand(batch + (3,))[..., None]), -1)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=top.dtype, device=top.device)
    bottom = bottom.expand(batch + (1, 4))
    return torch.cat((top, bottom), -2)


def split_transform(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(R (..., 3, 3), t (..., 3))`` of a 4x4 transform T (..., 4, 4)."""
    check_last(T, "T", 4, 4)
    return T[..., :3, :3], T[..., :3, 3]


def invert_transform(T: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid 4x4 transform (rotation part orthonormal): ``[[R^T, -R^T t], [0, 1]]``."""
    R, t = split_transform(T)
    Rt = R.transpose(-1, -2)
    return make_transform(Rt, -(Rt @ t[..., None])[..., 0])


def pixel_to_grid(pixels: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """Pixels (..., 2) -> ``grid_sample`` coordinates (..., 2) for ``align_corners=False``.

    ``gx = (2u + 1) / W - 1``, ``gy = (2v + 1) / H - 1``: u = -0.5 (left edge) -> -1,
    u = W - 0.5 (right edge) -> +1, pixel centre u = i -> centre of column i.
    """
    check_last(pixels, "pixels", 2)
    size = pixels.new_tensor([float(width), float(height)])
    return (2.0 * pixels + 1.0) / size - 1.0


def grid_to_pixel(grid: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """Inverse of :func:`pixel_to_grid`: ``u = ((gx + 1) W - 1) / 2``. (..., 2) -> (..., 2)."""
    check_last(grid, "grid", 2)
    size = grid.new_tensor([float(width), float(height)])
    return ((grid + 1.0) * size - 1.0) / 2.0


def in_image(pixels: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """Bool (...): pixel lies inside the image area ``[-0.5, W-0.5) x [-0.5, H-0.5)``."""
    check_last(pixels, "pixels", 2)
    u, v = pixels[..., 0], pixels[..., 1]
    return (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)


@dataclass
class Camera:
    """A pinhole camera: intrinsics, world->camera extrinsics, image size.

    Attributes:
        K: (3, 3) intrinsics, pixels, pixel-centre convention.
        R: (3, 3) world -> camera rotation (OpenCV camera axes).
        t: (3,) world -> camera translation, metres (``x_cam = R x_world + t``).
        width, height: image size in pixels.

    Arrays/lists are converted to tensors; the inputs are checked for shape and
    finite values.
    """

    K: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    width: int
    height: int

    def __post_init__(self) -> None:
        self.K = as_tensor(self.K, "K")
        self.R = as_tensor(self.R, "R", like=self.K)
        self.t = as_tensor(self.t, "t", like=self.K)
        check_last(self.K, "K", 3, 3)
        check_last(self.R, "R", 3, 3)
        check_last(self.t, "t", 3)
        for name in ("K", "R", "t"):
            check_finite(getattr(self, name), f"camera {name}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise DdfhoError(f"camera size {self.width}x{self.height} is not positive; pass width, height in pixels")
        self.width, self.height = int(self.width), int(self.height)

    @property
    def center(self) -> torch.Tensor:
        """(3,) camera centre in world coordinates, metres."""
        return camera_center(self.R, self.t)

    @property
    def extrinsic(self) -> torch.Tensor:
        """(4, 4) world -> camera transform."""
        return make_transform(self.R, self.t)

    def world_to_camera(self, points: torch.Tensor) -> torch.Tensor:
        """World points (..., 3) -> camera frame (..., 3)."""
        return world_to_camera(points, self.R, self.t)

    def camera_to_world(self, points_cam: torch.Tensor) -> torch.Tensor:
        """Camera-frame points (..., 3) -> world (..., 3)."""
        return camera_to_world(points_cam, self.R, self.t)

    def project(self, points_world: torch.Tensor, return_depth: bool = False):
        """World points (..., 3) -> pixels (..., 2) [and depth (...), metres]."""
        return project(self.world_to_camera(points_world), self.K, return_depth=return_depth)

    def to(self, *args, **kwargs) -> "Camera":
        """Copy with K, R, t moved/cast like :meth:`torch.Tensor.to`."""
        return Camera(self.K.to(*args, **kwargs), self.R.to(*args, **kwargs),
                      self.t.to(*args, **kwargs), self.width, self.height)
