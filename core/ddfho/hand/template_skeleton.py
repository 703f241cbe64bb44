"""The open rest skeleton that ddfho owns (no licensed data): joint positions of a
flat right hand in the hand frame.

Hand frame (same axes as MANO's model frame): metres, wrist joint at the origin,
fingers point along -x, the palm faces -y, the thumb is on the +z side.  At rest
(zero articulation) the hand is flat with straight, slightly spread fingers.

Proportions are those of an average adult hand: wrist to middle fingertip 0.182 m,
palm width at the knuckles about 0.08 m.
"""

from __future__ import annotations

import numpy as np

from ddfho.hand import skeleton

# Per finger: proximal joint (MANO joint 1 of that finger: MCP, or CMC for the thumb),
# direction of each of its three bones, and bone lengths (last one ends at the skin of
# the fingertip).  Directions are normalised below.
_FINGER_LAYOUT: dict[str, tuple[tuple[float, float, float], tuple[tuple[float, float, float], ...], tuple[float, float, float]]] = {
    "index": ((-0.084, 0.000, 0.026), ((-1.0, 0.0, 0.07),) * 3, (0.040, 0.024, 0.021)),
    "middle": ((-0.088, 0.001, 0.005), ((-1.0, 0.0, 0.0),) * 3, (0.044, 0.028, 0.022)),
    "ring": ((-0.083, -0.001, -0.015), ((-1.0, 0.0, -0.07),) * 3, (0.041, 0.027, 0.021)),
    "pinky": ((-0.074, -0.004, -0.033), ((-1.0, 0.0, -0.16),) * 3, (0.032, 0.019, 0.019)),
    "thumb": (
        (-0.022, -0.012, 0.020),
        ((-0.62, -0.30, 0.72), (-0.78, -0.22, 0.58), (-0.78, -0.22, 0.58)),
        (0.044, 0.032, 0.027),
    ),
}

#: Capsule radius (m) at the start and end of each finger bone, proximal to distal.
FINGER_RADII: dict[str, tuple[tuple[float, float], ...]] = {
    "index": ((0.0092, 0.0084), (0.0083, 0.0076), (0.0074, 0.0064)),
    "middle": ((0.0095, 0.0087), (0.0086, 0.0078), (0.0076, 0.0066)),
    "ring": ((0.0090, 0.0082), (0.0081, 0.0074), (0.0072, 0.0062)),
    "pinky": ((0.0080, 0.0074), (0.0073, 0.0066), (0.0064, 0.0056)),
    "thumb": ((0.0140, 0.0115), (0.0110, 0.0100), (0.0098, 0.0084)),
}


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def rest_extended_joints() -> np.ndarray:
    """Rest positions of the 21 extended joints (16 MANO joints, then 5 tips).

    Returns:
        (21, 3) float64 array, hand frame, metres.
    """
    out = np.zeros((skeleton.NUM_JOINTS + skeleton.NUM_TIPS, 3))
    for finger, (base, dirs, lengths) in _FINGER_LAYOUT.items():
        ids = list(skeleton.FINGER_JOINTS[finger]) + [skeleton.TIP_IDS[finger]]
        p = np.asarray(base, dtype=np.float64)
        out[ids[0]] = p
        for k in range(3):
            p = p + _unit(dirs[k]) * lengths[k]
            out[ids[k + 1]] = p
    return out


def bone_direction(finger: str, bone: int) -> np.ndarray:
    """Unit rest direction (3,) of bone ``bone`` (0..2, proximal to distal) of ``finger``."""
    return _unit(_FINGER_LAYOUT[finger][1][bone])
