"""Headless batch (``python -m ddfho_addon.batch`` and the ``-P`` script form): one
mesh per good item, a per-item report, one .blend, and exit code 1 when any item
failed without stopping the others."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.addon.addon_helpers import ROOT, domain_ball_camera, fixed_shape_checkpoint, write_photo

import bpy  # noqa: E402
pytestmark = pytest.mark.bpy

HAND = {"global_orient": [0.3, -0.2, 0.1], "pose": [0.0] * 45, "transl": [0.02, 0.01, 0.5]}
K = [[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]]


@pytest.fixture(scope="module")
def batch_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("batch")
    write_photo(d / "a.png")
    write_photo(d / "b.png")
    (d / "b_hand.json").write_text(json.dumps(HAND))
    (d / "cam.json").write_text(json.dumps({"K": K, "width": 160, "height": 120}))
    lines = [
        {"name": "first", "image": "a.png", "hand": HAND, "camera": {"K": K}},
        {"name": "missing", "image": "nowhere.png", "hand": HAND, "camera": {"K": K}},
        {"image": "b.png", "hand": "b_hand.json", "camera": "cam.json"},
    ]
    (d / "batch.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    (d / "good.jsonl").write_text(json.dumps(lines[0]) + "\n")
    fixed_shape_checkpoint(d / "ck.pt")
    return d


def _run(args, cwd=ROOT):
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def _common(d, out, manifest="batch.jsonl"):
    return ["--manifest", str(d / manifest), "--out", str(out), "--python", sys.executable,
            "--checkpoint", str(d / "ck.pt"), "--quality", "draft"]


def test_batch_writes_results_and_reports_the_bad_item(batch_dir, tmp_path):
    import trimesh

    out = tmp_path / "out"
    proc = _run(["-m", "ddfho_addon.batch", *_common(batch_dir, out)])
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "item 3/3" in proc.stdout  # the bad item did not stop the batch
    report = json.loads((out / "report.json").read_text())
    status = {e["name"]: e["status"] for e in report["items"]}
    assert status == {"first": "ok", "missing": "failed", "b": "ok"}
    bad = next(e for e in report["items"] if e["name"] == "missing")
    assert "nowhere.png" in bad["error"] and bad["line"] == 2
    centre, radius = domain_ball_camera(HAND)
    for name in ("first", "b"):
        mesh = trimesh.load(out / f"{name}.ply")
        assert len(mesh.vertices) > 100
        # camera frame (OpenCV, metres): the fixed model's blob lies in the hand's domain ball
        assert np.linalg.norm(mesh.vertices - centre, axis=1).max() < 1.05 * radius
        box_middle = 0.5 * (mesh.vertices.min(0) + mesh.vertices.max(0))  # (a decimated mesh's vertex mean is not)
        assert np.linalg.norm(box_middle - centre) < 0.075 * radius  # centred, up to 2.5 draft voxels
    ok = [e for e in report["items"] if e["status"] == "ok"]
    # one worker served every item and loaded the model once
    assert len({e["worker_pid"] for e in ok}) == 1 and [e["model_loaded"] for e in ok] == [True, False]
    print("item seconds:", [(e["name"], e["seconds"], e.get("worker_seconds")) for e in report["items"]])
    assert not (out / "missing.ply").exists()
    bpy.ops.wm.open_mainfile(filepath=str(out / "results.blend"))
    for name in ("first", "b"):
        coll = bpy.data.collections[f"DDF-HO {name}"]
        kinds = sorted(o.type for o in coll.objects)
        assert kinds == ["ARMATURE", "CAMERA", "MESH", "MESH"], kinds
    assert "DDF-HO missing" not in bpy.data.collections
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_batch_result_matches_its_mesh_file(batch_dir, tmp_path):
    """The object in results.blend, seen from its camera, is the mesh file (camera frame)."""
    import trimesh
    from ddfho.geometry.blender_camera import opencv_from_blender_matrix_world

    out = tmp_path / "out"
    proc = _run([str(ROOT / "ddfho_addon" / "batch.py"), "--", *_common(batch_dir, out, "good.jsonl")], cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    mesh = trimesh.load(out / "first.ply")
    bpy.ops.wm.open_mainfile(filepath=str(out / "results.blend"))
    obj = bpy.data.objects["first"]
    cam = bpy.data.objects["first camera"]
    world = np.array([obj.matrix_world @ v.co for v in obj.data.vertices])
    R, t = opencv_from_blender_matrix_world(np.array(cam.matrix_world))
    from scipy.spatial import cKDTree

    gap, _ = cKDTree(mesh.vertices).query(world @ R.T + t)
    assert len(world) == len(mesh.vertices) and gap.max() < 1e-5
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_batch_bad_arguments_exit_2(tmp_path):
    proc = _run(["-m", "ddfho_addon.batch", "--manifest", str(tmp_path / "none.jsonl"), "--out", str(tmp_path / "o")])
    assert proc.returncode == 2 and "manifest" in proc.stderr and "not found" in proc.stderr


HAND_PHOTO = ROOT / "tests" / "handpose" / "data"


@pytest.fixture(scope="module")
def detected_batch(tmp_path_factory):
    """One batch over lines without a hand pose: a render with a hand (file camera), a
    photo without one, a line with its hand given, and the render again through a moved
    scene camera (``camera_object``, no armature).  Returns (folder, K, out, process)."""
    import shutil

    from ddfho_addon.batch import _file_camera

    d = tmp_path_factory.mktemp("batch_detect")
    shutil.copy(HAND_PHOTO / "hand.png", d / "hand.png")
    write_photo(d / "plain.png")
    k256 = json.loads((HAND_PHOTO / "hand.json").read_text())["camera"]["K"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    cam = _file_camera(np.asarray(k256), (256, 256))
    cam.name = "Shot"
    bpy.context.scene.collection.objects.link(cam)
    cam.location = (0.3, -0.2, 0.1)  # not at the origin: the pose must be in this camera's frame
    render = bpy.context.scene.render
    render.resolution_x = render.resolution_y = 256  # the photo's size (Set Reference does this)
    render.resolution_percentage = 100
    bpy.context.view_layer.update()
    bpy.ops.wm.save_as_mainfile(filepath=str(d / "scene.blend"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lines = [
        {"name": "detected", "image": "hand.png", "camera": {"K": k256}},
        {"name": "nohand", "image": "plain.png", "camera": {"K": K}},
        {"name": "given", "image": "plain.png", "hand": HAND, "camera": {"K": K}},
        {"name": "shot", "image": "hand.png", "camera_object": "Shot"},
        {"name": "nocam", "image": "plain.png", "hand": HAND, "focal": 300.0},
    ]
    (d / "batch.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    fixed_shape_checkpoint(d / "ck.pt")
    out = d / "out"
    proc = _run(["-m", "ddfho_addon.batch", *_common(d, out), "--scene", str(d / "scene.blend")])
    return d, np.asarray(k256), out, proc


def test_batch_detects_the_hand_of_lines_without_one(detected_batch, hand64):
    """A line with an image and a camera but no hand pose gets the hand ddfho hand detect
    finds (as a right hand, the rig's); a line whose photo shows no hand fails with the
    reason and the others go on."""
    import trimesh
    from ddfho.data.transforms import load_rgb
    from ddfho.handpose.photo import pose_record

    d, k256, out, proc = detected_batch
    assert proc.returncode == 1, proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    entries = {e["name"]: e for e in report["items"]}
    assert {n: e["status"] for n, e in entries.items()} == {"detected": "ok", "nohand": "failed", "given": "ok",
                                                              "shot": "ok", "nocam": "ok"}
    assert (out / "nocam.ply").is_file()  # a line without a camera: K from its focal length
    bad = entries["nohand"]
    assert bad["line"] == 2 and bad["error"].startswith("hand detection: ") and "\n" not in bad["error"]
    assert "'nohand' FAILED (manifest line 2): hand detection: " in proc.stdout
    assert not (out / "nohand.ply").exists() and not (out / "nohand_hand.json").exists()

    det = entries["detected"]
    assert det["hand"] == "detected" and det["hand_confidence"] > 0.5 and det["hand_stage"]
    written = json.loads((out / "detected_hand.json").read_text())
    expected = pose_record(load_rgb(d / "hand.png"), k256, side="right", hand=hand64)  # the library's own answer
    assert written["side"] == "right"
    for key in ("global_orient", "pose", "transl"):
        np.testing.assert_allclose(written[key], expected[key], atol=1e-4, err_msg=key)
    centre, radius = domain_ball_camera({k: written[k] for k in ("global_orient", "pose", "transl")})
    mesh = trimesh.load(out / "detected.ply")  # reconstructed from the detected hand (camera frame)
    assert len(mesh.vertices) > 100 and np.linalg.norm(mesh.vertices - centre, axis=1).max() < 1.05 * radius
    assert "hand" not in entries["given"]

    bpy.ops.wm.open_mainfile(filepath=str(out / "results.blend"))
    kinds = sorted(o.type for o in bpy.data.collections["DDF-HO detected"].objects)
    assert kinds == ["ARMATURE", "CAMERA", "MESH", "MESH"], kinds
    assert "DDF-HO nohand" not in bpy.data.collections and "nohand camera" not in bpy.data.objects
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_batch_detects_with_the_scene_camera(detected_batch):
    """A line naming a scene camera and no armature: the hand is detected with that
    camera's K and its posed rig goes into results.blend beside the result."""
    from ddfho.geometry.blender_camera import opencv_from_blender_matrix_world
    from ddfho_addon import armature as hand_rig

    d, k256, out, proc = detected_batch
    entry = {e["name"]: e for e in json.loads((out / "report.json").read_text())["items"]}["shot"]
    assert entry["status"] == "ok" and entry["hand"] == "detected", proc.stdout + proc.stderr
    written = json.loads((out / "shot_hand.json").read_text())
    np.testing.assert_allclose(written["K"], k256, atol=1e-3)  # the scene camera's K
    bpy.ops.wm.open_mainfile(filepath=str(out / "results.blend"))
    arm = next(o for o in bpy.data.collections["DDF-HO shot"].objects if o.type == "ARMATURE")
    shot = bpy.data.objects["Shot"]
    got = hand_rig.read_pose(arm, shot)  # posed in the scene camera's frame
    np.testing.assert_allclose(got["transl"], written["transl"], atol=1e-4)
    np.testing.assert_allclose(got["pose"], written["pose"], atol=1e-3)
    _, t = opencv_from_blender_matrix_world(np.array(shot.matrix_world))
    assert abs(t).max() > 0.05  # the camera really was moved
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_batch_lines_with_a_bad_hand_box_or_side_fail_in_one_line(tmp_path):
    from ddfho.errors import DdfhoError
    from ddfho_addon.batch import detection_request

    with pytest.raises(DdfhoError, match="'hand_box' must be"):
        detection_request({"hand_box": [10, 10, 5, 20]}, "p.png", np.eye(3))
    with pytest.raises(DdfhoError, match="'side' must be"):
        detection_request({"side": "both"}, "p.png", np.eye(3))
    req = detection_request({"hand_box": [1, 2, 30, 40]}, "p.png", np.eye(3))
    assert req == {"image": "p.png", "K": np.eye(3).tolist(), "side": "right", "hand_box": [1.0, 2.0, 30.0, 40.0]}


def test_a_line_without_a_camera_finds_K_as_ddfho_reconstruct_does(tmp_path):
    """The hand pose file's K (as ddfho hand detect writes it), else the line's focal
    length, else the photo's EXIF / the default field of view; a bad focal is one line."""
    from ddfho.errors import DdfhoError
    from ddfho.handpose.intrinsics import photo_intrinsics
    from ddfho_addon.batch import implied_camera

    write_photo(tmp_path / "p.png", 64, 64)
    k = [[90.0, 0, 31.5], [0, 90.0, 31.5], [0, 0, 1]]
    (tmp_path / "h.json").write_text(json.dumps({**HAND, "K": k}))
    np.testing.assert_allclose(implied_camera({"hand": "h.json"}, tmp_path, str(tmp_path / "p.png"), (64, 64)), k)
    from_focal = implied_camera({"hand": HAND, "focal": 120}, tmp_path, str(tmp_path / "p.png"), (64, 64))
    assert from_focal[0, 0] == from_focal[1, 1] == 120 and from_focal[0, 2] == 31.5
    default = implied_camera({}, tmp_path, str(tmp_path / "p.png"), (64, 64))
    np.testing.assert_allclose(default, photo_intrinsics(tmp_path / "p.png", 64, 64)[0])
    with pytest.raises(DdfhoError, match="'focal' must be a focal length in pixels"):
        implied_camera({"focal": "wide"}, tmp_path, str(tmp_path / "p.png"), (64, 64))
