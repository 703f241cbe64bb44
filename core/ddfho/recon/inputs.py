"""Model inputs from what a user has: an image, a hand pose and a camera (JSON files).

Hand JSON (:mod:`ddfho.hand.pose_file`, docs/conventions.md): ``{"pose": [45],
"global_orient": [3], "transl": [3], "betas": [...] (MANO only), "side": "right" |
"left"}`` in the OpenCV camera frame.
Camera JSON: ``{"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]}`` or
``{"fx", "fy", "cx", "cy"}``, optional ``"width"``/``"height"`` of the image it
belongs to (checked against the image).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.hand.pose_file import read_json_object


def read_camera(path: Path, width: int, height: int) -> np.ndarray:
    """(3, 3) K from a camera JSON, checked against the image size."""
    return camera_from_dict(read_json_object(path, "camera"), width, height, f"camera file {path}")


def camera_from_dict(data: dict, width: int, height: int, where: str = "camera") -> np.ndarray:
    """(3, 3) K from a camera JSON object (as in a camera file), checked against the
    image size; ``where`` names its source in the error messages."""
    if not isinstance(data, dict):
        raise DdfhoError(f"{where} must be a JSON object with 'K' (3x3) or fx, fy, cx, cy")
    try:
        if "K" in data:
            K = np.asarray(data["K"], dtype=np.float64)
        else:
            K = np.array([[data["fx"], 0.0, data["cx"]], [0.0, data["fy"], data["cy"]], [0.0, 0.0, 1.0]], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise DdfhoError(f"{where} needs 'K' (3x3) or fx, fy, cx, cy ({exc})") from None
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DdfhoError(f"{where}: K must be a finite 3x3 matrix with positive focal lengths")
    for key, size in (("width", width), ("height", height)):
        if key in data and int(data[key]) != size:
            raise DdfhoError(f"{where} is for an image {key} of {data[key]} px but the image has {size} px; "
                             "scale K to the image or pass the matching image")
    return K


def inference_item(image, K: np.ndarray, hand_pose: dict, cfg, hand=None) -> tuple[dict, dict]:
    """Model inputs for one photo: (item, by-products).  ``image`` is a path or an
    (H, W, 3) uint8 array; by-products include ``mirrored`` for left hands, ``record``
    (the input as the model saw it: mirrored for left hands) and ``builder``."""
    from ddfho.data.items import ItemBuilder, Record
    from ddfho.data.transforms import load_rgb

    img = load_rgb(image) if isinstance(image, (str, Path)) else np.asarray(image)

    def no_mesh():
        raise DdfhoError("internal error: reconstruction inputs have no object mesh")

    rec = Record(index=0, image=img, K=K, side=hand_pose["side"], global_orient=hand_pose["global_orient"],
                 pose=hand_pose["pose"], transl=hand_pose["transl"], mesh=no_mesh, object_to_camera=np.eye(4),
                 betas=hand_pose.get("betas"))
    builder = ItemBuilder(cfg, hand=hand)
    item, ex = builder.inputs(rec)
    ex["mirrored"] = hand_pose["side"] == "left"
    ex["builder"] = builder
    return item, ex


def hand_mesh_of(ex: dict) -> tuple[np.ndarray, np.ndarray]:
    """The posed hand of :func:`inference_item`'s by-products in the normalised frame
    (vertices (V, 3), faces (F, 3)), as the model saw it (left hands mirrored)."""
    from ddfho.recon.hygiene import hand_mesh_normalised

    return hand_mesh_normalised(ex["builder"], ex["record"])
