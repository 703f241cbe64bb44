"""``ddfho.add_hand`` (a MANO-style right-hand rig with the open hand's skin) and
``ddfho.hand_preset`` (apply a finger pose preset to the selected hand)."""


import bpy
import numpy as np
from bpy.props import EnumProperty, FloatProperty
from mathutils import Matrix
from ddfho.errors import DdfhoError
from ddfho.hand.presets import PRESETS

from . import armature as hand_rig

#: Hand axes in Blender camera axes for a hand shown palm-first, fingers up:
#: fingers (hand -x) -> camera +y (up), palm (hand -y) -> camera +z (towards the
#: viewer), thumb (hand +z) -> camera +x (right).
_HAND_IN_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _preset_items(self, context):
    return [(p, p.replace("_", " ").title(), f"Finger pose '{p}'") for p in PRESETS]


def hand_in_front_of(cam, distance: float) -> np.ndarray:
    """(4, 4) world matrix that shows the hand palm-first ``distance`` m in front of ``cam``,
    centred in its view (the wrist sits 9 cm below the centre)."""
    local = np.eye(4)
    local[:3, :3] = _HAND_IN_CAMERA
    local[:3, 3] = (0.0, -0.09, -distance)
    cam_world = np.array(cam.matrix_world, dtype=np.float64)
    cam_world[:3, :3] /= np.linalg.norm(cam_world[:3, :3], axis=0)  # ignore camera scale
    return cam_world @ local


class DDFHO_OT_add_hand(bpy.types.Operator):
    """Add a right-hand armature (MANO joints, SMPL-X bone names) skinned to the open hand mesh"""

    bl_idname = "ddfho.add_hand"
    bl_label = "Add Hand"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Pose", items=_preset_items)
    distance: FloatProperty(name="Distance", default=0.5, min=0.05, unit="LENGTH",
                            description="How far in front of the camera to place the hand")

    def execute(self, context):
        scene = context.scene
        props = scene.ddfho
        cam = props.camera or scene.camera
        arm, _mesh = hand_rig.create_hand_rig(context, preset=self.preset)
        if cam is not None and cam.type == "CAMERA":
            arm.matrix_world = Matrix(hand_in_front_of(cam, self.distance).tolist())
        else:
            arm.location = scene.cursor.location
        props.armature = arm
        for obj in context.view_layer.objects:
            obj.select_set(False)
        arm.select_set(True)
        context.view_layer.objects.active = arm
        return {"FINISHED"}


class DDFHO_OT_hand_preset(bpy.types.Operator):
    """Pose the fingers of the panel's hand with a preset (the wrist stays where it is)"""

    bl_idname = "ddfho.hand_preset"
    bl_label = "Apply Pose Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Pose", items=_preset_items)

    @classmethod
    def poll(cls, context):
        return context.scene.ddfho.armature is not None

    def execute(self, context):
        arm = context.scene.ddfho.armature
        try:
            hand_rig.require_bones(arm)
        except DdfhoError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        hand_rig.set_preset(arm, self.preset)
        return {"FINISHED"}


_CLASSES = (DDFHO_OT_add_hand, DDFHO_OT_hand_preset)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
