"""`ddfho hand detect` and `ddfho reconstruct` without --hand, end to end on a render."""

import json
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from ddfho.cli import main

DATA = Path(__file__).parent / "data"


def _camera(tmp_path):
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(json.loads((DATA / "hand.json").read_text())["camera"]))
    return cam


def test_hand_detect_writes_a_pose_file_reconstruct_reads(tmp_path, capsys):
    from ddfho.hand.pose_file import read_pose_file

    out, overlay = tmp_path / "det.json", tmp_path / "fitted.png"
    rc = main(["hand", "detect", "--image", str(DATA / "hand.png"), "--camera", str(_camera(tmp_path)),
               "-o", str(out), "--overlay", str(overlay)])
    assert rc == 0, capsys.readouterr().err
    assert "right hand" in capsys.readouterr().out
    rec = json.loads(out.read_text())
    assert np.asarray(rec["keypoints_3d"]).shape == (21, 3) and np.asarray(rec["keypoints_2d"]).shape == (21, 2)
    assert 0 < rec["confidence"] <= 1 and np.asarray(rec["K"]).shape == (3, 3)
    pose = read_pose_file(out)  # the reconstruct format, extra entries read past
    assert pose["side"] == "right" and pose["pose"].shape == (45,) and 0.2 < pose["transl"][2] < 2.0
    assert Image.open(overlay).size == (256, 256)


def test_reconstruct_without_hand_detects_it(tmp_path, capsys):
    out = tmp_path / "object.ply"
    rc = main(["reconstruct", "--image", str(DATA / "hand.png"), "--camera", str(_camera(tmp_path)),
               "-o", str(out), "--quality", "draft", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    mesh = trimesh.load(out, process=False)
    assert len(mesh.faces) > 100
    # the object is held by the hand: its centre within 20 cm of the true wrist
    wrist = np.asarray(json.loads((DATA / "hand.json").read_text())["hand"]["keypoints_3d"])[0]
    assert np.linalg.norm(mesh.vertices.mean(0) - wrist) < 0.2
