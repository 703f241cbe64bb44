"""Detect Hand in real Blender (bpy module) with a real worker interpreter: it adds and
poses the armature from the reference photo in the camera's frame, one undo restores
the scene, and a photo without a hand changes nothing and reports one line."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.addon.addon_helpers import snapshot, write_photo

import bpy  # noqa: E402
pytestmark = pytest.mark.bpy

ADDON = "ddfho_addon"
DATA = Path(__file__).parent / "data"


@pytest.fixture()
def addon(tmp_path):
    import addon_utils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(ADDON, default_set=True)
    prefs = bpy.context.preferences.addons[ADDON].preferences
    prefs.worker_python = sys.executable  # the test venv has ddfho, torch and mediapipe
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"K": json.loads((DATA / "hand.json").read_text())["camera"]["K"]}))
    yield cam
    addon_utils.disable(ADDON, default_set=True)


@pytest.fixture(scope="module")
def expected(hand64):
    """What the library detects in the photo (the operator must pose exactly this)."""
    from ddfho.data.transforms import load_rgb
    from ddfho.handpose.photo import pose_record

    K = np.asarray(json.loads((DATA / "hand.json").read_text())["camera"]["K"])
    return pose_record(load_rgb(DATA / "hand.png"), K, side="right", hand=hand64)


def _pose_of(arm):
    from ddfho_addon import armature as hand_rig

    return hand_rig.read_pose(arm, bpy.context.scene.camera)


def test_detect_hand_adds_and_poses_the_armature_in_one_undo_step(addon, expected):
    assert bpy.ops.ddfho.set_reference(filepath=str(DATA / "hand.png"), camera_file=str(addon)) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="reference set")
    before = snapshot()
    assert bpy.context.scene.ddfho.armature is None
    assert bpy.ops.ddfho.detect_hand("EXEC_DEFAULT", True) == {"FINISHED"}  # as from the panel: with undo
    arm = bpy.context.scene.ddfho.armature
    assert arm is not None and arm.type == "ARMATURE"
    got = _pose_of(arm)
    for key in ("global_orient", "pose", "transl"):
        np.testing.assert_allclose(got[key], expected[key], atol=1e-4, err_msg=key)
    bpy.ops.ed.undo()
    assert snapshot() == before  # the added rig (armature and mesh) is gone in one step


def test_detect_hand_reposes_an_existing_armature_and_undo_restores_it(addon, hand64):
    assert bpy.ops.ddfho.set_reference(filepath=str(DATA / "hand.png"), camera_file=str(addon)) == {"FINISHED"}
    assert bpy.ops.ddfho.add_hand(preset="flat", distance=0.6) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="hand added")
    from ddfho.data.transforms import load_rgb
    from ddfho.handpose.photo import pose_record
    from ddfho_addon.operators_detect import armature_hand_box

    arm_name = bpy.context.scene.ddfho.armature.name
    old = _pose_of(bpy.data.objects[arm_name])
    # the existing armature's projection is the detector's hand box
    K = np.asarray(json.loads(addon.read_text())["K"])
    box = armature_hand_box(bpy.data.objects[arm_name], bpy.context.scene.camera, K, (256, 256))
    assert box is not None and 0 <= box[0] < box[2] <= 256
    want = pose_record(load_rgb(DATA / "hand.png"), K, side="right", hand_box=box, hand=hand64)
    n_objects = len(bpy.data.objects)
    assert bpy.ops.ddfho.detect_hand("EXEC_DEFAULT", True) == {"FINISHED"}  # as from the panel: with undo
    assert len(bpy.data.objects) == n_objects  # posed the panel's armature, added nothing
    got = _pose_of(bpy.data.objects[arm_name])
    for key in ("global_orient", "pose", "transl"):
        np.testing.assert_allclose(got[key], want[key], atol=1e-4, err_msg=key)
    bpy.ops.ed.undo()
    restored = _pose_of(bpy.data.objects[arm_name])
    for key in ("global_orient", "pose", "transl"):
        np.testing.assert_allclose(restored[key], old[key], atol=1e-6, err_msg=key)


def test_no_hand_in_the_photo_leaves_the_scene_unchanged(addon, tmp_path):
    photo = write_photo(tmp_path / "no hand.png", 160, 120)
    (tmp_path / "cam2.json").write_text(json.dumps({"K": [[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]]}))
    assert bpy.ops.ddfho.set_reference(filepath=str(photo), camera_file=str(tmp_path / "cam2.json")) == {"FINISHED"}
    before = snapshot()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.ddfho.detect_hand()
    text = str(err.value)
    assert "no right hand found" in text and text.count("\n") <= 2, text
    assert snapshot() == before
