"""Hand detection on real images with MediaPipe's bundled models: a rendered hand is
found and fitted; blank, hand-less and tiny-hand photos get one-line errors; a missing
mediapipe gives the install hint; K without a camera file."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ddfho.errors import DdfhoError

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def detector():
    from ddfho.handpose.detect import HandDetector

    return HandDetector()


@pytest.fixture(scope="module")
def truth():
    return json.loads((DATA / "hand.json").read_text())


def _photo():
    return np.asarray(Image.open(DATA / "hand.png").convert("RGB"))


def test_rendered_hand_is_found_and_fitted(detector, truth, hand64):
    from ddfho.handpose.photo import pose_record

    K = np.asarray(truth["camera"]["K"])
    rec = pose_record(_photo(), K, detector=detector, hand=hand64)
    assert rec["side"] == "right" and rec["confidence"] > 0.5
    assert rec["detector"]["stage"] in ("whole image", "crop search")
    true2 = np.asarray(truth["hand"]["keypoints_2d"])
    det2 = np.asarray(rec["detector"]["detected_keypoints_2d"])
    assert np.linalg.norm(det2 - true2, axis=1).mean() < 15.0  # pixels, 256 px render (measured 8)
    k3, t3 = np.asarray(rec["keypoints_3d"]), np.asarray(truth["hand"]["keypoints_3d"])
    rootrel = np.linalg.norm((k3 - k3[0]) - (t3 - t3[0]), axis=1).mean()
    assert rootrel < 0.04  # metres (measured 27 mm: MediaPipe's landmarks on our hand, docs/handpose.md)
    assert rec["detector"]["reprojection_px"] < 5.0
    np.testing.assert_allclose(rec["K"], K)


def test_blank_photo(detector):
    with pytest.raises(DdfhoError, match="blank"):
        detector.detect(np.full((120, 160, 3), 77, np.uint8))


def test_photo_without_a_hand(detector):
    noise = np.random.default_rng(0).uniform(0, 255, (200, 300, 3)).astype(np.uint8)
    with pytest.raises(DdfhoError, match="no hand found.*--hand-box"):
        detector.detect(noise)


def test_tiny_hand(detector):
    canvas = Image.new("RGB", (512, 512), (120, 130, 140))
    canvas.paste(Image.fromarray(_photo()).resize((48, 48), Image.BILINEAR), (300, 200))
    with pytest.raises(DdfhoError, match=r"hand found is \d+ px across.*larger"):
        detector.detect(np.asarray(canvas))


def test_bad_hand_box():
    from ddfho.handpose.detect import parse_hand_box

    assert parse_hand_box("1,2,30,40") == (1.0, 2.0, 30.0, 40.0)
    for bad in ("1,2,3", "5,5,1,1", "a,b,c,d"):
        with pytest.raises(DdfhoError, match="x0,y0,x1,y1"):
            parse_hand_box(bad)


def test_hand_box_stage(detector, truth):
    """A rough box around the hand is tried first and gives the landmarks."""
    t2 = np.asarray(truth["hand"]["keypoints_2d"])
    lo, hi = t2.min(0) - 5, t2.max(0) + 5
    det = detector.detect(_photo(), hand_box=(*lo, *hi))
    assert det.stage == "hand box" and det.side == "right"
    assert np.linalg.norm(det.keypoints_2d - t2, axis=1).mean() < 15.0


def test_missing_mediapipe_gives_the_install_hint(monkeypatch, tmp_path, capsys):
    from ddfho.cli import main
    from ddfho.handpose.landmarker import Landmarker

    monkeypatch.setitem(sys.modules, "mediapipe", None)  # import mediapipe -> ImportError
    with pytest.raises(DdfhoError, match=r"pip install 'ddfho\[handpose\]'"):
        Landmarker()
    rc = main(["hand", "detect", "--image", str(DATA / "hand.png"), "-o", str(tmp_path / "h.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "mediapipe==0.10.21" in err[0]
    assert not (tmp_path / "h.json").exists()


def test_intrinsics_without_camera_file(tmp_path):
    from ddfho.handpose.intrinsics import DEFAULT_FOV_DEG, exif_focal_px, photo_intrinsics

    img = Image.fromarray(_photo())
    plain = tmp_path / "plain.jpg"
    img.save(plain)
    K, src = photo_intrinsics(plain, 256, 256)
    assert src.startswith("default field of view")
    assert np.degrees(2 * np.arctan(128 / K[0, 0])) == pytest.approx(DEFAULT_FOV_DEG)
    assert K[0, 2] == K[1, 2] == 127.5
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = 26  # 26 mm (35 mm equivalent): a phone's main camera
    tagged = tmp_path / "tagged.jpg"
    img.save(tagged, exif=exif)
    f = exif_focal_px(tagged, 256, 256)
    assert f == pytest.approx(26 * np.hypot(256, 256) / 43.27)
    K, src = photo_intrinsics(tagged, 256, 256)
    assert src == "EXIF" and K[0, 0] == pytest.approx(f)
    K, src = photo_intrinsics(tagged, 256, 256, focal=500.0)
    assert src == "--focal" and K[0, 0] == 500.0


def test_a_tiny_find_does_not_hide_a_hand_the_keypoint_net_sees(monkeypatch):
    """MediaPipe's only find is a small part of a gripping hand: the keypoint net is asked
    before the tiny-hand verdict, which stands only when the net is not sure either."""
    from ddfho.handpose.detect import Detection, HandDetector
    from ddfho.handpose.keypoint_net import NetHand

    class NoHands:
        def detect(self, image):
            return []

    class Net:
        score = 0.99

        def predict(self, image, K, side="right", start=None):
            uv = np.stack([np.linspace(60, 180, 21), np.linspace(50, 170, 21)], 1)
            return NetHand(uv, np.zeros((21, 3)), self.score, side, (40.0, 30.0, 200.0, 190.0))

    tiny = Detection(np.full((21, 2), 100.0) + np.linspace(0, 20, 21)[:, None], np.zeros((21, 3)), "right", 0.9,
                     "crop search", (0.0, 0.0, 256.0, 256.0))
    net = Net()
    detector = HandDetector(NoHands(), keypoint_net=net)
    monkeypatch.setattr(HandDetector, "_tiny_hand", lambda self, image: tiny)
    photo = np.random.default_rng(1).uniform(0, 255, (256, 256, 3)).astype(np.uint8)
    found = detector.detect(photo)
    assert found.stage == "keypoint net" and found.size_px > 100
    net.score = 0.2  # the net is not sure: the tiny find's verdict
    with pytest.raises(DdfhoError, match=r"hand found is \d+ px across"):
        detector.detect(photo)
