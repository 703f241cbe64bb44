"""Hand pose files (JSON), as `ddfho hand export --pose-file` and `ddfho reconstruct
--hand` read them::

    {"pose": [45 numbers], "global_orient": [3], "transl": [3], "betas": [...], "side": "right" | "left"}

Only ``pose`` is required; the pose is MANO's convention (zero = flat hand) in the
OpenCV camera frame, metres and radians (docs/conventions.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError

_KEYS = {"pose", "global_orient", "transl", "betas", "side"}
#: Entries a detected pose file (``ddfho hand detect``, docs/handpose.md) adds; read past.
_INFO_KEYS = {"keypoints_3d", "keypoints_2d", "confidence", "K", "detector"}


def read_json_object(path: str | Path, what: str) -> dict:
    """A JSON object from ``path``, with one-line errors for missing or broken files."""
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


def read_pose_file(path: str | Path) -> dict:
    """``{"side", "pose" (45,), "global_orient" (3,), "transl" (3,), "betas" or None}`` as float64 arrays."""
    return pose_from_dict(read_json_object(path, "hand pose"), f"hand pose file {path}")


def pose_from_dict(data, where: str = "hand pose") -> dict:
    """A hand pose given as a JSON-like object (as in a pose file), checked; ``where``
    names its source in the error messages.  Returns what :func:`read_pose_file` does."""
    if not isinstance(data, dict):
        raise DdfhoError(f"{where} must be a JSON object")
    if "pose" not in data:
        raise DdfhoError(f"{where} needs a 'pose' entry (45 numbers) and optional 'global_orient', "
                         "'transl' (3 numbers each), 'betas' and 'side' ('right' or 'left')")
    unknown = set(data) - _KEYS - _INFO_KEYS
    if unknown:
        raise DdfhoError(f"{where} has unknown entries {sorted(unknown)}; allowed: "
                         f"{', '.join(sorted(_KEYS))}")
    side = data.get("side", "right")
    if side not in ("right", "left"):
        raise DdfhoError(f"{where}: side must be 'right' or 'left', got {side!r}")
    out: dict = {"side": side, "betas": None}
    for key, size in (("pose", 45), ("global_orient", 3), ("transl", 3)):
        try:
            a = np.asarray(data.get(key, [0.0] * size), dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DdfhoError(f"{where}: '{key}' must be a list of numbers ({exc})") from None
        if a.shape != (size,):
            raise DdfhoError(f"{where}: '{key}' has {a.size} values, expected {size}")
        out[key] = a
    if data.get("betas") is not None:
        try:
            out["betas"] = np.asarray(data["betas"], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise DdfhoError(f"{where}: 'betas' must be a list of numbers ({exc})") from None
    if not all(np.isfinite(v).all() for v in out.values() if isinstance(v, np.ndarray)):
        raise DdfhoError(f"{where} contains NaN or infinite values")
    return out
