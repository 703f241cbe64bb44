"""Model inputs from what a user has: an image, a hand pose and a camera (JSON files).

Hand JSON (docs/conventions.md): ``{"pose": [45], "global_orient": [3], "transl": [3],
"betas": [...] (MANO only), "side": "right" | "left"}`` in the OpenCV camera frame.
Camera JSON: ``{"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]}`` or
``{"fx", "fy", "cx", "cy"}``, optional ``"width"``/``"height"`` of the image it
belongs to (checked against the image).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError


def _read_json(path: Path, what: str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"{what} file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DdfhoError(f"{what} file {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise DdfhoError(f"{what} file {path} must hold a JSON object")
    return data


def read_camera(path: Path, width: int, height: int) -> np.ndarray:
    """(3, 3) K from a camera JSON, checked against the image size."""
    data = _read_json(path, "camera")
    try:
        if "K" in data:
            K = np.asarray(data["K"], dtype=np.float64)
        else:
            K = np.array([[data["fx"], 0.0, data["cx"]], [0.0, data["fy"], data["cy"]], [0.0, 0.0, 1.0]], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise DdfhoError(f"camera file {path} needs 'K' (3x3) or fx, fy, cx, cy ({exc})") from None
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DdfhoError(f"camera file {path}: K must be a finite 3x3 matrix with positive focal lengths")
    for key, size in (("width", width), ("height", height)):
        if key in data and int(data[key]) != size:
            raise DdfhoError(f"camera file {path} is for an image {key} of {data[key]} px but the image has {size} px; "
                             "scale K to the image or pass the matching image")
    return K


def read_hand(path: Path) -> dict:
    data = _read_json(path, "hand pose")
    if "pose" not in data:
        raise DdfhoError(f"hand pose file {path} needs 'pose' (45 numbers), optional 'global_orient', 'transl', "
                         "'betas', 'side'")
    side = data.get("side", "right")
    if side not in ("right", "left"):
        raise DdfhoError(f"hand pose file {path}: side must be 'right' or 'left', got {side!r}")
    try:
        out = {"side": side,
               "pose": np.asarray(data["pose"], dtype=np.float64).reshape(45),
               "global_orient": np.asarray(data.get("global_orient", [0, 0, 0]), dtype=np.float64).reshape(3),
               "transl": np.asarray(data.get("transl", [0, 0, 0]), dtype=np.float64).reshape(3),
               "betas": None if data.get("betas") is None else np.asarray(data["betas"], dtype=np.float64)}
    except (TypeError, ValueError) as exc:
        raise DdfhoError(f"hand pose file {path}: pose must have 45 numbers, global_orient and transl 3 ({exc})") from None
    if not all(np.isfinite(v).all() for v in out.values() if isinstance(v, np.ndarray)):
        raise DdfhoError(f"hand pose file {path} contains NaN or infinite values")
    return out


def inference_item(image, K: np.ndarray, hand_pose: dict, cfg, hand=None) -> tuple[dict, dict]:
    """Model inputs for one photo: (item, by-products).  ``image`` is a path or an
    (H, W, 3) uint8 array; by-products include ``mirrored`` for left hands."""
    from ddfho.data.items import ItemBuilder, Record
    from ddfho.data.transforms import load_rgb

    img = load_rgb(image) if isinstance(image, (str, Path)) else np.asarray(image)

    def no_mesh():
        raise DdfhoError("internal error: reconstruction inputs have no object mesh")

    rec = Record(index=0, image=img, K=K, side=hand_pose["side"], global_orient=hand_pose["global_orient"],
                 pose=hand_pose["pose"], transl=hand_pose["transl"], mesh=no_mesh, object_to_camera=np.eye(4),
                 betas=hand_pose.get("betas"))
    item, ex = ItemBuilder(cfg, hand=hand).inputs(rec)
    ex["mirrored"] = hand_pose["side"] == "left"
    return item, ex
