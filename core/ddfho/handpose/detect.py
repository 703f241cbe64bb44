"""The detector chain: find one hand's 21 landmarks in a photo, stage by stage.

MediaPipe's first stage, the palm detector, fails on gripping, occluded hands, while
its landmark stage works on a crop centred on the hand at about the right scale.  So:

1. ``whole image``: the landmarker on the whole photo;
2. ``crop search`` (when 1 finds nothing): square windows at several scales over the
   photo, each resized to :data:`CROP_SIZE` pixels; the best-scoring hand wins;
3. ``hand box`` (when the user gives a rough box, tried first): square crops around
   the box at a few margins;
4. ``keypoint net`` (when MediaPipe finds nothing): ddfho's own keypoint network
   (:mod:`~ddfho.handpose.keypoint_net`, trained on our renders) on the whole photo
   (or around the hand box), then on crops re-centred on its keypoints; its hand counts
   when its presence score reaches :data:`NET_MIN_SCORE`.  It is asked before a hand
   smaller than :data:`MIN_HAND_PX` is reported as too small (MediaPipe's small find
   is often a part of a larger gripping hand).

A crop-search hand counts only when a crop re-centred on it finds the same landmarks
again (``_confirm``); the most confident few of each scale are tried.

Whatever other stage finds the hand, a final ``recentre`` pass crops around the found
landmarks (twice their extent) and keeps that result when it finds the hand again:
the landmark model is most accurate on such a crop.  Then, with :data:`NET_REFINES` (off
by default: decided by measurement, docs/handpose.md), the keypoint net is run around
MediaPipe's hand and, when it is sure of a hand there (presence at least
:data:`NET_MIN_SCORE`) and its keypoints lie within :data:`NET_AGREE` hand sizes of
MediaPipe's, its 2-D and 3-D keypoints replace MediaPipe's (the stage keeps its name;
``notes`` say so).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from PIL import Image

from ddfho.errors import DdfhoError
from ddfho.handpose.landmarker import Landmarker, RawHand

STAGES = ("hand box", "whole image", "crop search", "keypoint net")

#: Side (pixels) every crop is resized to before the landmarker sees it.
CROP_SIZE = 256
#: Crop-search window sides as fractions of the photo's shorter side; stride = half a window.
SEARCH_SCALES = (1.0, 0.75, 0.5, 0.35)
#: Margins (crop side / box side) tried around a user's hand box.
BOX_MARGINS = (1.5, 2.0, 1.2, 2.6)
#: Smallest hand (landmark box diagonal, pixels) whose pose is worth fitting.
MIN_HAND_PX = 40.0
#: Crop-search hands confirmed per scale (most confident first), and how far (share of
#: the hand's size) the re-centred crop's landmarks may be from them.
CONFIRM_TRIES = 3
CONFIRM_TOLERANCE = 0.15
CONFIRM_CROPS = (2.0, 1.5, 2.6)  # re-centred crop sides, in landmark extents
#: A photo whose pixel values have less spread than this (0-255 scale) is blank.
BLANK_STD = 2.0
#: The keypoint net's hand counts from this presence probability on.
NET_MIN_SCORE = 0.5
#: Whether the keypoint net replaces MediaPipe's keypoints of a hand it agrees on.  Off:
#: the shipped weights' keypoints are farther from the truth than MediaPipe's on our
#: renders (docs/handpose.md, "How well it works").
NET_REFINES = False
#: Largest mean distance (share of MediaPipe's hand size) between the two detectors'
#: keypoints for the net's to replace MediaPipe's.
NET_AGREE = 0.35
#: Weight of the fit's root-relative 3-D term with the net's 3-D keypoints
#: (:func:`ddfho.handpose.fit.fit_hand` ``weight_3d``; MediaPipe's get the fit's default, 0).
NET_WEIGHT_3D = 0.3


@dataclass
class Detection:
    """One hand found in the photo.

    keypoints_2d: (21, 2) pixels in the photo (ddfho pixel convention).
    world: (21, 3) MediaPipe world landmarks (metres, camera axes, around the hand centre).
    side: "right" | "left" as seen; score: the detector's confidence in [0, 1].
    stage: which stage of :data:`STAGES` found it; crop: the crop (x0, y0, x1, y1)
    the landmarks came from, in photo pixels (the whole photo for "whole image").
    tried: how many landmarker calls it took.  source: "mediapipe" or "keypoint net"
    (whose keypoints these are; ``world`` is then wrist-relative, camera axes, metres).
    weight_3d: the fit's weight of the 3-D term for these ``world`` points (None: the
    fit's default).
    """

    keypoints_2d: np.ndarray
    world: np.ndarray
    side: str
    score: float
    stage: str
    crop: tuple[float, float, float, float]
    tried: int = 0
    notes: list[str] = field(default_factory=list)
    source: str = "mediapipe"
    weight_3d: float | None = None

    @property
    def size_px(self) -> float:
        """Diagonal of the landmarks' bounding box, pixels."""
        return float(np.linalg.norm(self.keypoints_2d.max(0) - self.keypoints_2d.min(0)))


