"""The hand's kinematic tree and keypoint orders: the one place these conventions live.

MANO joint order (16 joints, index = MANO joint id)::

    0 wrist (root)
    1-3   index  MCP, PIP, DIP
    4-6   middle MCP, PIP, DIP
    7-9   pinky  MCP, PIP, DIP
    10-12 ring   MCP, PIP, DIP
    13-15 thumb  CMC, MCP, IP

Fingertips are not MANO joints; ddfho numbers them 16-20 in the order thumb, index,
middle, ring, pinky ("extended joint order", 21 entries).  Each tip hangs off the
last joint of its finger.

The 21-keypoint order used for 2-D/3-D keypoints (OpenPose / FreiHAND / MediaPipe)::

    0 wrist; 1-4 thumb CMC, MCP, IP, tip; 5-8 index MCP, PIP, DIP, tip;
    9-12 middle; 13-16 ring; 17-20 pinky
"""

from __future__ import annotations

NUM_JOINTS = 16
NUM_TIPS = 5
NUM_KEYPOINTS = 21
POSE_DIM = 45  # 15 non-root joints x axis-angle (3)

JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)

#: MANO kinematic tree: parent of each of the 16 joints (-1 for the root).
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")

#: MANO joint ids of each finger, proximal to distal.
FINGER_JOINTS: dict[str, tuple[int, int, int]] = {
    "index": (1, 2, 3),
    "middle": (4, 5, 6),
    "pinky": (7, 8, 9),
    "ring": (10, 11, 12),
    "thumb": (13, 14, 15),
}

#: Extended joint id (16..20) of each fingertip, in FINGERS order.
TIP_IDS: dict[str, int] = {f: NUM_JOINTS + i for i, f in enumerate(FINGERS)}

#: Parent of each of the 21 extended joints (16 MANO joints, then 5 tips).
EXTENDED_PARENTS: tuple[int, ...] = PARENTS + tuple(FINGER_JOINTS[f][2] for f in FINGERS)

#: Bones as (parent, child) pairs of extended joint ids: 15 MANO bones then 5 tip bones.
#: Bone ``b`` moves rigidly with the transform of its parent joint ``BONES[b][0]``.
BONES: tuple[tuple[int, int], ...] = tuple(
    (EXTENDED_PARENTS[c], c) for c in range(1, NUM_JOINTS + NUM_TIPS)
)

#: For keypoint k of the 21-keypoint (OpenPose) order, its extended joint id.
KEYPOINT_TO_EXTENDED: tuple[int, ...] = (
    0,
    13, 14, 15, TIP_IDS["thumb"],
    1, 2, 3, TIP_IDS["index"],
    4, 5, 6, TIP_IDS["middle"],
    10, 11, 12, TIP_IDS["ring"],
    7, 8, 9, TIP_IDS["pinky"],
)

KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)

#: Bone names used by the SMPL-H / SMPL-X Blender add-ons for a right hand, per MANO joint.
BLENDER_BONE_NAMES: tuple[str, ...] = tuple("right_" + n for n in JOINT_NAMES)


def children(parents: tuple[int, ...] = PARENTS) -> list[list[int]]:
    """Direct children of every joint of a tree given by its parent list."""
    kids: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    return kids


def descendants(joint: int, parents: tuple[int, ...] = PARENTS) -> set[int]:
    """All joints below ``joint`` in the tree (not including ``joint`` itself)."""
    kids = children(parents)
    out: set[int] = set()
    stack = list(kids[joint])
    while stack:
        j = stack.pop()
        out.add(j)
        stack.extend(kids[j])
    return out
