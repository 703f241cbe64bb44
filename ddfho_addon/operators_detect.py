"""``ddfho.detect_hand``: pose the hand armature from the reference photo.

The photo, the camera's K and (when a hand armature exists) its projection into the
camera as a rough hand box are sent to the worker's interpreter as a hand detection
request (:mod:`ddfho.handpose.request`; Blender has neither torch nor mediapipe).
The fitted pose, in the camera's OpenCV frame, is written into the armature (one is
added when the panel has none), all as one undo step.  When no hand is found the
operator reports one line and changes nothing.  The call blocks Blender while the
detection runs (a few seconds).
"""

from __future__ import annotations

import os

import bpy
import numpy as np
from ddfho.errors import DdfhoError
from ddfho.geometry.blender_camera import opencv_from_blender_matrix_world
from ddfho.handpose.request import detect_in_subprocess

from . import armature as hand_rig
from . import scene_camera
from .job import _image_file, read_image_size
from .preferences import worker_settings
from .worker_launch import resolve_python


def armature_hand_box(arm, cam, K: np.ndarray, size: tuple[int, int]):
    """Pixel box (x0, y0, x1, y1) of the armature's bones seen by ``cam``, or None when
    the armature is not (mostly) in front of the camera and inside the image."""
    R, t = opencv_from_blender_matrix_world(cam.matrix_world)
    mw = np.array(arm.matrix_world, dtype=np.float64)
    pts = []
    for pb in arm.pose.bones:
        for p in (pb.head, pb.tail):
            pts.append(mw[:3, :3] @ np.array(p, dtype=np.float64) + mw[:3, 3])
    cam_pts = np.asarray(pts) @ R.T + t
    if (cam_pts[:, 2] <= 1e-3).any():
        return None
    uv = (cam_pts @ K.T)[:, :2] / cam_pts[:, 2:]
    lo, hi = uv.min(0), uv.max(0)
    w, h = size
    if hi[0] < 0 or hi[1] < 0 or lo[0] > w - 1 or lo[1] > h - 1 or (hi - lo).max() < 8:
        return None
    return [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]


def gather_request(context) -> tuple[dict, list[str]]:
    """The detection request for the panel's inputs (changes nothing) and the
    temporary files to remove afterwards."""
    scene = context.scene
    props = scene.ddfho
    path, _name, temps = _image_file(props)
    try:
        size = read_image_size(path)
        cam = scene_camera.find_camera(scene, props.camera)
        K = scene_camera.camera_intrinsics(scene, cam, size)
        box = None
        if props.armature is not None and not hand_rig.missing_bones(props.armature):
            box = armature_hand_box(props.armature, cam, K, size)
    except Exception:
        for t in temps:
            os.unlink(t)
        raise
    # the rig is a right hand: look for a right hand
    return {"image": path, "K": K.tolist(), "side": "right", "hand_box": box}, temps


def apply_detection(context, record: dict):
    """Write the detected pose into the panel's armature (added when missing); the only
    scene change.  Returns the armature."""
    scene = context.scene
    props = scene.ddfho
    cam = scene_camera.find_camera(scene, props.camera)
    arm = props.armature
    if arm is None or hand_rig.missing_bones(arm):
        arm, _mesh = hand_rig.create_hand_rig(context)
        props.armature = arm
    hand_rig.write_pose(arm, cam, record)
    context.view_layer.update()
    return arm


class DDFHO_OT_detect_hand(bpy.types.Operator):
    """Detect the hand in the reference photo and pose the armature to match (adds one if needed)"""

    bl_idname = "ddfho.detect_hand"
    bl_label = "Detect Hand"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        temps: list[str] = []
        try:
            request, temps = gather_request(context)
            python = resolve_python(worker_settings(context).python)
            record = detect_in_subprocess(python, request)
        except DdfhoError as exc:
            self.report({"ERROR"}, f"DDF-HO: {exc}")
            return {"CANCELLED"}
        finally:
            for t in temps:
                if os.path.exists(t):
                    os.unlink(t)
        arm = apply_detection(context, record)
        d = record.get("detector", {})
        self.report({"INFO"}, f"DDF-HO: posed '{arm.name}' from the photo (confidence {record['confidence']:.2f}, "
                              f"{d.get('stage', '?')}, fit {d.get('reprojection_px', float('nan')):.1f} px)")
        return {"FINISHED"}


_CLASSES = (DDFHO_OT_detect_hand,)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
