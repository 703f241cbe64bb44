"""The add-on in real Blender (bpy module): registration, the operators, a full
reconstruction through a real worker process, cancel, and bad inputs that must leave
the scene untouched with a clear message."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.addon.addon_helpers import domain_centre_world, fixed_shape_checkpoint, snapshot, write_photo

import bpy  # noqa: E402
pytestmark = pytest.mark.bpy

ADDON = "ddfho_addon"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return fixed_shape_checkpoint(tmp_path_factory.mktemp("ck") / "fixed.pt")


@pytest.fixture()
def addon():
    import addon_utils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(ADDON, default_set=True)
    prefs = bpy.context.preferences.addons[ADDON].preferences
    prefs.worker_python = sys.executable  # the test venv has ddfho and torch
    yield prefs
    addon_utils.disable(ADDON, default_set=True)


@pytest.fixture()
def posed_scene(addon, checkpoint, tmp_path):
    """Photo as reference, camera matched to it, a posed hand in front of the camera."""
    photo = write_photo(tmp_path / "mug photo.png")
    (tmp_path / "cam.json").write_text(json.dumps({"K": [[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]]}))
    assert bpy.ops.ddfho.set_reference(filepath=str(photo), camera_file=str(tmp_path / "cam.json")) == {"FINISHED"}
    assert bpy.ops.ddfho.add_hand(preset="wrap", distance=0.45) == {"FINISHED"}
    addon.checkpoint = str(checkpoint)
    bpy.context.scene.ddfho.quality = "draft"
    return photo


def test_register_unregister_register():
    import addon_utils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    for _ in range(2):
        addon_utils.enable(ADDON, default_set=True)
        assert hasattr(bpy.types, "DDFHO_PT_main") and hasattr(bpy.types.Scene, "ddfho")
        assert "reconstruct" in dir(bpy.ops.ddfho) and "add_hand" in dir(bpy.ops.ddfho)
        addon_utils.disable(ADDON, default_set=True)
        assert not hasattr(bpy.types, "DDFHO_PT_main") and not hasattr(bpy.types.Scene, "ddfho")


def test_set_reference_matches_camera_to_photo(addon, tmp_path):
    from ddfho.geometry.blender_camera import intrinsics_from_blender

    photo = write_photo(tmp_path / "ref.png", 200, 150)
    K = np.array([[310.0, 0, 97.5], [0, 310.0, 77.0], [0, 0, 1]])
    (tmp_path / "cam.json").write_text(json.dumps({"K": K.tolist()}))
    assert bpy.ops.ddfho.set_reference(filepath=str(photo), camera_file=str(tmp_path / "cam.json")) == {"FINISHED"}
    scene = bpy.context.scene
    cam = scene.camera
    assert cam is not None and cam.data.show_background_images
    assert cam.data.background_images[0].image.filepath == str(photo)
    assert (scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage) == (200, 150, 100)
    d = cam.data
    K2 = intrinsics_from_blender(d.lens, d.sensor_width, d.sensor_height, d.sensor_fit, d.shift_x, d.shift_y, 200, 150)
    np.testing.assert_allclose(K2, K, atol=1e-3)


def test_add_hand_puts_a_skinned_rig_in_front_of_the_camera(addon, tmp_path):
    from bpy_extras.object_utils import world_to_camera_view

    bpy.ops.ddfho.set_reference(filepath=str(write_photo(tmp_path / "p.png")), focal_px=200.0)
    before = set(bpy.data.objects.keys())
    assert bpy.ops.ddfho.add_hand(preset="relaxed") == {"FINISHED"}
    new = [bpy.data.objects[n] for n in set(bpy.data.objects.keys()) - before]
    arm = next(o for o in new if o.type == "ARMATURE")
    mesh = next(o for o in new if o.type == "MESH")
    assert bpy.context.scene.ddfho.armature == arm and mesh.parent == arm
    assert any(m.type == "ARMATURE" and m.object == arm for m in mesh.modifiers)
    scene = bpy.context.scene
    for bone in arm.pose.bones:
        p = world_to_camera_view(scene, scene.camera, arm.matrix_world @ bone.head)
        assert 0 < p.x < 1 and 0 < p.y < 1 and p.z > 0, bone.name


def test_reconstruct_inserts_the_object_where_the_hand_is(posed_scene):
    from bpy_extras.object_utils import world_to_camera_view

    from ddfho_addon import armature, job

    scene = bpy.context.scene
    hand = armature.read_pose(scene.ddfho.armature, scene.camera)
    before = snapshot()
    assert bpy.ops.ddfho.reconstruct() == {"FINISHED"}
    after = snapshot()
    added = set(after["objects"]) - set(before["objects"])
    assert added == {"mug photo"}  # named after the image
    obj = bpy.data.objects["mug photo"]
    assert [c.name for c in obj.users_collection] == [job.COLLECTION_NAME]
    assert obj.active_material is not None and len(obj.data.polygons) > 100
    verts = np.array([obj.matrix_world @ v.co for v in obj.data.vertices])
    centre, radius = domain_centre_world(hand, np.array(scene.camera.matrix_world))
    # the fixed-shape model fills (part of) the hand's domain ball: the result is there
    assert np.linalg.norm(verts - centre, axis=1).max() < 1.05 * radius
    # centred: its bounding box's middle within a tenth of the ball (the posed hand cuts into
    # one side of the blob; and the vertex mean is not the centre of a mesh decimated where flat)
    assert np.linalg.norm(0.5 * (verts.min(0) + verts.max(0)) - centre) < 0.1 * radius
    from mathutils import Vector

    seen = [world_to_camera_view(scene, scene.camera, Vector(p)) for p in verts[::50]]
    assert all(p.z > 0 for p in seen)  # all in front of the camera
    middle = world_to_camera_view(scene, scene.camera, Vector(verts.mean(0)))
    assert 0 < middle.x < 1 and 0 < middle.y < 1  # and in the picture
    # nothing else in the scene changed
    for key in before:
        if key not in ("objects", "meshes", "materials", "collections", "object_state", "collection_objects",
                       "scene_children"):
            assert before[key] == after[key], key
    assert {k: v for k, v in after["object_state"].items() if k != "mug photo"} == before["object_state"]


def test_modal_steps_return_at_once_and_stream_progress(posed_scene):
    """The modal operator's steps, driven as its timer does: starting returns while the
    worker has yet to finish (Blender gets control back), and progress reaches the panel
    while the worker runs."""
    from ddfho_addon.operators_reconstruct import finish_job, prepare_job, update_status

    wm = bpy.context.window_manager
    t0 = time.monotonic()
    job = prepare_job(bpy.context)
    returned = time.monotonic()
    assert wm.ddfho_status.running and not job.done
    shown = []  # (time, progress shown in the panel)
    while not update_status(bpy.context, job):
        shown.append((time.monotonic(), wm.ddfho_status.progress))
        time.sleep(0.05)
    # "received" is stamped by the client's reader thread when the worker's line arrives,
    # not by poll(): a prepare_job that waited for the worker would return after it.
    result_received = job.result["received"]
    assert returned < result_received, (returned - t0, result_received - t0)
    result, level, message = finish_job(bpy.context, job)
    assert result == {"FINISHED"}, message
    assert not wm.ddfho_status.running and "mug photo" in bpy.data.objects
    arrivals = [e["received"] for e in job.events if e["type"] == "progress"]
    assert len(arrivals) >= 3 and arrivals == sorted(arrivals)
    distinct = sorted({round(p, 3) for _, p in shown})
    assert len(distinct) >= 3  # the panel saw the progress move while the worker ran
    print(f"invoke work {1000 * job.invoke_seconds:.1f} ms (start returned after {1000 * (returned - t0):.1f} ms); "
          f"result {result_received - returned:.2f} s after; {len(arrivals)} progress events")


def test_later_reconstructions_use_the_warm_worker(posed_scene, tmp_path):
    """Two reconstructions in one worker process (the model stays loaded), a third after a
    changed checkpoint (reloaded in the same process); disabling the add-on stops it."""
    import addon_utils

    from ddfho_addon.operators_reconstruct import finish_job, prepare_job, update_status

    def reconstruct():
        job = prepare_job(bpy.context)
        while not update_status(bpy.context, job):
            time.sleep(0.05)
        served = (job.worker_pid, job.result)
        assert finish_job(bpy.context, job)[0] == {"FINISHED"}, job.error
        return served

    pid, first = reconstruct()
    pid2, second = reconstruct()
    assert pid2 == pid and first["model_loaded"] and not second["model_loaded"]
    bpy.context.preferences.addons[ADDON].preferences.checkpoint = str(
        fixed_shape_checkpoint(tmp_path / "other.pt"))
    pid3, third = reconstruct()
    assert pid3 == pid and third["model_loaded"]
    addon_utils.disable(ADDON, default_set=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        raise AssertionError(f"the worker {pid} outlived the add-on")
    addon_utils.enable(ADDON, default_set=True)  # for the fixture's disable


def test_start_worker_at_once_preference(addon):
    """With the preference, enabling the add-on starts the worker (the timer it registers
    runs the start; background mode has no event loop, so it is called here)."""
    from ddfho_addon import preferences, worker_launch

    addon.start_at_once = False
    preferences._start_worker_at_once()
    assert worker_launch.POOL.worker is None
    addon.start_at_once = True
    preferences._start_worker_at_once()
    worker = worker_launch.POOL.worker
    assert worker is not None and worker.alive and worker.python == sys.executable
    assert worker.idle_timeout_s == addon.idle_timeout_s


def test_cancel_button_stops_the_worker_and_changes_nothing(posed_scene):
    from ddfho_addon.operators_reconstruct import finish_job, prepare_job, update_status

    before = snapshot()
    job = prepare_job(bpy.context)
    deadline = time.monotonic() + 60
    while not any(e["type"] == "progress" for e in job.events) and time.monotonic() < deadline:
        update_status(bpy.context, job)
        time.sleep(0.02)
    assert bpy.ops.ddfho.cancel() == {"FINISHED"}
    while not update_status(bpy.context, job):
        time.sleep(0.02)
    result, level, message = finish_job(bpy.context, job)
    assert result == {"CANCELLED"} and level == "WARNING" and "cancelled" in message
    assert job.cancelled and job.error is None
    assert snapshot() == before


def _break_image(tmp_path):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n this is not an image")
    bpy.context.scene.ddfho.image_path = str(bad)


def _no_image(tmp_path):
    bpy.context.scene.ddfho.image_path = ""


def _missing_bone(tmp_path):
    arm = bpy.context.scene.ddfho.armature
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    arm.data.edit_bones.remove(arm.data.edit_bones["right_ring2"])
    bpy.ops.object.mode_set(mode="OBJECT")


def _no_camera(tmp_path):
    bpy.context.scene.camera = None


def _missing_checkpoint(tmp_path):
    bpy.context.preferences.addons[ADDON].preferences.checkpoint = str(tmp_path / "nowhere.pt")


def _corrupt_checkpoint(tmp_path):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(os.urandom(2048))
    bpy.context.preferences.addons[ADDON].preferences.checkpoint = str(bad)


def _python_without_torch(tmp_path):
    venv = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    bpy.context.preferences.addons[ADDON].preferences.worker_python = str(venv / "bin" / "python")


def _fake_worker(tmp_path, body: str) -> str:
    script = tmp_path / "fake-python"
    script.write_text("#!/bin/sh\n" + body + "\n")
    script.chmod(0o755)
    return str(script)


def _crashing_worker(tmp_path):
    prefs = bpy.context.preferences.addons[ADDON].preferences
    prefs.worker_python = _fake_worker(tmp_path, "echo 'Segmentation fault' >&2; exit 139")


def _hanging_worker(tmp_path):
    prefs = bpy.context.preferences.addons[ADDON].preferences
    prefs.worker_python = _fake_worker(tmp_path, "exec sleep 120")
    prefs.stall_timeout_s = 5.0


BAD_INPUTS = {
    "no image": (_no_image, "no reference image"),
    "unreadable image": (_break_image, "cannot read the reference image"),
    "armature missing bones": (_missing_bone, "lacks the bones right_ring2"),
    "no camera": (_no_camera, "no camera"),
    "missing checkpoint": (_missing_checkpoint, "nowhere.pt"),
    "corrupt checkpoint": (_corrupt_checkpoint, "corrupt.pt"),
    "worker without torch": (_python_without_torch, "Worker Python"),
    "crashing worker": (_crashing_worker, "139"),
    "hanging worker": (_hanging_worker, "stopped responding"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_reports_and_leaves_the_scene_unchanged(posed_scene, tmp_path, case):
    spoil, message = BAD_INPUTS[case]
    spoil(tmp_path)
    before = snapshot()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.ddfho.reconstruct()
    text = str(err.value)
    assert message in text, text
    assert text.count("\n") <= 2  # one line (Blender prefixes "Error: ")
    assert snapshot() == before


def test_check_worker_button(addon, tmp_path):
    assert bpy.ops.ddfho.check_worker() == {"FINISHED"}  # the test venv has ddfho and torch
    _python_without_torch(tmp_path)
    with pytest.raises(RuntimeError, match="bare/bin/python"):
        bpy.ops.ddfho.check_worker()


class _RecordingLayout:
    """Stands in for UILayout (no window in background mode): checks that every
    property and operator the panel names exists."""

    def __init__(self, seen):
        self.seen = seen

    def box(self):
        return self

    def row(self, **kw):
        return self

    def label(self, **kw):
        self.seen.append(("label", kw.get("text")))

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, name
        self.seen.append(("prop", name))

    def operator(self, idname, **kw):
        module, name = idname.split(".")
        assert name in dir(getattr(bpy.ops, module)), idname
        self.seen.append(("operator", idname))

    def operator_menu_enum(self, idname, prop, **kw):
        self.operator(idname)

    def progress(self, factor, type, text):
        assert 0 <= factor <= 1
        self.seen.append(("progress", text))


def test_panel_draws_its_inputs_and_the_running_state(addon):
    from ddfho_addon.panel import DDFHO_PT_main

    status = bpy.context.window_manager.ddfho_status
    for running in (False, True):
        status.running, status.progress, status.stage = running, 0.4, "querying rays"
        seen = []
        panel = type("P", (), {"layout": _RecordingLayout(seen)})()
        DDFHO_PT_main.draw(panel, bpy.context)
        kinds = {s[1] for s in seen}
        assert {"image_source", "image_path", "camera", "armature", "quality", "checkpoint"} <= kinds
        assert {"ddfho.set_reference", "ddfho.add_hand", "ddfho.hand_preset"} <= kinds
        if running:
            assert "ddfho.cancel" in kinds and ("progress", "querying rays 40%") in seen
        else:
            assert "ddfho.reconstruct" in kinds
    status.running = False
