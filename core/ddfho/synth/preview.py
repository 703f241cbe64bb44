"""``ddfho synth preview``: a contact sheet to check a dataset at a glance.

Each tile is a sample's RGB with the hand (blue) and object (orange) masks blended in,
the projected 21 keypoints and bones drawn from the metadata, and its id, category and
visible-object ratio written underneath.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddfho.data.sample_format import finished_samples, read_sample
from ddfho.errors import DdfhoError
from ddfho.hand import skeleton
from ddfho.io_utils import atomic_path

_HAND = np.array([40, 120, 255])
_OBJECT = np.array([255, 150, 30])
_FINGER_COLOURS = [(255, 60, 60), (255, 200, 0), (60, 220, 60), (0, 200, 255), (200, 80, 255)]


def _bones_21() -> list[tuple[int, int, int]]:
    """(keypoint a, keypoint b, finger) bones in the 21-keypoint order."""
    ext_to_kp = {e: k for k, e in enumerate(skeleton.KEYPOINT_TO_EXTENDED)}
    out = []
    for a, b in skeleton.BONES:
        finger = next(i for i, f in enumerate(skeleton.FINGERS)
                      if b in skeleton.FINGER_JOINTS[f] or b == skeleton.TIP_IDS[f])
        out.append((ext_to_kp[a], ext_to_kp[b], finger))
    return out


def render_tile(sample, alpha: float = 0.35):
    from PIL import Image, ImageDraw

    img = sample.rgb.astype(np.float64)
    for label, colour in ((1, _HAND), (2, _OBJECT)):
        m = sample.segm == label
        img[m] = (1 - alpha) * img[m] + alpha * colour
    tile = Image.fromarray(img.clip(0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(tile)
    kp = np.asarray(sample.meta["hand"]["keypoints_2d"])
    # keypoint (u, v) has its pixel centre at u + 0.5 in PIL's corner-based drawing
    for a, b, finger in _bones_21():
        draw.line([tuple(kp[a] + 0.5), tuple(kp[b] + 0.5)], fill=_FINGER_COLOURS[finger], width=1)
    for u, v in kp + 0.5:
        draw.ellipse([u - 1.5, v - 1.5, u + 1.5, v + 1.5], fill=(255, 255, 255))
    return tile


def make_contact_sheet(root: Path, out: Path, num: int = 24, columns: int = 6, tile: int = 192,
                       split: str | None = None) -> Path:
    """Write a PNG contact sheet of up to ``num`` samples, spread over the dataset."""
    from PIL import Image, ImageDraw

    root = Path(root)
    ids = sorted(finished_samples(root))
    if not ids:
        raise DdfhoError(f"{root} holds no finished samples; render some with `ddfho synth --out {root}`")
    if split:
        from ddfho.data.sample_format import read_split

        keep = set(read_split(root, split))
        ids = [i for i in ids if i in keep]
    if len(ids) > num:
        ids = [ids[int(round(j))] for j in np.linspace(0, len(ids) - 1, num)]
    rows = (len(ids) + columns - 1) // columns
    label_h = 14
    sheet = Image.new("RGB", (columns * tile, rows * (tile + label_h)), (24, 24, 24))
    draw = ImageDraw.Draw(sheet)
    for n, i in enumerate(ids):
        s = read_sample(root, i, rays=False)
        x, y = (n % columns) * tile, (n // columns) * (tile + label_h)
        sheet.paste(render_tile(s).resize((tile, tile)), (x, y))
        text = f"{i} {s.meta['object']['category']} vis {s.meta['visible_object_ratio']:.2f}"
        draw.text((x + 3, y + tile + 1), text, fill=(230, 230, 230))
    out = Path(out)
    with atomic_path(out) as tmp:
        sheet.save(tmp, format="PNG")
    return out