def parse_hand_box(text: str) -> tuple[float, float, float, float]:
    """``"x0,y0,x1,y1"`` (pixels) -> a box; one-line error when malformed."""
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 4 or not (vals[2] > vals[0] and vals[3] > vals[1]):
        raise DdfhoError(f"--hand-box {text!r}: give x0,y0,x1,y1 in pixels with x1 > x0 and y1 > y0")
    return vals  # type: ignore[return-value]


def _crop(image: np.ndarray, box) -> np.ndarray:
    """The square ``box`` (x0, y0, x1, y1 in pixel-edge coordinates; may leave the photo,
    padded black) resized to CROP_SIZE."""
    return np.asarray(Image.fromarray(image).crop(tuple(int(round(v)) for v in box))
                      .resize((CROP_SIZE, CROP_SIZE), Image.BICUBIC))


def _square(cx: float, cy: float, side: float) -> tuple[float, float, float, float]:
    """Integer-edged square of about ``side`` px centred at pixel (cx, cy)."""
    x0, y0 = round(cx + 0.5 - side / 2), round(cy + 0.5 - side / 2)
    s = max(1, round(side))
    return (x0, y0, x0 + s, y0 + s)


def _size(hand: RawHand) -> float:
    """Diagonal (pixels) of a hand's landmark box."""
    return float(np.linalg.norm(hand.keypoints_2d.max(0) - hand.keypoints_2d.min(0)))


def _in_crop(hand: RawHand, box) -> RawHand:
    """A hand found in a crop, moved to photo pixels."""
    scale = (box[2] - box[0]) / CROP_SIZE
    uv = (hand.keypoints_2d + 0.5) * scale + np.array(box[:2]) - 0.5
    return RawHand(uv, hand.world, hand.side, hand.score)


