"""The open hand: ddfho's own skinned right hand, needing no licensed files.

The hand is read from the shipped rig asset (:mod:`ddfho.hand.rig_asset`), the one
source of its mesh, skin weights and joints for training, rendering, reconstruction
and the Blender add-on alike.  It is not rebuilt at run time: the builder
(:func:`build_from_source`: marching cubes, smoothing, quadric decimation) gives
vertices that differ by up to about half a millimetre between CPUs, which would make
renders and the add-on's rig differ from machine to machine.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from ddfho.hand import skeleton, template_mesh, template_skeleton
from ddfho.hand.model import HandModel


def build_from_source() -> dict[str, np.ndarray]:
    """Build the open hand from its procedural definition (about 3 s; needs scikit-image).

    Only :mod:`ddfho.hand.rig_asset` calls this, to regenerate the shipped asset
    after a change to the template.

    Returns:
        ``joints`` (21, 3) float64 rest extended joints (16 MANO joints, then the 5
        tips); ``verts`` (V, 3) float64 rest vertices; ``faces`` (F, 3) int64;
        ``weights`` (V, 16) float64 skin weights.  Hand frame, metres.
    """
    joints = template_skeleton.rest_extended_joints()
    verts, faces = template_mesh.build_template_mesh()
    weights = template_mesh.skinning_weights(verts, faces, joints)
    return {"joints": joints, "verts": verts, "faces": faces, "weights": weights}


@functools.lru_cache(maxsize=1)
def _asset() -> dict[str, np.ndarray]:
    from ddfho.hand.rig_asset import load_rig_asset

    return load_rig_asset()


def open_hand(dtype: torch.dtype = torch.float32) -> HandModel:
    """ddfho's open template as a :class:`HandModel` (6,002 vertices, 12,000 faces)."""
    a = _asset()
    return HandModel(
        name="open-hand",
        v_template=a["vertices"],
        faces=a["faces"].astype(np.int64),
        weights=a["weights"],
        j_template=a["joints"][: skeleton.NUM_JOINTS],
        tip_rest=a["joints"][skeleton.NUM_JOINTS:],
        dtype=dtype,
    )
