"""ddfho's own hand keypoint network: shapes, the shipped weights and their errors, the
detector chain's fallback to it where MediaPipe finds nothing, and a real (tiny)
resumable training run on a render."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from ddfho.errors import DdfhoError

DATA = Path(__file__).parent / "data"
EXAMPLES = Path(__file__).resolve().parents[2] / "core" / "ddfho" / "examples"


def test_forward_shapes_and_units():
    from ddfho.handpose.keypoint_net import INPUT_SIZE, KeypointNet

    net = KeypointNet().eval()
    with torch.no_grad():
        out = net(torch.rand(2, 3, INPUT_SIZE, INPUT_SIZE), torch.zeros(2, 3))
    assert out["uv"].shape == (2, 21, 2) and out["xyz"].shape == (2, 21, 3) and out["presence"].shape == (2,)
    assert out["heatmaps"].shape == (2, 21, INPUT_SIZE // 4, INPUT_SIZE // 4)
    assert (out["uv"] >= 0).all() and (out["uv"] <= 1).all()
    assert torch.equal(out["xyz"][:, 0], torch.zeros(2, 3))  # wrist-relative
    with pytest.raises(DdfhoError, match="expected"):
        net(torch.rand(1, 3, 64, 64), torch.zeros(1, 3))


def test_shipped_weights_load_with_their_record():
    from ddfho.handpose.keypoint_net import DEFAULT_WEIGHTS, load_net, read_weights

    assert DEFAULT_WEIGHTS.stat().st_size <= 10 * 2**20
    data = read_weights()
    rec = data["record"]
    assert rec["steps"] > 0 and rec["samples_seen"] >= rec["steps"] and rec["train_samples"] > 0
    assert "synth" in rec["data_command"] and rec["validation"]["val_2d_px"] > 0
    assert all(v.dtype == torch.float16 for v in data["model"].values() if v.is_floating_point())
    assert not load_net().training


def test_damaged_or_foreign_weights_give_one_line_errors(tmp_path):
    from ddfho.handpose.keypoint_net import DEFAULT_WEIGHTS, load_net

    with pytest.raises(DdfhoError, match="not found.*train-keypoints"):
        load_net(tmp_path / "none.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(DEFAULT_WEIGHTS.read_bytes()[:5000])  # a truncated copy
    with pytest.raises(DdfhoError, match="cannot be read.*git checkout") as exc:
        load_net(bad)
    assert "\n" not in str(exc.value)
    data = torch.load(DEFAULT_WEIGHTS, weights_only=True)
    data["model"]["head.2.weight"] = data["model"]["head.2.weight"][:10]
    torch.save(data, tmp_path / "mismatched.pt")
    with pytest.raises(DdfhoError, match="do not fit this network.*train-keypoints") as exc:
        load_net(tmp_path / "mismatched.pt")
    assert "\n" not in str(exc.value)
    torch.save({"model": {}}, tmp_path / "foreign.pt")
    with pytest.raises(DdfhoError, match="not a ddfho hand keypoint weights file"):
        load_net(tmp_path / "foreign.pt")


def _example(name):
    from ddfho.hand import open_hand
    from ddfho.hand.pose_file import read_pose_file

    d = EXAMPLES / name
    K = np.asarray(json.loads((d / "camera.json").read_text())["K"])
    pose = read_pose_file(d / "hand.json")
    out = open_hand(torch.float64)(global_orient=torch.from_numpy(pose["global_orient"]),
                                    pose=torch.from_numpy(pose["pose"]), transl=torch.from_numpy(pose["transl"]),
                                    vertices=False)
    k3 = out.keypoints[0].numpy()
    k2 = (k3 @ K.T)[:, :2] / (k3 @ K.T)[:, 2:]
    return np.asarray(Image.open(d / "rgb.png").convert("RGB")), K, k3, k2


@pytest.fixture(scope="module")
def detectors():
    from ddfho.handpose.detect import HandDetector
    from ddfho.handpose.landmarker import Landmarker

    lm = Landmarker()
    return HandDetector(lm, keypoint_net=False), HandDetector(lm)


def test_chain_falls_back_to_the_net_where_mediapipe_finds_nothing(detectors, hand64):
    from ddfho.handpose.photo import pose_record

    mediapipe_only, chain = detectors
    img, K, k3, k2 = _example("bottle")  # a format-1 render: MediaPipe finds no hand in it
    with pytest.raises(DdfhoError, match="no hand found"):
        mediapipe_only.detect(img)
    rec = pose_record(img, K, detector=chain, hand=hand64)
    d = rec["detector"]
    assert d["stage"] == "keypoint net" and d["keypoints_from"] == "keypoint net" and rec["side"] == "right"
    # the net finds where the hand is, roughly: the shipped weights' keypoints are 27 px off
    # on format-2 validation renders (docs/handpose.md); on this format-1 render, measured:
    # centroid 43 px, mean 47 px, on a hand 119 px across (its keypoint box diagonal); the
    # weights before (31 and 37 px on validation) gave 32 / 47 and 40 / 43 px
    det2 = np.asarray(d["detected_keypoints_2d"])
    assert np.linalg.norm(det2.mean(0) - k2.mean(0)) < 60.0
    assert np.linalg.norm(det2 - k2, axis=1).mean() < 70.0
    # the fit follows the net's keypoints (measured 15 px; 17 and 10 px with the weights before; a
    # fit that ignored them would be off by about the hand's size)
    assert rec["detector"]["reprojection_px"] < 25.0


def test_net_refuses_noise_and_blank(detectors):
    from ddfho.handpose.keypoint_net import KeypointPredictor

    _, chain = detectors
    noise = np.random.default_rng(0).uniform(0, 255, (200, 300, 3)).astype(np.uint8)
    K = np.array([[300.0, 0, 149.5], [0, 300.0, 99.5], [0, 0, 1]])
    assert KeypointPredictor().predict(noise, K).score < 0.5
    with pytest.raises(DdfhoError, match="no hand found"):
        chain.detect(noise, K=K)
    with pytest.raises(DdfhoError, match="blank"):
        chain.detect(np.full((120, 160, 3), 77, np.uint8))


def test_left_hand_is_found_in_the_mirrored_photo(detectors):
    """--side left: the net (which knows right hands) runs on the mirrored photo."""
    from ddfho.handpose.keypoint_net import KeypointPredictor

    img, K, _, k2 = _example("bottle")
    mirrored, right = img[:, ::-1].copy(), KeypointPredictor().predict(img, K)
    K_m = K.copy()
    K_m[0, 2] = img.shape[1] - 1 - K[0, 2]
    left = KeypointPredictor().predict(mirrored, K_m, side="left")
    assert left.side == "left"
    np.testing.assert_allclose(img.shape[1] - 1 - left.keypoints_2d[:, 0], right.keypoints_2d[:, 0], atol=1.5)
    np.testing.assert_allclose(left.keypoints_3d[:, 0], -right.keypoints_3d[:, 0], atol=0.005)


def _tiny_dataset(root: Path) -> Path:
    """Two one-sample splits made of the test render (hand.png and its truth)."""
    truth = json.loads((DATA / "hand.json").read_text())
    for i, split in enumerate(("train", "val")):
        d = root / "samples" / f"{i:07d}"
        d.mkdir(parents=True)
        shutil.copy(DATA / "hand.png", d / "rgb.png")
        (d / "meta.json").write_text(json.dumps({"split": split, "camera": truth["camera"], "hand": truth["hand"]}))
        (d / "rays.npz").write_bytes(b"")
    (root / "samples" / "0000009").mkdir()  # unfinished: no meta.json yet
    return root


def test_training_resumes_and_exports(tmp_path):
    from ddfho.handpose.keypoint_net import load_net, read_weights
    from ddfho.handpose.keypoint_train import export_weights, train

    data = _tiny_dataset(tmp_path / "data")
    run = tmp_path / "run"
    train(data, run, steps=2, batch=4, threads=1, init=None, val_every=2, progress=False)
    first = torch.load(run / "last.pt", weights_only=True)
    assert first["state"]["step"] == 2 and first["state"]["train_samples"] == 1
    train(data, run, steps=3, batch=4, threads=1, init=None, val_every=100, progress=False)
    again = torch.load(run / "last.pt", weights_only=True)
    assert again["state"]["step"] == 3 and again["state"]["samples_seen"] == 12
    assert not torch.equal(first["model"]["head.2.weight"], again["model"]["head.2.weight"])
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert any("val_2d_px" in r for r in rows)
    out = export_weights(run, tmp_path / "w.pt", data_command="ddfho synth --out D --num 2")
    assert read_weights(out)["record"]["steps"] in (2, 3)  # the best validated weights (validated at 2 and 3)
    load_net(out)


def test_sigterm_stops_keypoint_training_at_the_step_and_the_rerun_goes_on(tmp_path, monkeypatch):
    import os
    import signal

    import ddfho.handpose.keypoint_train as kt

    data = _tiny_dataset(tmp_path / "data")
    kw = dict(steps=4, batch=4, threads=1, init=None, val_every=100, progress=False)
    full = kt.train(data, tmp_path / "full", **kw)
    real_loss, calls = kt.loss_terms, []

    def loss_then_sigterm(*a, **k):
        calls.append(1)
        if len(calls) == 2:  # as `kill PID` would, in the middle of step 2
            os.kill(os.getpid(), signal.SIGTERM)
        return real_loss(*a, **k)

    monkeypatch.setattr(kt, "loss_terms", loss_then_sigterm)
    stopped = kt.train(data, tmp_path / "run", **kw)
    monkeypatch.setattr(kt, "loss_terms", real_loss)
    assert stopped["stopped_by"] == "SIGTERM" and stopped["steps"] == 2
    assert torch.load(tmp_path / "run/last.pt", weights_only=True)["state"]["step"] == 2  # not only every 200
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is gone with the run
    resumed = kt.train(data, tmp_path / "run", **kw)
    assert resumed["steps"] == full["steps"] == 4 and resumed["stopped_by"] is None and full["stopped_by"] is None
    a = torch.load(full["checkpoint"], weights_only=True)["model"]
    b = torch.load(resumed["checkpoint"], weights_only=True)["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def test_training_goes_on_from_keypoint_weights_and_counts_their_samples(tmp_path):
    from ddfho.handpose.keypoint_net import load_net, read_weights
    from ddfho.handpose.keypoint_train import export_weights, train

    data = _tiny_dataset(tmp_path / "data")
    train(data, tmp_path / "a", steps=2, batch=4, threads=1, init=None, val_every=100, progress=False)
    first = export_weights(tmp_path / "a", tmp_path / "a.pt")
    before = read_weights(first)["record"]
    train(data, tmp_path / "b", steps=2, batch=4, threads=1, init=first, val_every=100, progress=False)
    rows = [json.loads(line) for line in (tmp_path / "b" / "log.jsonl").read_text().splitlines()]
    assert rows[0]["step"] == 0 and "val_2d_px" in rows[0]  # the starting weights are validated first
    start = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["state"]["init"]
    assert start == {"weights": str(first), "samples_seen": before["samples_seen"], "steps": before["steps"],
                     "wall_s": before["wall_s"]}
    out = export_weights(tmp_path / "b", tmp_path / "b.pt")
    best = torch.load(tmp_path / "b" / "best.pt", weights_only=True)["state"]
    record = read_weights(out)["record"]
    assert record["init"] == str(first)
    assert record["samples_seen"] == best["samples_seen"] + before["samples_seen"]  # the lineage, not this run alone
    assert record["steps"] == best["step"] + before["steps"]
    load_net(out)
    with pytest.raises(DdfhoError, match="hand keypoint weights not found"):
        train(data, tmp_path / "c", steps=1, batch=4, threads=1, init=tmp_path / "missing.pt", progress=False)


def test_refiner_runs_on_mediapipes_hand_and_says_what_it_kept(detectors, monkeypatch):
    """With NET_REFINES on, the net is run around MediaPipe's hand; its keypoints replace
    MediaPipe's only where the two agree, and the notes say which were kept."""
    import ddfho.handpose.detect as detect

    _, chain = detectors
    img = np.asarray(Image.open(DATA / "hand.png").convert("RGB"))
    K = np.asarray(json.loads((DATA / "hand.json").read_text())["camera"]["K"])
    monkeypatch.setattr(detect, "NET_REFINES", True)
    det = chain.detect(img, K=K)
    mp = chain.last_mediapipe
    assert mp is not None and mp.source == "mediapipe" and det.stage == mp.stage
    gap = float(np.linalg.norm(det.keypoints_2d - mp.keypoints_2d, axis=1).mean())
    if det.source == "keypoint net":
        assert "keypoints from the keypoint net" in det.notes[-1] and gap <= detect.NET_AGREE * mp.size_px
        assert det.weight_3d == detect.NET_WEIGHT_3D
    else:
        assert "kept MediaPipe's" in det.notes[-1] and gap == 0.0
