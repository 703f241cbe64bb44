"""The hand rig in Blender: build it, read its MANO pose, write a pose into it.

A thin bpy adapter: it reads numbers off the armature and camera and hands them to
:mod:`ddfho.hand.armature_pose` (numpy), which holds all the math and conventions.
Poses are MANO ``global_orient`` / ``pose`` / ``transl`` in the OpenCV frame of the
given camera object, as in ddfho's hand JSON.

Works headless (``blender -b`` or the ``bpy`` module): data-blocks are made with the
``bpy.data`` API; only creating edit bones needs a short trip into edit mode.
"""

from __future__ import annotations

import contextlib

import bpy
import numpy as np
from mathutils import Matrix, Quaternion

from ddfho.errors import DdfhoError
from ddfho.hand import armature_pose as ap
from ddfho.hand.presets import preset_pose
from ddfho.hand.rig_asset import load_rig_asset


def _np(m) -> np.ndarray:
    """A mathutils Matrix / Vector / Quaternion as a float64 array (rows as displayed)."""
    return np.array(m, dtype=np.float64)


def _require_type(obj, kind: str, what: str) -> None:
    if obj is None or getattr(obj, "type", None) != kind:
        name = getattr(obj, "name", None)
        raise DdfhoError(f"{what} {name!r} is not a {kind.lower()} object; pick the hand {what} "
                         f"({kind} object) in the DDF-HO panel")


# ---------------------------------------------------------------- building the rig

def _collection_and_layer(context_or_collection):
    """Where new objects go, and the view layer used for edit mode."""
    if isinstance(context_or_collection, bpy.types.Collection):
        return context_or_collection, bpy.context.view_layer
    ctx = context_or_collection
    return (ctx.collection or ctx.scene.collection), ctx.view_layer


@contextlib.contextmanager
def _edit_mode(obj, view_layer):
    """Edit mode on ``obj`` for the duration, then object mode with ``obj`` active."""
    previous = view_layer.objects.active
    if bpy.context.mode != "OBJECT" and previous is not None:
        with bpy.context.temp_override(active_object=previous, object=previous):
            bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = obj
    override = dict(view_layer=view_layer, active_object=obj, object=obj, selected_objects=[obj],
                    selected_editable_objects=[obj])
    with bpy.context.temp_override(**override):
        bpy.ops.object.mode_set(mode="EDIT")
        try:
            yield
        finally:
            bpy.ops.object.mode_set(mode="OBJECT")


def _add_bones(arm_obj, view_layer, joints21: np.ndarray) -> None:
    with _edit_mode(arm_obj, view_layer):
        ebones = arm_obj.data.edit_bones
        for spec in ap.bone_specs(joints21):
            eb = ebones.new(spec["name"])
            eb.head, eb.tail = spec["head"].tolist(), spec["tail"].tolist()
            eb.align_roll(spec["up"].tolist())
            eb.use_connect = False
            eb.use_deform = spec["name"] in ap.MANO_BONE_NAMES
            if spec["parent"] is not None:
                eb.parent = ebones[spec["parent"]]


def _skinned_mesh(name: str, asset: dict, arm_obj, collection):
    """Mesh object of the open hand, parented to ``arm_obj``, one vertex group per MANO bone."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(asset["vertices"].astype(np.float64).tolist(), [], asset["faces"].tolist())
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), dtype=bool))
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    obj.parent = arm_obj
    weights = asset["weights"]
    for j, bone in enumerate(ap.MANO_BONE_NAMES):
        group = obj.vertex_groups.new(name=bone)
        for v in np.flatnonzero(weights[:, j] > 0):
            group.add([int(v)], float(weights[v, j]), "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_obj
    mod.use_vertex_groups, mod.use_bone_envelopes = True, False
    return obj


def create_hand_rig(context_or_collection, name: str = "DDF-HO Hand", preset: str = "relaxed"):
    """Build ddfho's hand rig: an armature with :data:`~ddfho.hand.armature_pose.RIG_BONE_NAMES`
    and the open hand's skinned mesh, posed with ``preset``.

    Args:
        context_or_collection: a ``bpy.types.Context`` (objects go to its active
            collection) or a ``bpy.types.Collection`` (in the current view layer).
        name: armature object name; the mesh is ``name + " Mesh"``.
        preset: a name of :data:`ddfho.hand.presets.PRESETS`.
    Returns:
        ``(armature_obj, mesh_obj)``; armature space is the hand frame (metres), the
        armature object sits at the world origin.
    """
    preset_pose(preset)  # fail on an unknown preset before creating anything
    asset = load_rig_asset()
    collection, view_layer = _collection_and_layer(context_or_collection)
    arm_obj = bpy.data.objects.new(name, bpy.data.armatures.new(name))
    arm_obj.show_in_front = True
    collection.objects.link(arm_obj)
    _add_bones(arm_obj, view_layer, asset["joints"])
    mesh_obj = _skinned_mesh(f"{name} Mesh", asset, arm_obj, collection)
    for pb in arm_obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    set_preset(arm_obj, preset)
    return arm_obj, mesh_obj


# ---------------------------------------------------------------- reading and writing poses

def missing_bones(armature_obj, include_tips: bool = False) -> list[str]:
    """Names of the rig's bones that ``armature_obj`` lacks (MANO bones; tips too if asked)."""
    _require_type(armature_obj, "ARMATURE", "armature")
    names = ap.RIG_BONE_NAMES if include_tips else ap.MANO_BONE_NAMES
    return [n for n in names if n not in armature_obj.data.bones]


