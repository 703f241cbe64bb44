"""The hand pose an evaluation gives the model: the sample's true pose (``ddfho evaluate
--hand true``, the default) or the pose detected in the sample's photo (``--hand
detected``), the paper's "predicted hand pose" protocol.

``detected`` runs, per sample, exactly what ``ddfho hand detect --image rgb.png --camera
cam.json`` runs (:func:`ddfho.handpose.photo.pose_record`: the detector chain, then the
fit; the sample's K as the camera; the side as the detector sees it), and the fitted
side, global rotation, articulation and translation replace the true ones (betas: none,
as the fit has none).  The prediction is still scored in the *true* hand frame, so a
misplaced hand counts in full.

A sample where no hand is found (or its fit fails) still counts, so the figures cannot
improve by dropping hard samples: it is scored as an empty prediction, like a sample
where the model finds no object (F = 0 at every threshold; Chamfer distance infinite:
left out of the CD means and counted in ``n_cd_inf``; no normal angle).

Keypoint errors: the fitted hand's 21 keypoints against the sample's true ones
(``meta.json``'s ``hand.keypoints_3d``, else the true pose's keypoints), OpenCV camera
frame, mean over the keypoints, millimetres; root-relative = both wrists moved to the
origin.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ddfho.errors import DdfhoError

HAND_SOURCES = ("true", "detected")

#: Per-sample columns a ``detected`` evaluation adds (None where they do not apply).
ROW_KEYS = ("hand_found", "hand_side", "hand_stage", "hand_keypoints_from", "hand_confidence",
            "keypoints_rootrel_mm", "keypoints_abs_mm", "hand_error")


def check_hand_source(source: str, pose_noise: float) -> str:
    """``source`` if it is one of :data:`HAND_SOURCES` and fits with ``pose_noise``."""
    if source not in HAND_SOURCES:
        raise DdfhoError(f"hand source must be one of {', '.join(HAND_SOURCES)}, got {source!r}")
    if source == "detected" and pose_noise:
        raise DdfhoError("--pose-noise perturbs the true hand pose; drop it when evaluating with --hand detected")
    return source


def true_keypoints(rec, hand) -> np.ndarray:
    """(21, 3) the record's true hand keypoints, camera frame, metres: the sample's stored
    ``keypoints_3d`` when it has them, else those of its true pose on ``hand``."""
    stored = rec.info.get("meta", {}).get("hand", {}).get("keypoints_3d") if isinstance(rec.info, dict) else None
    if stored is not None:
        return np.asarray(stored, dtype=np.float64).reshape(21, 3)
    import torch

    from ddfho.data.record import mirror_record
    from ddfho.hand.mirror import mirror_points

    right = mirror_record(rec) if rec.side == "left" else rec
    dt = hand.v_template.dtype
    t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=dt)  # noqa: E731
    betas = None
    if right.betas is not None and hand.num_betas:
        betas = t(np.asarray(right.betas)[: hand.num_betas])[None]
    with torch.no_grad():
        kp = hand(global_orient=t(right.global_orient), pose=t(right.pose), transl=t(right.transl), betas=betas,
                  vertices=False).keypoints[0].double().numpy()
    return mirror_points(kp) if rec.side == "left" else kp


def keypoint_errors_mm(fitted: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    """(root-relative, absolute) mean keypoint distance in mm of two (21, 3) sets (metres)."""
    fitted, true = np.asarray(fitted, dtype=np.float64), np.asarray(true, dtype=np.float64)
    rootrel = np.linalg.norm((fitted - fitted[0]) - (true - true[0]), axis=1).mean()
    return 1e3 * float(rootrel), 1e3 * float(np.linalg.norm(fitted - true, axis=1).mean())


class DetectedHands:
    """Replaces each record's hand by the one detected and fitted in its photo.

    detector: a :class:`ddfho.handpose.detect.HandDetector` (made here when None; a
    missing mediapipe gives its install hint now, before any sample);
    hand: the hand model to fit (None: the open hand, as ``ddfho hand detect``).
    """

    def __init__(self, detector=None, hand=None):
        if detector is None:
            from ddfho.handpose.detect import HandDetector

            detector = HandDetector()
        self.detector = detector
        self.hand = hand

    def observe(self, rec, truth_hand) -> tuple[object | None, dict]:
        """(the record with the detected pose, or None when no hand was found; the
        row's :data:`ROW_KEYS`).  ``truth_hand``: the dataset's hand model, for true
        keypoints a sample does not store."""
        from ddfho.handpose.photo import pose_record

        row = dict.fromkeys(ROW_KEYS)
        row["hand_found"] = 0
        try:
            found = pose_record(np.asarray(rec.image), np.asarray(rec.K, dtype=np.float64), detector=self.detector,
                                hand=self.hand)
        except DdfhoError as exc:
            row["hand_error"] = str(exc)
            return None, row
        rootrel, absolute = keypoint_errors_mm(found["keypoints_3d"], true_keypoints(rec, truth_hand))
        d = found["detector"]
        row.update(hand_found=1, hand_side=found["side"], hand_stage=d["stage"],
                   hand_keypoints_from=d.get("keypoints_from", "mediapipe"), hand_confidence=float(found["confidence"]),
                   keypoints_rootrel_mm=rootrel, keypoints_abs_mm=absolute)
        observed = replace(rec, side=found["side"], global_orient=np.asarray(found["global_orient"]),
                           pose=np.asarray(found["pose"]), transl=np.asarray(found["transl"]), betas=None)
        return observed, row


def detection_summary(rows: list[dict]) -> dict:
    """Detection rate, each stage's share of the detections, keypoint errors (mean and
    median over the samples with a hand found) and how the others were scored."""
    n = len(rows)
    found = [r for r in rows if r.get("hand_found")]
    stages = _counts(str(r["hand_stage"]) for r in found)
    out = {
        "samples": n, "found": len(found), "detection_rate": len(found) / n if n else float("nan"),
        "stages": stages, "stage_shares": {k: v / len(found) for k, v in stages.items()},
        "sides": {s: sum(r["hand_side"] == s for r in found) for s in ("right", "left")},
        "keypoints_from": _counts(r.get("hand_keypoints_from") or "mediapipe" for r in found),
        "not_found_scored_as": "an empty prediction: F = 0; CD infinite, left out of the CD means (n_cd_inf)",
    }
    for key in ("keypoints_rootrel_mm", "keypoints_abs_mm"):
        vals = [float(r[key]) for r in found]
        out[key] = {"mean": float(np.mean(vals)) if vals else float("nan"),
                    "median": float(np.median(vals)) if vals else float("nan")}
    return out


def _counts(values) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return out


def detection_markdown(s: dict) -> str:
    """The report's section on the detected hands."""
    stages = ", ".join(f"{k} {v} ({100 * s['stage_shares'][k]:.0f} %)" for k, v in s["stages"].items()) or "none"
    kr, ka = s["keypoints_rootrel_mm"], s["keypoints_abs_mm"]
    return "\n".join([
        "## Detected hand pose", "",
        f"The model was given the hand pose detected and fitted in each photo (`ddfho hand detect`), not the "
        f"true one. A hand was found in {s['found']} of {s['samples']} samples "
        f"({100 * s['detection_rate']:.1f} %); the other {s['samples'] - s['found']} are scored as "
        f"{s['not_found_scored_as']}.", "",
        f"- Stages (share of the detections): {stages}.",
        f"- Sides as detected: right {s['sides']['right']}, left {s['sides']['left']}; keypoints from: "
        + (", ".join(f"{k} {v}" for k, v in s["keypoints_from"].items()) or "none") + ".",
        f"- Keypoint error of the fitted hand (samples with a hand found), mean / median: root-relative "
        f"{kr['mean']:.1f} / {kr['median']:.1f} mm, absolute {ka['mean']:.1f} / {ka['median']:.1f} mm.", ""])
