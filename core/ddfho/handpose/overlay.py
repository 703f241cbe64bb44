"""A picture of the fitted hand over the photo (``ddfho hand detect --overlay``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


#: Colour per finger (thumb, index, middle, ring, pinky).
_COLOURS = ((255, 80, 80), (255, 200, 40), (80, 220, 80), (60, 160, 255), (200, 90, 255))


def keypoint_bones() -> list[tuple[int, int, int]]:
    """(parent keypoint, child keypoint, finger index) for the 20 bones of the 21-keypoint order."""
    bones = []
    for f in range(5):
        chain = [0, *range(1 + 4 * f, 5 + 4 * f)]
        bones += [(a, b, f) for a, b in zip(chain, chain[1:])]
    return bones


def draw_overlay(image: np.ndarray, record: dict, path) -> Path:
    """Draw the fitted skeleton (lines) and the detected keypoints (white dots) of a
    :func:`~ddfho.handpose.photo.pose_record` over ``image`` (H, W, 3) uint8; write
    ``path`` atomically (format from its suffix)."""
    from ddfho.io_utils import atomic_path

    img = Image.fromarray(np.asarray(image, dtype=np.uint8)).convert("RGB")
    draw = ImageDraw.Draw(img)
    width = max(1, round(max(img.size) / 200))
    fitted = np.asarray(record["keypoints_2d"]) + 0.5  # pixel centres -> PIL's edge coordinates
    for a, b, f in keypoint_bones():
        draw.line([tuple(fitted[a]), tuple(fitted[b])], fill=_COLOURS[f], width=width)
    r = 1.5 * width
    for u, v in np.asarray(record["detector"]["detected_keypoints_2d"]) + 0.5:
        draw.ellipse([u - r, v - r, u + r, v + r], outline=(255, 255, 255), width=max(1, width // 2))
    path = Path(path)
    with atomic_path(path) as tmp:
        img.save(tmp)
    return path