def require_bones(armature_obj) -> None:
    """Raise a one-line DdfhoError naming the MANO bones ``armature_obj`` lacks, if any."""
    missing = missing_bones(armature_obj)
    if missing:
        raise DdfhoError(f"the armature '{armature_obj.name}' lacks the bones {', '.join(missing)}; use a hand from "
                         "Add Hand or rename the bones as in the SMPL-X add-on (right_wrist, right_index1, ...)")


def _rest_matrices(armature_obj) -> dict[str, np.ndarray]:
    return {b.name: _np(b.matrix_local) for b in armature_obj.data.bones}


def _local_rotation(pb) -> np.ndarray:
    """Pose-bone rotation (w, x, y, z) in its rest frame, whatever its rotation mode."""
    if pb.rotation_mode == "QUATERNION":
        return _np(pb.rotation_quaternion)
    return _np(pb.matrix_basis.to_quaternion())


def _pose_bone(armature_obj, name: str):
    pb = armature_obj.pose.bones.get(name)
    if pb is None:
        raise DdfhoError(f"armature {armature_obj.name!r} has no bone {name}; add it or use a DDF-HO hand rig")
    return pb


def read_pose(armature_obj, camera_obj, template_joints=None) -> dict:
    """The MANO pose of a hand armature, in ``camera_obj``'s OpenCV frame.

    Args:
        armature_obj: an armature with the 16 MANO bones (any rolls, any rest frame).
        camera_obj: the camera the pose is relative to.
        template_joints: rest joints (16 or 21, 3) of the hand model the pose is for;
            default ddfho's open hand.
    Returns:
        ``dict(global_orient=[3], pose=[45], transl=[3], side="right")`` as lists of
        floats (radians, metres), ready for ddfho's hand JSON.
    """
    _require_type(armature_obj, "ARMATURE", "armature")
    _require_type(camera_obj, "CAMERA", "camera")
    require_bones(armature_obj)
    root = _pose_bone(armature_obj, ap.ROOT_BONE)
    root_matrix = None
    if root.parent is not None:  # a hand inside a body rig: its posed matrix needs the parents
        bpy.context.view_layer.update()
        root_matrix = _np(root.matrix)
    local = {n: _local_rotation(_pose_bone(armature_obj, n)) for n in ap.MANO_BONE_NAMES}
    out = ap.pose_from_armature(_rest_matrices(armature_obj), local, _np(root.location),
                                _np(armature_obj.matrix_world), _np(camera_obj.matrix_world),
                                template_joints, root_matrix=root_matrix)
    return {k: v.tolist() for k, v in out.items()} | {"side": "right"}


def _set_bone(pb, quat, location=(0.0, 0.0, 0.0)) -> None:
    pb.rotation_mode = "QUATERNION"
    pb.rotation_quaternion = Quaternion(np.asarray(quat).tolist())
    pb.location = tuple(location)
    pb.scale = (1.0, 1.0, 1.0)


def write_pose(armature_obj, camera_obj, pose_dict: dict, template_joints=None) -> None:
    """Pose a hand armature so that :func:`read_pose` gives ``pose_dict`` back.

    Args:
        armature_obj, camera_obj, template_joints: as :func:`read_pose`.
        pose_dict: ``pose`` (45), optional ``global_orient`` (3), ``transl`` (3) in the
            camera's OpenCV frame, ``side`` (only "right").  Other keys are ignored.
    Sets every rig bone's rotation (quaternion mode), clears locations and scales, and
    puts the root where ``transl`` says.
    """
    _require_type(armature_obj, "ARMATURE", "armature")
    _require_type(camera_obj, "CAMERA", "camera")
    if pose_dict.get("side", "right") != "right":
        raise DdfhoError("the hand rig is a right hand; mirror a left-hand pose to a right hand first "
                         "(ddfho.hand.mirror.left_to_right_pose)")
    if "pose" not in pose_dict:
        raise DdfhoError("the hand pose has no 'pose' (45 numbers); give the 45-D articulation")
    rest = _rest_matrices(armature_obj)
    local, root_location = ap.armature_from_pose(
        rest, pose_dict.get("global_orient"), pose_dict["pose"], pose_dict.get("transl"),
        _np(armature_obj.matrix_world), _np(camera_obj.matrix_world), template_joints)
    for name, quat in local.items():
        _set_bone(_pose_bone(armature_obj, name), quat)
    root = _pose_bone(armature_obj, ap.ROOT_BONE)
    if root.parent is None:
        root.location = root_location.tolist()
    else:  # Blender solves the parent chain when a posed matrix is assigned
        basis = np.eye(4)
        basis[:3, :3] = ap.quaternion_to_matrix(local[ap.ROOT_BONE])
        basis[:3, 3] = root_location
        bpy.context.view_layer.update()
        root.matrix = Matrix((rest[ap.ROOT_BONE] @ basis).tolist())


def set_preset(armature_obj, preset_name: str) -> None:
    """Give the fingers a preset articulation (:data:`ddfho.hand.presets.PRESETS`); the
    root bone (wrist rotation and location) is left as it is."""
    _require_type(armature_obj, "ARMATURE", "armature")
    quats = ap.finger_rotations(_rest_matrices(armature_obj), preset_pose(preset_name))
    for name, quat in quats.items():
        _set_bone(_pose_bone(armature_obj, name), quat)
