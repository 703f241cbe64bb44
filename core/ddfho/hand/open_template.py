"""The open hand: ddfho's own skinned right hand, needing no licensed files."""

from __future__ import annotations

import functools

import torch

from ddfho.hand import skeleton
from ddfho.hand.model import HandModel
from ddfho.hand.template_mesh import build_template_mesh, skinning_weights
from ddfho.hand.template_skeleton import rest_extended_joints


@functools.lru_cache(maxsize=1)
def _assets():
    joints = rest_extended_joints()
    verts, faces = build_template_mesh()
    return joints, verts, faces, skinning_weights(verts, faces, joints)


def open_hand(dtype: torch.dtype = torch.float32) -> HandModel:
    """ddfho's open template as a :class:`HandModel` (about 6K vertices, 12K faces).

    Built procedurally on first use (about 2 s) and cached for the process.
    """
    joints, verts, faces, weights = _assets()
    return HandModel(
        name="open-hand",
        v_template=verts,
        faces=faces,
        weights=weights,
        j_template=joints[: skeleton.NUM_JOINTS],
        tip_rest=joints[skeleton.NUM_JOINTS:],
        dtype=dtype,
    )
