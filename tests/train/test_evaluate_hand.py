"""``ddfho evaluate --hand detected``: reconstruction scored from the hand pose detected
and fitted in each photo (the chain of ``ddfho hand detect``) instead of the true one;
samples without a hand found still count (as empty predictions); ``--hand true`` (the
default) is the evaluation it always was."""

from __future__ import annotations

import csv
import hashlib
import json

import numpy as np
import pytest

from ddfho.errors import DdfhoError
from tests.fixed_models import fixed_checkpoint

pytestmark = pytest.mark.bpy  # the train_data fixture renders with Blender


def _rows(folder):
    return list(csv.DictReader(open(folder / "samples.csv")))


class NoHand:
    """A detector that finds no hand in any photo (as MediaPipe does on most hard ones)."""

    def __init__(self):
        self.calls = 0

    def detect(self, image, side=None, hand_box=None, **_):
        self.calls += 1
        raise DdfhoError("no hand found in the photo (tried 40 crops)")


class TrueLandmarks:
    """A detector that 'finds' each render's true 2-D keypoints (and its true 3-D ones
    as world landmarks), so the real fit and the rest of the chain run on landmarks
    of known quality."""

    def __init__(self, root):
        from ddfho.data.sample_format import finished_samples, read_sample

        self.truth = {}
        for sid in finished_samples(root):
            s = read_sample(root, sid, rays=False)
            hand = s.meta["hand"]
            self.truth[hashlib.sha1(np.ascontiguousarray(s.rgb).tobytes()).hexdigest()] = hand

    def detect(self, image, side=None, hand_box=None, **_):
        from ddfho.handpose.detect import Detection

        hand = self.truth[hashlib.sha1(np.ascontiguousarray(image).tobytes()).hexdigest()]
        k3 = np.asarray(hand["keypoints_3d"])
        h, w = image.shape[:2]
        return Detection(np.asarray(hand["keypoints_2d"]), k3 - k3.mean(0), "right", 0.9, "whole image",
                         (0.0, 0.0, float(w), float(h)), tried=1)


@pytest.fixture(scope="module")
def fixed_ck(tmp_path_factory):
    return fixed_checkpoint(tmp_path_factory.mktemp("evalhand") / "fixed.pt")


