"""The ddfho command line as a user runs it."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from ddfho.cli import main


def test_help_lists_subcommands():
    out = subprocess.run([sys.executable, "-m", "ddfho.cli", "--help"], capture_output=True, text=True, check=True)
    assert "hand" in out.stdout


def test_hand_export_fist_is_watertight_and_hand_sized(tmp_path, capsys):
    path = tmp_path / "fist.obj"
    assert main(["hand", "export", "--pose", "fist", "-o", str(path)]) == 0
    mesh = trimesh.load(path, process=True)
    assert mesh.is_watertight
    assert 0.1 <= mesh.extents.max() <= 0.2
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("suffix", ["ply", "stl", "glb"])
def test_hand_export_formats(tmp_path, suffix):
    path = tmp_path / f"hand.{suffix}"
    assert main(["hand", "export", "--pose", "flat", "-o", str(path)]) == 0
    mesh = trimesh.load(path, force="mesh")
    assert len(mesh.faces) > 1000


def test_pose_file_and_left_hand(tmp_path):
    pose = {"pose": [0.0] * 45, "global_orient": [0.0, 0.0, 0.0], "transl": [0.1, 0.0, 0.5]}
    (tmp_path / "right.json").write_text(json.dumps(pose))
    (tmp_path / "left.json").write_text(json.dumps({**pose, "side": "left"}))
    assert main(["hand", "export", "--pose-file", str(tmp_path / "right.json"), "-o", str(tmp_path / "r.obj")]) == 0
    assert main(["hand", "export", "--pose-file", str(tmp_path / "left.json"), "-o", str(tmp_path / "l.obj")]) == 0
    right = trimesh.load(tmp_path / "r.obj", process=False)
    left = trimesh.load(tmp_path / "l.obj", process=False)
    # a left hand at transl t is the mirror image (x -> -x) of a right hand at the mirrored transl
    expect = right.vertices.copy()
    expect[:, 0] = 0.2 - expect[:, 0]
    np.testing.assert_allclose(left.vertices, expect, atol=1e-6)
    assert left.volume > 0  # winding flipped with the mirror, normals still outward


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    (json.dumps({"global_orient": [0, 0, 0]}), "needs a 'pose' entry"),
    (json.dumps({"pose": [0] * 44}), "'pose' has 44 values, expected 45"),
    (json.dumps({"pose": [0] * 45, "rotation": 1}), "unknown entries"),
])
def test_bad_pose_files_give_one_line_and_write_nothing(tmp_path, capsys, content, message):
    pose_file = tmp_path / "pose.json"
    pose_file.write_text(content)
    out = tmp_path / "out" / "hand.obj"
    assert main(["hand", "export", "--pose-file", str(pose_file), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ddfho: error:") and len(err.splitlines()) == 1
    assert message.replace("\\", "") in err or __import__("re").search(message, err)
    assert not out.exists()
    assert not any(p.name.endswith(".tmp.obj") for p in tmp_path.rglob("*"))


@pytest.mark.bpy
def test_batch_command_runs_outside_the_checkout(tmp_path):
    """`ddfho batch` finds the add-on itself: it runs from any folder, not only the checkout's root."""
    from PIL import Image

    from tests.fixed_models import fixed_checkpoint

    pixels = np.linspace(0, 255, 160 * 120 * 3).reshape(120, 160, 3).astype(np.uint8)
    Image.fromarray(pixels).save(tmp_path / "a.png")
    item = {"name": "a", "image": "a.png", "camera": {"K": [[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]]},
            "hand": {"global_orient": [0.3, -0.2, 0.1], "pose": [0.0] * 45, "transl": [0.02, 0.01, 0.5]}}
    (tmp_path / "m.jsonl").write_text(json.dumps(item) + "\n")
    ck = fixed_checkpoint(tmp_path / "ck.pt")
    env = {k: v for k, v in __import__("os").environ.items() if k != "PYTHONPATH"}
    help_text = subprocess.run([sys.executable, "-m", "ddfho.cli", "batch", "--help"], cwd=tmp_path, env=env,
                               capture_output=True, text=True, timeout=120)
    assert help_text.returncode == 0 and "--manifest" in help_text.stdout, help_text.stderr
    done = subprocess.run([sys.executable, "-m", "ddfho.cli", "batch", "--manifest", "m.jsonl", "--out", "out",
                           "--python", sys.executable, "--checkpoint", str(ck), "--quality", "draft"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [e["status"] for e in report["items"]] == ["ok"]
    assert len(trimesh.load(tmp_path / "out" / "a.ply").vertices) > 100
