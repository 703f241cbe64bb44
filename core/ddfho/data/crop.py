"""Square hand+object crops and the intrinsics that go with them.

Pixel convention (``docs/conventions.md``): pixel ``(0, 0)`` is the centre of the
top-left pixel; a ``W x H`` image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.

A crop is a square ``box = (left, top, side)`` in *original* pixel coordinates:
``left``/``top`` are the positions of its outer left/top **edges** (not pixel
centres), ``side`` its length in original pixels.  Cropping and resizing it to
``size x size`` pixels maps an original pixel coordinate ``u`` to::

    u' = (u - left) * s - 0.5,    s = size / side

(translate so the crop's left edge is at -0.5, then resize in the pixel-centre
convention ``u' = (u + 0.5) * s - 0.5``).  :func:`crop_intrinsics` applies exactly
this to ``K`` (``fx' = s fx``, ``cx' = (cx - left) * s - 0.5``; skew scales with
``s``), so projecting a 3-D point with the new ``K`` lands where the crop shows its
original projection.  :func:`crop_image` resamples with
``torch.nn.functional.grid_sample(align_corners=False)`` and pads with zeros outside
the image.
"""

from __future__ import annotations

import numpy as np
import torch

from ddfho.errors import DdfhoError


def to_crop_pixels(pixels, box, size: int) -> np.ndarray:
    """Original pixel coordinates (..., 2) -> crop pixel coordinates (..., 2)."""
    left, top, side = box
    s = size / side
    p = np.asarray(pixels, dtype=np.float64)
    return (p - np.array([left, top])) * s - 0.5


def from_crop_pixels(pixels, box, size: int) -> np.ndarray:
    """Inverse of :func:`to_crop_pixels`."""
    left, top, side = box
    s = size / side
    p = np.asarray(pixels, dtype=np.float64)
    return (p + 0.5) / s + np.array([left, top])


def crop_intrinsics(K, box, size: int) -> np.ndarray:
    """Intrinsics (3, 3) float64 of the crop ``box`` resized to ``size`` pixels."""
    left, top, side = box
    s = size / side
    K = np.array(K, dtype=np.float64, copy=True)
    if K.shape != (3, 3):
        raise DdfhoError(f"K has shape {K.shape}, expected (3, 3)")
    # translate (the crop's left/top edge goes to -0.5), then resize in the
    # pixel-centre convention: u' = ((u - left - 0.5) + 0.5) s - 0.5 = (u - left) s - 0.5
    K[0, 2] -= left
    K[1, 2] -= top
    K[:2, :] *= s
    K[0, 2] -= 0.5
    K[1, 2] -= 0.5
    return K


def points_box(points) -> tuple[float, float, float, float] | None:
    """Edge box ``(x0, y0, x1, y1)`` of 2-D points (pixel centres), or None when empty/non-finite."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    p = p[np.isfinite(p).all(1)]
    if len(p) == 0:
        return None
    x0, y0 = p.min(0)
    x1, y1 = p.max(0)
    return float(x0), float(y0), float(x1), float(y1)


def mask_box(mask) -> tuple[float, float, float, float] | None:
    """Edge box ``(x0, y0, x1, y1)`` covering the true pixels of a (H, W) mask, or None."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return None
    rows = np.nonzero(m.any(1))[0]
    cols = np.nonzero(m.any(0))[0]
    return cols[0] - 0.5, rows[0] - 0.5, cols[-1] + 0.5, rows[-1] + 0.5


def union_box(*boxes):
    boxes = [b for b in boxes if b is not None]
    if not boxes:
        raise DdfhoError("cannot place the crop: neither the hand keypoints nor the object are in the image; "
                         "check the sample's camera and pose")
    b = np.array(boxes, dtype=np.float64)
    return float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max())


def square_box(box, scale: float, jitter: float = 0.0, rng: np.random.Generator | None = None,
               min_side: float = 8.0) -> tuple[float, float, float]:
    """Square crop ``(left, top, side)`` around the edge box ``(x0, y0, x1, y1)``.

    ``side = scale * max(w, h)`` (at least ``min_side`` pixels), centred on the box;
    with ``jitter > 0`` and an ``rng`` (training) the centre moves by up to
    ``jitter * side`` along each axis and the side is scaled by ``1 ± jitter``
    (uniform draws).
    """
    x0, y0, x1, y1 = box
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    side = max(float(scale) * max(x1 - x0, y1 - y0), min_side)
    if jitter > 0 and rng is not None:
        dx, dy, ds = rng.uniform(-jitter, jitter, 3)
        cx += dx * side
        cy += dy * side
        side *= 1.0 + ds
    return cx - side / 2, cy - side / 2, side


def _grid(box, size: int, width: int, height: int) -> torch.Tensor:
    left, top, side = box
    c = (np.arange(size, dtype=np.float64) + 0.5) * (side / size)  # crop pixel centres from the edge
    u = left + c  # original pixel-centre coordinates (inverse of to_crop_pixels)
    v = top + c
    gx = (2 * u + 1) / width - 1
    gy = (2 * v + 1) / height - 1
    g = np.stack(np.meshgrid(gx, gy, indexing="xy"), -1)  # (S, S, 2): [row, col] -> (x, y)
    return torch.as_tensor(g, dtype=torch.float32)[None]


def crop_image(image, box, size: int, mode: str = "bilinear") -> torch.Tensor:
    """Crop and resize an image.

    Args:
        image: (H, W, C) or (H, W) numpy array (any numeric dtype) or (C, H, W) tensor.
        box: ``(left, top, side)`` in original pixels (module doc).
        size: output side in pixels.
        mode: "bilinear" (images) or "nearest" (labels, masks).
    Returns:
        (C, size, size) float32 tensor in the input's value range (zeros outside the image).
    """
    if isinstance(image, torch.Tensor):
        t = image.float()
        if t.dim() == 2:
            t = t[None]
    else:
        a = np.asarray(image)
        if a.ndim == 2:
            a = a[..., None]
        t = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).permute(2, 0, 1)
    _, H, W = t.shape
    grid = _grid(box, size, W, H)
    out = torch.nn.functional.grid_sample(t[None], grid, mode=mode, padding_mode="zeros", align_corners=False)
    return out[0]
