"""The settings of a synthetic dataset, saved in ``DIR/dataset.json``.

Everything that changes what a sample looks like is here; a run into an existing
folder must use the same settings (only the number of samples may grow), so that
sample k is one and the same whoever renders it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ddfho import __version__
from ddfho.data.sample_format import FORMAT_VERSION, read_json, write_json
from ddfho.errors import DdfhoError


@dataclass
class SynthSettings:
    """Generation settings (units: pixels, metres).

    seed: master seed; sample k's randomness is derived from (seed, k).
    categories: procedural object categories (ignored with ``objects_dir``).
    objects_dir: a folder of user meshes instead of procedural objects.
    backgrounds_dir: a folder of background images (None: procedural backgrounds).
    width, height: image size; focal: fx = fy in pixels; cx, cy: principal point
        (None: the image centre, ObMan's defaults are 256 x 256, f = 480).
    samples: Cycles samples per pixel.
    grasps_per_object: consecutive samples that share one object instance.
    rays: ground-truth rays per sample; mirrored_pairs: symmetric ray pairs stored
        for symmetric objects.
    min_visible_ratio: samples whose object is less visible are re-drawn (ObMan: 0.4).
    up: the user meshes' up axis (``"y"`` for glTF / ShapeNet files), turned to +z.
    object_scale: metres per file unit of the user meshes, or a unit name (mm, cm, in,
        ...); None: the automatic size rule (``docs/shapes.md``).
    """

    seed: int = 0
    categories: tuple[str, ...] = ()
    objects_dir: str | None = None
    backgrounds_dir: str | None = None
    width: int = 256
    height: int = 256
    focal: float = 480.0
    cx: float | None = None
    cy: float | None = None
    samples: int = 16
    grasps_per_object: int = 2
    rays: int = 48000
    mirrored_pairs: int | None = None  # default: min(4096, rays // 8)
    min_visible_ratio: float = 0.4
    hand_model: str = "open"  # or the path of a MANO_RIGHT.pkl
    up: str = "z"
    object_scale: str | float | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        from ddfho.shapes import CATEGORIES

        self.categories = tuple(self.categories) or CATEGORIES
        bad = [c for c in self.categories if c not in CATEGORIES]
        if bad:
            raise DdfhoError(f"unknown categories {bad}; choose from {', '.join(CATEGORIES)}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise DdfhoError(f"resolution {self.width}x{self.height} is out of range; use 16..4096 pixels a side")
        if self.focal <= 0 or self.samples < 1 or self.grasps_per_object < 1 or self.rays < 1000:
            raise DdfhoError("focal must be > 0, samples >= 1, grasps-per-object >= 1 and rays >= 1000")
        if not 0.0 <= self.min_visible_ratio < 1.0:
            raise DdfhoError("min-visible-ratio must be in [0, 1)")
        from ddfho.shapes.user_mesh import _rotation_to_z, parse_scale

        _rotation_to_z(self.up)  # raises on a bad axis name
        parse_scale(self.object_scale)  # raises on a bad scale
        if self.mirrored_pairs is None:
            self.mirrored_pairs = min(4096, self.rays // 8)
        if not 0 <= self.mirrored_pairs <= self.rays // 2:
            raise DdfhoError("mirrored pairs must be between 0 and half the rays per sample")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics, pixel-centre convention (docs/conventions.md)."""
        cx = (self.width - 1) / 2 if self.cx is None else self.cx
        cy = (self.height - 1) / 2 if self.cy is None else self.cy
        return np.array([[self.focal, 0.0, cx], [0.0, self.focal, cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["categories"] = list(self.categories)
        return d


#: Settings added after datasets were first written: a dataset.json without them was
#: made with these values.
_ADDED_DEFAULTS = {"up": "z", "object_scale": None}


def _comparable(d: dict) -> dict:
    return {**_ADDED_DEFAULTS, **{k: v for k, v in d.items() if k not in ("extra",)}}


def open_dataset(root: Path, settings: SynthSettings) -> None:
    """Create ``root/dataset.json`` or check that it matches ``settings``."""
    path = Path(root) / "dataset.json"
    if path.exists():
        existing = read_json(path)
        if existing.get("format_version") != FORMAT_VERSION:
            raise DdfhoError(f"{root} holds dataset format {existing.get('format_version')}, this ddfho writes "
                             f"{FORMAT_VERSION}; use a new --out folder")
        old = _comparable(existing.get("settings", {}))
        new = _comparable(settings.to_dict())
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if diff:
            shown = ", ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in diff[:3])
            raise DdfhoError(f"{root} was rendered with other settings ({shown}); use the same options or "
                             "another --out folder")
        return
    write_json(path, {"format_version": FORMAT_VERSION, "ddfho_version": __version__, "settings": settings.to_dict()})


def load_settings(root: Path) -> SynthSettings:
    data = read_json(Path(root) / "dataset.json")
    s = data.get("settings", {})
    s["categories"] = tuple(s.get("categories", ()))
    return SynthSettings(**s)
