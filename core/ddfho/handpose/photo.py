"""A photo -> a fitted hand pose: detection (:mod:`~ddfho.handpose.detect`) then
fitting (:mod:`~ddfho.handpose.fit`); the one implementation behind
``ddfho hand detect``, ``ddfho reconstruct`` without ``--hand``, and the Blender
add-on's Detect Hand.

The result is a hand pose file (:mod:`ddfho.hand.pose_file`) with these entries added
(``ddfho reconstruct --hand`` ignores them):

- ``keypoints_3d``: (21, 3) the fitted hand's keypoints, OpenCV camera frame, metres,
  21-keypoint order (:mod:`ddfho.hand.skeleton`);
- ``keypoints_2d``: (21, 2) their projection, pixels;
- ``confidence``: the detector's score in [0, 1];
- ``K``: the (3, 3) intrinsics used (so reconstruction can use the same);
- ``detector``: how it was found (stage, crop, calls, where K came from, the fit's
  mean reprojection error in pixels).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError


def pose_record(image: np.ndarray, K: np.ndarray, side: str | None = None, hand_box=None, detector=None,
                hand=None, k_source: str = "camera file") -> dict:
    """The pose file contents (a JSON-ready dict) for the hand in ``image`` (H, W, 3) uint8.

    side: "right" | "left" | None (as the detector labels it); hand_box: optional
    (x0, y0, x1, y1) pixels; detector: a reusable :class:`~ddfho.handpose.detect.HandDetector`.
    Raises DdfhoError when no usable hand is found.
    """
    from ddfho.handpose.detect import HandDetector
    from ddfho.handpose.fit import fit_hand

    if side not in (None, "right", "left"):
        raise DdfhoError(f"side must be 'right' or 'left', got {side!r}")
    det = (detector or HandDetector()).detect(image, side=side, hand_box=hand_box, K=K)
    extra = {} if det.weight_3d is None else {"weight_3d": det.weight_3d}
    fit = fit_hand(det.keypoints_2d, K, world=det.world, side=det.side, hand=hand, **extra)
    r = lambda a: [float(x) for x in np.asarray(a).reshape(-1)]  # noqa: E731
    return {
        "side": fit.side,
        "pose": r(fit.pose),
        "global_orient": r(fit.global_orient),
        "transl": r(fit.transl),
        "keypoints_3d": [r(p) for p in fit.keypoints_3d],
        "keypoints_2d": [r(p) for p in fit.keypoints_2d],
        "confidence": float(det.score),
        "K": [r(row) for row in np.asarray(K, dtype=np.float64)],
        "detector": {
            "stage": det.stage,
            "keypoints_from": det.source,
            "crop": r(det.crop),
            "landmarker_calls": int(det.tried),
            "detected_keypoints_2d": [r(p) for p in det.keypoints_2d],
            "reprojection_px": float(fit.reprojection_px),
            "K_source": k_source,
            "notes": list(det.notes),
        },
    }


def reconstruction_pose(image: np.ndarray, K: np.ndarray) -> dict:
    """:func:`pose_record` for ``ddfho reconstruct`` without ``--hand``: its errors say
    how to give the hand instead."""
    try:
        return pose_record(image, K)
    except DdfhoError as exc:
        raise DdfhoError(f"{exc}; or pass --hand H.json (ddfho hand detect --hand-box ... -o H.json writes one, "
                         "docs/handpose.md)") from None


def photo_camera(image_path, width: int, height: int, camera_json=None, focal=None) -> tuple[np.ndarray, str]:
    """(K, its source) for a photo: the camera file, else --focal / EXIF / default FOV."""
    if camera_json is not None:
        if focal is not None:
            raise DdfhoError("give either --camera or --focal, not both (the camera file holds the focal length)")
        from ddfho.recon.inputs import read_camera

        return read_camera(Path(camera_json), width, height), f"camera file {camera_json}"
    from ddfho.handpose.intrinsics import photo_intrinsics

    return photo_intrinsics(image_path, width, height, focal)


def photo_camera_or_pose_k(image_path, width: int, height: int, camera_json=None, hand_json=None) -> np.ndarray:
    """K for reconstruction: the camera file; else the K a detected pose file records
    (``ddfho hand detect`` wrote it); else EXIF / the default field of view."""
    if camera_json is None and hand_json is not None:
        from ddfho.hand.pose_file import read_json_object
        from ddfho.recon.inputs import camera_from_dict

        data = read_json_object(hand_json, "hand pose")
        if "K" in data:
            return camera_from_dict({"K": data["K"]}, width, height, f"the K of hand pose file {hand_json}")
    return photo_camera(image_path, width, height, camera_json)[0]


def detect_photo(image_path, camera_json=None, side=None, hand_box=None, focal=None, output=None,
                 overlay=None, detector=None) -> dict:
    """Read a photo (and a camera file), detect and fit its hand, write the pose file
    ``output`` and the ``overlay`` picture when given; returns the record."""
    from ddfho.data.transforms import load_rgb

    img = load_rgb(image_path)
    K, source = photo_camera(image_path, img.shape[1], img.shape[0], camera_json, focal)
    record = pose_record(img, K, side=side, hand_box=hand_box, detector=detector, k_source=source)
    if output is not None:
        write_json(output, record)
    if overlay is not None:
        from ddfho.handpose.overlay import draw_overlay

        draw_overlay(img, record, overlay)
    return record


def write_json(path, data: dict) -> Path:
    """Write ``data`` as JSON atomically."""
    from ddfho.io_utils import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(data, indent=1))
    return path
