"""MediaPipe's hand landmarker (Tasks API) on the models its 0.10.21 wheel bundles.

MediaPipe 0.10.21 is the last release whose wheel carries the hand models
(``mediapipe/modules/palm_detection/palm_detection_full.tflite`` and
``mediapipe/modules/hand_landmark/hand_landmark_full.tflite``).  The Tasks API's
``HandLandmarker`` loads a ``.task`` bundle: a zip of those two files named
``hand_detector.tflite`` and ``hand_landmarks_detector.tflite``.  The bundle is built
in memory from the installed wheel (nothing is downloaded) and passed as a buffer.

The Tasks API labels handedness as seen in the image (a right hand is "Right"),
unlike the legacy ``mp.solutions.hands``, which assumes a mirrored selfie image.
"""

from __future__ import annotations

import functools
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError

INSTALL_HINT = ("hand detection needs MediaPipe 0.10.21 (the last release with bundled hand models): "
                "pip install 'ddfho[handpose]'  (or: pip install mediapipe==0.10.21 'opencv-contrib-python<4.12')")

#: Inside the mediapipe package: (file in the .task bundle, bundled model path).
_MODELS = (("hand_detector.tflite", "modules/palm_detection/palm_detection_full.tflite"),
           ("hand_landmarks_detector.tflite", "modules/hand_landmark/hand_landmark_full.tflite"))


def import_mediapipe():
    """The ``mediapipe`` module, or a DdfhoError carrying the install hint."""
    try:
        import mediapipe
    except ImportError:
        raise DdfhoError(INSTALL_HINT) from None
    return mediapipe


def task_bundle(mp_root: Path) -> bytes:
    """The ``.task`` zip (bytes) made of the two bundled models under ``mp_root``."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        for name, rel in _MODELS:
            path = mp_root / rel
            if not path.is_file():
                raise DdfhoError(f"the installed mediapipe has no {rel} (only 0.10.21 and older bundle the hand "
                                 f"models); {INSTALL_HINT}")
            z.write(path, name)
    return buf.getvalue()


@dataclass
class RawHand:
    """One hand the landmarker found in one image (the image it was given).

    keypoints_2d: (21, 2) pixels, ddfho's pixel convention (centre of the top-left
        pixel at (0, 0)), the 21-keypoint order (MediaPipe's order is the same).
    world: (21, 3) MediaPipe's world landmarks: metres, origin near the hand's centre,
        axes of the camera (x right, y down, z away), depth roughly estimated.
    side: "right" or "left", as seen.
    score: handedness confidence in [0, 1] (the Tasks API's per-hand score).
    """

    keypoints_2d: np.ndarray
    world: np.ndarray
    side: str
    score: float


class Landmarker:
    """A reusable hand landmarker; ``detect(image)`` -> list of :class:`RawHand`.

    min_confidence: the palm-detection and hand-presence thresholds (MediaPipe's
    default is 0.5; lower finds more gripping hands and more false hands).
    """

    def __init__(self, min_confidence: float = 0.2, num_hands: int = 2):
        mp = import_mediapipe()
        self._mp = mp
        vision = mp.tasks.vision
        options = vision.HandLandmarkerOptions(
            base_options=mp.tasks.BaseOptions(model_asset_buffer=_bundle(Path(mp.__file__).parent)),
            running_mode=vision.RunningMode.IMAGE, num_hands=num_hands,
            min_hand_detection_confidence=min_confidence, min_hand_presence_confidence=min_confidence)
        self._impl = vision.HandLandmarker.create_from_options(options)

    def detect(self, image: np.ndarray) -> list[RawHand]:
        """Hands in an (H, W, 3) uint8 RGB image."""
        h, w = image.shape[:2]
        frame = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=np.ascontiguousarray(image[..., :3]))
        result = self._impl.detect(frame)
        hands = []
        for lms, world, handed in zip(result.hand_landmarks, result.hand_world_landmarks, result.handedness):
            # normalised coordinates run from the image's left/top edge (0) to its right/bottom edge (1)
            uv = np.array([[p.x * w - 0.5, p.y * h - 0.5] for p in lms], dtype=np.float64)
            xyz = np.array([[p.x, p.y, p.z] for p in world], dtype=np.float64)
            cat = handed[0]
            hands.append(RawHand(uv, xyz, cat.category_name.lower(), float(cat.score)))
        return hands

    def close(self) -> None:
        self._impl.close()


@functools.lru_cache(maxsize=1)
def _bundle(mp_root: Path) -> bytes:
    return task_bundle(mp_root)