def test_detected_hands_from_the_real_chain_are_reported(train_data, fixed_ck, tmp_path, capsys):
    """The CLI with the real MediaPipe chain on real (tiny, 64 px) renders: every sample
    is scored and the report carries the detection fields."""
    from ddfho.cli import main

    out = tmp_path / "det"
    assert main(["evaluate", "--checkpoint", str(fixed_ck), "--data", str(train_data), "--split", "train",
                 "--quality", "draft", "--limit", "2", "--hand", "detected", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    det = report["hand_detection"]
    assert report["summary"]["count"] == 2 and det["samples"] == 2  # no sample dropped
    assert f"hand found in {det['found']}/2" in printed
    assert det["detection_rate"] == det["found"] / 2 and sum(det["stages"].values()) == det["found"]
    rows = _rows(out)
    assert len(rows) == 2 and sum(int(r["hand_found"]) for r in rows) == det["found"]
    for r in rows:
        if r["hand_found"] == "0":  # why it was not found, and scored as an empty prediction
            assert r["hand_error"] and float(r["mesh_f@5mm"]) == float(r["points_f@10mm"]) == 0.0
        else:
            assert float(r["keypoints_rootrel_mm"]) >= 0.0 and r["hand_stage"]
    assert "## Detected hand pose" in (out / "report.md").read_text()
    assert "detected hand pose" in report["title"]


def test_samples_without_a_hand_count_as_failures(train_data, fixed_ck, tmp_path):
    from ddfho.evaluate import evaluate

    detector = NoHand()
    res = evaluate(fixed_ck, train_data, tmp_path / "none", split="train", quality="draft", progress=False,
                   hand_source="detected", detector=detector)
    n = res["samples"]
    assert n >= 2 and detector.calls == n
    det = res["hand_detection"]
    assert det["found"] == 0 and det["detection_rate"] == 0.0 and det["samples"] == n
    for source in ("mesh", "points"):
        overall = res["summary"][source]["overall"]
        assert overall["count"] == n  # every sample counts ...
        assert overall["f@5mm"] == overall["f@10mm"] == 0.0  # ... with F = 0
        assert overall["n_cd_inf"] == n  # and an infinite CD, counted and left out of the CD mean
    rows = _rows(tmp_path / "none")
    assert all(r["hand_found"] == "0" and "no hand found" in r["hand_error"] for r in rows)
    assert f"A hand was found in 0 of {n} samples" in (tmp_path / "none" / "report.md").read_text()


def test_detected_pose_from_exact_landmarks_reconstructs_and_is_close(train_data, fixed_ck, tmp_path):
    """With exact landmarks the fit (the real one) lands near the true hand, the model
    reconstructs from it, and the report gives its keypoint error and stage share."""
    from ddfho.evaluate import evaluate

    res = evaluate(fixed_ck, train_data, tmp_path / "exact", split="train", quality="draft", progress=False,
                   hand_source="detected", detector=TrueLandmarks(train_data), limit=2)
    n = res["samples"]
    det = res["hand_detection"]
    assert det["found"] == n and det["stage_shares"] == {"whole image": 1.0}
    print("exact landmarks: root-relative keypoint error", det["keypoints_rootrel_mm"])
    assert det["keypoints_rootrel_mm"]["mean"] < 10.0, det  # 2-D-only fit of a 64 px hand
    rows = _rows(tmp_path / "exact")
    assert all(int(r["mesh_n_pred"]) > 0 and int(r["points_n_pred"]) > 0 for r in rows)  # reconstructed
    assert res["summary"]["mesh"]["overall"]["n_cd_inf"] == 0
    assert det["found_only"]["mesh"]["count"] == n


def test_true_hand_is_the_default_and_unchanged(train_data, fixed_ck, tmp_path):
    from ddfho.evaluate import evaluate

    default = evaluate(fixed_ck, train_data, tmp_path / "a", split="train", quality="draft", progress=False, limit=2)
    true = evaluate(fixed_ck, train_data, tmp_path / "b", split="train", quality="draft", progress=False, limit=2,
                    hand_source="true")
    assert "hand_detection" not in default and "hand_detection" not in json.loads(
        (tmp_path / "a" / "report.json").read_text())
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert strip(_rows(tmp_path / "a")) == strip(_rows(tmp_path / "b"))
    assert not any(k.startswith("hand_") or k.startswith("keypoints_") for k in _rows(tmp_path / "a")[0])
    assert (tmp_path / "a" / "report.md").read_text() == (tmp_path / "b" / "report.md").read_text()
    assert default["summary"] == true["summary"]


def test_bad_hand_source_and_noise_with_detection_are_refused(train_data, fixed_ck, tmp_path):
    from ddfho.evaluate import evaluate

    with pytest.raises(DdfhoError, match="hand source must be one of true, detected"):
        evaluate(fixed_ck, train_data, tmp_path / "x", split="train", hand_source="guessed", progress=False)
    with pytest.raises(DdfhoError, match="drop it when evaluating with --hand detected"):
        evaluate(fixed_ck, train_data, tmp_path / "y", split="train", hand_source="detected", pose_noise=0.1,
                 progress=False, detector=NoHand())


def test_true_keypoints_of_a_record_without_stored_ones_match_the_stored(train_data):
    """The fallback (forward kinematics of the true pose) gives the stored keypoints_3d."""
    from dataclasses import replace

    from ddfho.config import load_config
    from ddfho.data.synthetic import SyntheticDataset
    from ddfho.evaluation_hand import keypoint_errors_mm, true_keypoints
    from tests.fixed_models import ROOT

    ds = SyntheticDataset(train_data, "train", load_config(ROOT / "configs" / "test.yaml"), train=False)
    rec = ds.record(0)
    stored = true_keypoints(rec, ds.hand)
    assert np.array_equal(stored, np.asarray(rec.info["meta"]["hand"]["keypoints_3d"]))
    computed = true_keypoints(replace(rec, info={}), ds.hand)
    assert np.abs(computed - stored).max() < 1e-5
    moved = stored + np.array([0.01, 0.0, 0.0])
    rootrel, absolute = keypoint_errors_mm(moved, stored)
    assert rootrel < 1e-9 and abs(absolute - 10.0) < 1e-9


def test_a_hand_detected_as_left_is_scored_in_the_true_camera_frame(train_data, fixed_ck):
    """The model sees a left hand mirrored; a right sample's prediction from a hand
    labelled left must be mirrored back before it is compared with the truth."""
    from dataclasses import replace

    from ddfho.checkpoint import load_model
    from ddfho.data.synthetic import SyntheticDataset
    from ddfho.evaluate import _reconstruct_observed
    from ddfho.hand.mirror import left_to_right_pose
    from ddfho.recon.hygiene import hand_mesh_normalised
    from ddfho.recon.reconstruct import Reconstructor

    model, cfg = load_model(fixed_ck)
    ds = SyntheticDataset(train_data, "train", cfg, train=False)
    recon = Reconstructor(model, cfg, quality="draft")
    # the sample whose hand is farthest off the optical axis: mirroring moves it most
    i = max(range(len(ds)), key=lambda k: abs(float(ds.record(k).transl[0])))
    rec = ds.record(i)
    assert rec.side == "right" and abs(float(rec.transl[0])) > 0.01
    truth = recon(ds.get(i, extras=False), hand=hand_mesh_normalised(ds.builder, rec)).points_camera.mean(0)
    assert abs(float(truth[0])) > 0.01
    # the detector says "left" and the fit gives the left hand mirroring the true one (at x -> -x)
    go, pose, tr = left_to_right_pose(rec.global_orient, rec.pose, rec.transl)
    as_left = replace(rec, side="left", global_orient=go, pose=pose, transl=tr)
    got = _reconstruct_observed(recon, ds.builder, as_left, rec).points_camera.mean(0)
    # the prediction lies around that left hand in the photo's camera frame (mirrored back
    # from the model's mirrored view; without that it would sit on the true hand's side)
    np.testing.assert_allclose(got, truth * np.array([-1.0, 1.0, 1.0]), atol=1e-3)


def test_a_sample_whose_mesh_fails_keeps_its_points_score(train_data, fixed_ck, tmp_path, monkeypatch):
    from ddfho.evaluate import evaluate
    from ddfho.recon.reconstruct import Reconstructor

    ok = evaluate(fixed_ck, train_data, tmp_path / "ok", split="train", quality="draft", progress=False, limit=2)

    def no_mesh(self, *args, **kwargs):
        raise DdfhoError("the model's hits enclose no solid; the model saw no object")

    monkeypatch.setattr(Reconstructor, "mesh_answers", no_mesh)
    failed = evaluate(fixed_ck, train_data, tmp_path / "failed", split="train", quality="draft", progress=False,
                      limit=2)
    rows_ok, rows_failed = _rows(tmp_path / "ok"), _rows(tmp_path / "failed")
    for a, b in zip(rows_ok, rows_failed):
        assert float(a["points_f@10mm"]) > 0
        assert float(b["points_f@10mm"]) == pytest.approx(float(a["points_f@10mm"]), abs=1e-6)  # scored as before
        assert float(b["mesh_f@10mm"]) == 0.0 and b["mesh_normal_deg"] == ""  # the mesh: an empty prediction
    assert failed["summary"]["points"]["overall"]["f@10mm"] == pytest.approx(
        ok["summary"]["points"]["overall"]["f@10mm"], abs=1e-6)