class HandDetector:
    """The chain of :data:`STAGES`; ``detect(image, side=None, hand_box=None, K=None)``.

    keypoint_net: a :class:`~ddfho.handpose.keypoint_net.KeypointPredictor`; None loads
    the shipped weights when first needed (left out when the file is not installed; a
    damaged file is an error); False leaves the keypoint net out (MediaPipe only).
    """

    def __init__(self, landmarker: Landmarker | None = None, keypoint_net=None):
        self.landmarker = landmarker or Landmarker()
        self._net = keypoint_net
        #: What MediaPipe's stages alone found in the last photo (before the keypoint net; None: nothing).
        self.last_mediapipe: Detection | None = None

    @property
    def keypoint_net(self):
        """The keypoint predictor, or None when left out."""
        if self._net is None:
            from ddfho.handpose.keypoint_net import DEFAULT_WEIGHTS, KeypointPredictor

            self._net = KeypointPredictor() if DEFAULT_WEIGHTS.is_file() else False
        return self._net or None

    def _run(self, image, box, side, stage, small: bool = False) -> tuple[Detection | None, int]:
        """The most confident hand (of ``side``) in ``box`` (None: the whole image);
        hands under MIN_HAND_PX are set aside (in ``self._small``) unless ``small``."""
        crop = image if box is None else _crop(image, box)
        hands = [h if box is None else _in_crop(h, box) for h in self.landmarker.detect(crop)]
        if side is not None:
            hands = [h for h in hands if h.side == side]
        full = (0.0, 0.0, float(image.shape[1]), float(image.shape[0]))
        as_det = lambda h: Detection(h.keypoints_2d, h.world, h.side, h.score, stage, box or full)  # noqa: E731
        if not small:
            self._small += [as_det(h) for h in hands if _size(h) < MIN_HAND_PX]
            hands = [h for h in hands if _size(h) >= MIN_HAND_PX]
        if not hands:
            return None, 1
        return as_det(max(hands, key=lambda h: h.score)), 1

    def detect(self, image: np.ndarray, side: str | None = None, hand_box=None, K=None) -> Detection:
        """The most confident hand of ``side`` (None: either) in an (H, W, 3) uint8 photo.

        K: the photo's (3, 3) intrinsics, for the keypoint net's 3-D keypoints (default:
        the default field of view of :mod:`~ddfho.handpose.intrinsics`).
        Raises DdfhoError when the photo is blank, no hand is found, or the hand is
        smaller than :data:`MIN_HAND_PX`.
        """
        if image.ndim != 3 or image.shape[2] < 3:
            raise DdfhoError(f"expected an RGB photo, got an array of shape {image.shape}")
        image = np.ascontiguousarray(image[..., :3])
        if float(image.std()) < BLANK_STD:
            raise DdfhoError("the photo is blank (one flat colour): there is no hand to detect; pass a photo "
                             "showing the hand")
        tried = 0
        found = None
        self.last_mediapipe = None
        self._small: list[Detection] = []
        if hand_box is not None:
            x0, y0, x1, y1 = hand_box
            for margin in BOX_MARGINS:
                found, n = self._run(image, _square((x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5,
                                                    margin * max(x1 - x0, y1 - y0)), side, "hand box")
                tried += n
                if found:
                    break
        if found is None:
            found, n = self._run(image, None, side, "whole image")
            tried += n
        if found is None:
            found, n = self._search(image, side)
            tried += n
        K = _guess_K(image) if K is None else np.asarray(K, dtype=np.float64)
        if found is None and self.keypoint_net is not None:
            # before the tiny-hand verdict: MediaPipe's small find is often a part of a
            # larger gripping hand that the net sees whole
            found = self._net_hand(image, K, side or "right", hand_box)
            if found is not None:
                found.tried = tried
                return found
        tiny = self._tiny_hand(image) if found is None else None
        if tiny is not None:
            raise DdfhoError(f"the only hand found is {tiny.size_px:.0f} px across; at least {MIN_HAND_PX:.0f} px "
                             "are needed for its pose: use a photo where the hand is larger, or crop it")
        if found is None:
            which = f"{side} hand" if side else "hand"
            hint = "" if hand_box is not None else " or give a rough box around it (--hand-box x0,y0,x1,y1)"
            raise DdfhoError(f"no {which} found in the photo (tried {tried} crops); check the photo shows the "
                             f"{which}{' (or change --side)' if side else ''}{hint}")
        found.tried = tried
        found = found if found.stage == "crop search" else self._recentre(image, found)
        self.last_mediapipe = replace(found, notes=list(found.notes))
        return self._refine(image, K, found) if NET_REFINES and self.keypoint_net is not None else found

    def _net_hand(self, image, K, side, box) -> Detection | None:
        """Stage "keypoint net": its hand when sure (presence) and large enough, else None."""
        hand = self.keypoint_net.predict(image, K, side=side, start=box)
        det = Detection(hand.keypoints_2d, hand.keypoints_3d, side, hand.score, "keypoint net", hand.crop,
                        source="keypoint net", weight_3d=NET_WEIGHT_3D)
        if hand.score < NET_MIN_SCORE or det.size_px < MIN_HAND_PX:
            return None
        det.notes.append(f"found by the keypoint net (presence {hand.score:.2f}) after MediaPipe found nothing; "
                         "its keypoints are rough (docs/handpose.md): check the overlay")
        return det

    def _refine(self, image, K, found: Detection) -> Detection:
        """MediaPipe's hand with the keypoint net's keypoints when the net agrees (module docstring)."""
        lo, hi = found.keypoints_2d.min(0), found.keypoints_2d.max(0)
        hand = self.keypoint_net.predict(image, K, side=found.side, start=(*(lo + 0.5), *(hi + 0.5)))
        gap = float(np.linalg.norm(hand.keypoints_2d - found.keypoints_2d, axis=1).mean())
        if hand.score < NET_MIN_SCORE or gap > NET_AGREE * found.size_px:
            found.notes.append(f"the keypoint net disagreed (presence {hand.score:.2f}, {gap:.0f} px from MediaPipe's "
                               "landmarks); kept MediaPipe's")
            return found
        found.notes.append(f"keypoints from the keypoint net (presence {hand.score:.2f}, {gap:.0f} px from "
                           "MediaPipe's landmarks)")
        found.keypoints_2d, found.world, found.crop = hand.keypoints_2d, hand.keypoints_3d, hand.crop
        found.source, found.weight_3d = "keypoint net", NET_WEIGHT_3D
        return found

    def _search(self, image, side) -> tuple[Detection | None, int]:
        """Windows of each scale, largest first; a scale's hands, most confident first,
        must be confirmed by a re-centred crop (:meth:`_confirm`): on our renders most
        unconfirmed crop-search hands were parts of the hand or the object taken for a
        hand (2-D errors of 40-80 px)."""
        h, w = image.shape[:2]
        tried = 0
        for frac in SEARCH_SCALES:
            side_px = frac * min(h, w)
            if side_px < MIN_HAND_PX:
                break
            found = []
            nx = max(1, int(np.ceil((w - side_px) / (side_px / 2))) + 1)
            ny = max(1, int(np.ceil((h - side_px) / (side_px / 2))) + 1)
            for cy in np.linspace(side_px / 2, h - side_px / 2, ny) - 0.5:
                for cx in np.linspace(side_px / 2, w - side_px / 2, nx) - 0.5:
                    got, n = self._run(image, _square(cx, cy, side_px), side, "crop search")
                    tried += n
                    if got:
                        found.append(got)
            for cand in sorted(found, key=lambda d: -d.score)[:CONFIRM_TRIES]:
                confirmed = self._confirm(image, cand)
                tried += len(CONFIRM_CROPS)
                if confirmed is not None:
                    confirmed.notes.append("confirmed by a re-centred crop")
                    return confirmed, tried
        return None, tried

    def _tiny_hand(self, image) -> Detection | None:
        """A confirmed one of the too-small hands set aside (most are not hands)."""
        for cand in sorted(self._small, key=lambda d: -d.score)[:CONFIRM_TRIES]:
            if self._confirm(image, cand, small=True) is not None:
                return cand
        return None

    def _confirm(self, image, found: Detection, small: bool = False) -> Detection | None:
        """The landmarks of a crop re-centred on ``found`` when they agree with it (mean
        distance under :data:`CONFIRM_TOLERANCE` of the hand's size), else None."""
        lo, hi = found.keypoints_2d.min(0), found.keypoints_2d.max(0)
        c = (lo + hi) / 2
        for factor in CONFIRM_CROPS:
            again, _ = self._run(image, _square(c[0], c[1], factor * float((hi - lo).max())), found.side, found.stage,
                                 small)
            if again is None:
                continue
            gap = float(np.linalg.norm(again.keypoints_2d - found.keypoints_2d, axis=1).mean())
            if gap <= CONFIRM_TOLERANCE * found.size_px:
                return again
        return None

    def _recentre(self, image, found: Detection) -> Detection:
        lo, hi = found.keypoints_2d.min(0), found.keypoints_2d.max(0)
        c = (lo + hi) / 2
        box = _square(c[0], c[1], 2.0 * float((hi - lo).max()))
        again, _ = self._run(image, box, found.side, found.stage)
        found.tried += 1
        if again is None:
            found.notes.append("the re-centred crop found no hand; kept the first landmarks")
            return found
        again.tried = found.tried
        return again


def _guess_K(image: np.ndarray) -> np.ndarray:
    """K of a photo of unknown camera: the default field of view (:mod:`~ddfho.handpose.intrinsics`)."""
    import math

    from ddfho.handpose.intrinsics import DEFAULT_FOV_DEG, k_from_focal

    h, w = image.shape[:2]
    return k_from_focal((max(w, h) / 2) / math.tan(math.radians(DEFAULT_FOV_DEG) / 2), w, h)
