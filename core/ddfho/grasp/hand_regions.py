"""Vertex groups of a hand model that grasping cares about: each finger and the palm."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ddfho.hand import skeleton
from ddfho.hand.model import HandModel


@dataclass(frozen=True)
class HandRegions:
    """Vertex ids (int64 arrays) per finger (``skeleton.FINGERS``) and of the palm's
    palmar skin, plus the palm's centre on that skin (hand frame, metres)."""

    fingers: dict[str, np.ndarray]
    palm: np.ndarray
    palm_center: np.ndarray


def hand_regions(hand: HandModel) -> HandRegions:
    """Group vertices by the joint that moves them most (a finger's three joints
    make the finger); the palm is the wrist-driven skin facing -y (palmar side)."""
    weights = hand.weights.detach().cpu().numpy()
    verts = hand.v_template.detach().cpu().numpy().astype(np.float64)
    dominant = weights.argmax(1)
    fingers = {f: np.nonzero(np.isin(dominant, skeleton.FINGER_JOINTS[f]))[0] for f in skeleton.FINGERS}
    normals = trimesh.Trimesh(verts, hand.faces.cpu().numpy(), process=False).vertex_normals
    joints = hand.j_template.detach().cpu().numpy()
    mcp_x = joints[[1, 4, 7, 10], 0].mean()
    palm = np.nonzero((dominant == 0) & (normals[:, 1] < -0.8) & (verts[:, 0] < joints[0, 0] + 0.25 * (mcp_x - joints[0, 0])))[0]
    if len(palm) == 0:
        raise RuntimeError("internal error: hand model has no palmar skin facing -y")
    return HandRegions(fingers, palm, verts[palm].mean(0))
