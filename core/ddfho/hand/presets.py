"""Named hand poses (45-D articulation, zero = flat hand) for the open skeleton.

Poses are written as anatomical angles (degrees) and turned into axis-angle with
axes taken from the rest skeleton: finger flexion about ``bone_dir x palm_normal``
(curls toward the palm), spread about the palm normal, thumb opposition about the
hand's long axis (swings the thumb in front of the palm).  They suit any hand with
MANO's frame convention (fingers along -x, palm facing -y); with an official MANO
model the same names give similar, not identical, poses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.hand import skeleton
from ddfho.hand.template_skeleton import bone_direction

_PALM_NORMAL = np.array([0.0, -1.0, 0.0])
_THUMB_PAD = np.array([0.0, -1.0, -1.0])  # roughly where the thumb's pad faces at rest


@dataclass(frozen=True)
class FingerAngles:
    """Flexion of the three joints (proximal to distal) and MCP spread, degrees."""

    flex: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spread: float = 0.0  # toward the thumb side (+z)


@dataclass(frozen=True)
class ThumbAngles:
    """Thumb: CMC opposition and flexion, MCP and IP flexion, degrees."""

    opposition: float = 0.0
    flex: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class HandAngles:
    fingers: dict[str, FingerAngles] = field(default_factory=dict)
    thumb: ThumbAngles = ThumbAngles()


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def angles_to_pose(angles: HandAngles) -> np.ndarray:
    """Anatomical angles -> 45-D axis-angle articulation (radians), float64."""
    pose = np.zeros((15, 3))
    for finger, a in angles.fingers.items():
        if finger not in ("index", "middle", "ring", "pinky"):
            raise DdfhoError(f"unknown finger '{finger}'; use index, middle, ring or pinky (thumb separately)")
        for k, joint in enumerate(skeleton.FINGER_JOINTS[finger]):
            flex_axis = _unit(np.cross(bone_direction(finger, k), _PALM_NORMAL))
            aa = np.radians(a.flex[k]) * flex_axis
            if k == 0:  # spread first, about the palm normal (+y moves toward +z)
                aa = aa + np.radians(a.spread) * np.array([0.0, 1.0, 0.0])
            pose[joint - 1] = aa
    t = angles.thumb
    cmc, mcp, ip = skeleton.FINGER_JOINTS["thumb"]
    d0 = bone_direction("thumb", 0)
    pad0 = _unit(_THUMB_PAD - d0 * (d0 @ _THUMB_PAD))
    pose[cmc - 1] = np.radians(t.opposition) * np.array([1.0, 0.0, 0.0]) + np.radians(t.flex[0]) * _unit(np.cross(d0, pad0))
    for k, joint in ((1, mcp), (2, ip)):
        d = bone_direction("thumb", k)
        pad = _unit(_THUMB_PAD - d * (d @ _THUMB_PAD))
        pose[joint - 1] = np.radians(t.flex[k]) * _unit(np.cross(d, pad))
    return pose.reshape(-1)


def _curl(mcp: float, pip: float, dip: float, spread=(0.0, 0.0, 0.0, 0.0), extra=(0.0, 0.0, 0.0, 0.0)) -> dict[str, FingerAngles]:
    """Same curl on all four fingers; ``extra`` adds flexion per finger (index..pinky)."""
    out = {}
    for i, f in enumerate(("index", "middle", "ring", "pinky")):
        e = extra[i]
        out[f] = FingerAngles((mcp + e, pip + e, dip + 0.5 * e), spread[i])
    return out


PRESET_ANGLES: dict[str, HandAngles] = {
    "flat": HandAngles(),
    "relaxed": HandAngles(_curl(18, 28, 15, spread=(2, 0, -2, -5), extra=(0, 4, 8, 12)),
                          ThumbAngles(opposition=25, flex=(5, 10, 15))),
    "fist": HandAngles(_curl(72, 92, 52, extra=(0, 2, 4, 6)),
                       ThumbAngles(opposition=30, flex=(0, 20, 40))),
    # power grasp around a cylinder of about 4 cm diameter (bottle, can)
    "wrap": HandAngles(_curl(45, 55, 30, extra=(0, 3, 6, 10)),
                       ThumbAngles(opposition=70, flex=(10, 15, 20))),
    # precision pinch between thumb and index pads (knife, phone edge)
    "pinch": HandAngles({"index": FingerAngles((42, 40, 20)), "middle": FingerAngles((50, 60, 35)),
                         "ring": FingerAngles((60, 70, 40)), "pinky": FingerAngles((65, 75, 45))},
                        ThumbAngles(opposition=80, flex=(-22, 15, 5))),
    # tripod: thumb, index and middle pads meet (small objects, caps)
    "tripod": HandAngles({"index": FingerAngles((45, 40, 20), -3), "middle": FingerAngles((48, 45, 22), 3),
                          "ring": FingerAngles((60, 70, 40)), "pinky": FingerAngles((65, 75, 45))},
                         ThumbAngles(opposition=73, flex=(-3.5, 3.7, 1.6))),
    # flat-palm support (phone, remote lying on the palm)
    "palm_support": HandAngles(_curl(10, 15, 8), ThumbAngles(opposition=10, flex=(0, 5, 5))),
}

PRESETS: tuple[str, ...] = tuple(PRESET_ANGLES)


def preset_pose(name: str) -> np.ndarray:
    """The 45-D articulation (radians, float64) of preset ``name``."""
    if name not in PRESET_ANGLES:
        raise DdfhoError(f"unknown hand pose preset '{name}'; choose one of: {', '.join(PRESETS)}")
    return angles_to_pose(PRESET_ANGLES[name])
