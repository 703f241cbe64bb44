"""The hand rig in a real Blender (bpy): build, read, write, deform, rolls."""

import numpy as np
import pytest

import bpy  # noqa: E402
from mathutils import Matrix  # noqa: E402

from ddfho.geometry.blender_camera import opencv_from_blender_matrix_world  # noqa: E402
from ddfho.hand import armature_pose as ap  # noqa: E402
from ddfho.hand import skeleton  # noqa: E402
from ddfho.hand.presets import preset_pose  # noqa: E402
from ddfho_addon import armature  # noqa: E402 - a broken add-on import must fail these tests

pytestmark = pytest.mark.bpy


def _rotation(rng) -> np.ndarray:
    return ap.quaternion_to_matrix(rng.normal(size=4))


def _world(rng, offset=(0.0, 0.0, 0.0)) -> Matrix:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = _rotation(rng), rng.normal(scale=0.3, size=3) + offset
    return Matrix(m.tolist())


@pytest.fixture
def scene():
    """A fresh empty scene with a camera; returns (camera_obj)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    bpy.context.scene.collection.objects.link(cam)
    return cam


def _pose(rng) -> dict:
    return dict(global_orient=rng.normal(size=3).tolist(), pose=rng.normal(scale=0.4, size=45).tolist(),
                transl=rng.normal(scale=0.2, size=3).tolist(), side="right")


def _deformed_camera_vertices(mesh_obj, camera_obj) -> np.ndarray:
    """Blender's deformed mesh (evaluated depsgraph), OpenCV camera frame, (V, 3)."""
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = mesh_obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    world = np.array(evaluated.matrix_world)
    evaluated.to_mesh_clear()
    v = co.reshape(-1, 3).astype(np.float64) @ world[:3, :3].T + world[:3, 3]
    r, t = opencv_from_blender_matrix_world(np.array(camera_obj.matrix_world))
    return v @ r.T + t


def _hand_model_vertices(hand, p) -> np.ndarray:
    out = hand(p["global_orient"], p["pose"], p["transl"])
    return out.vertices[0].numpy()


def _assert_same_pose(a, b, atol):
    for k in ("global_orient", "pose", "transl"):
        np.testing.assert_allclose(a[k], b[k], atol=atol, err_msg=k)


def test_rig_bones_parents_and_skin(scene):
    arm, mesh = armature.create_hand_rig(bpy.context)
    bones = arm.data.bones
    assert sorted(b.name for b in bones) == sorted(ap.RIG_BONE_NAMES)
    for spec in ap.bone_specs():
        bone = bones[spec["name"]]
        assert (bone.parent.name if bone.parent else None) == spec["parent"]
        assert not bone.use_connect
        np.testing.assert_allclose(np.array(bone.head_local), spec["head"], atol=1e-6)
        np.testing.assert_allclose(np.array(bone.tail_local), spec["tail"], atol=1e-6)
    assert mesh.parent == arm
    mods = [m for m in mesh.modifiers if m.type == "ARMATURE"]
    assert len(mods) == 1 and mods[0].object == arm
    assert sorted(g.name for g in mesh.vertex_groups) == sorted(ap.MANO_BONE_NAMES)
    asset_weights = armature.load_rig_asset()["weights"]
    weights = np.zeros_like(asset_weights)
    index = {g.index: ap.MANO_BONE_NAMES.index(g.name) for g in mesh.vertex_groups}
    for v in mesh.data.vertices:
        for g in v.groups:
            weights[v.index, index[g.group]] = g.weight
    np.testing.assert_allclose(weights, asset_weights, atol=1e-7)
    assert armature.missing_bones(arm, include_tips=True) == []
    # the preset is on the fingers, the root is at rest
    got = armature.read_pose(arm, scene)
    np.testing.assert_allclose(got["pose"], preset_pose("relaxed"), atol=1e-6)


def test_pose_round_trip_and_deformed_mesh_equals_hand_model(scene, hand64):
    rng = np.random.default_rng(0)
    arm, mesh = armature.create_hand_rig(bpy.context, name="Hand", preset="flat")
    arm.matrix_world = _world(rng)
    scene.matrix_world = _world(rng, offset=(0.0, -0.6, 0.0))
    for _ in range(3):
        p = _pose(rng)
        armature.write_pose(arm, scene, p)
        got = armature.read_pose(arm, scene)
        assert got["side"] == "right"
        _assert_same_pose(got, p, 1e-5)
        np.testing.assert_allclose(_deformed_camera_vertices(mesh, scene), _hand_model_vertices(hand64, p),
                                   atol=1e-4)


def test_missing_bones(scene):
    arm, _ = armature.create_hand_rig(bpy.context.scene.collection)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    arm.data.edit_bones.remove(arm.data.edit_bones["right_index2"])
    arm.data.edit_bones.remove(arm.data.edit_bones["right_pinky_tip"])
    bpy.ops.object.mode_set(mode="OBJECT")
    assert armature.missing_bones(arm) == ["right_index2"]
    assert armature.missing_bones(arm, include_tips=True) == ["right_index2", "right_pinky_tip"]
    with pytest.raises(armature.DdfhoError, match="right_index2"):
        armature.read_pose(arm, scene)


def test_user_rolled_rig_reads_the_same_pose(scene, hand64):
    """Rolls change the bones' rest frames; a posture set by posed matrices (independent
    of ddfho's inverse) still reads back as the same pose."""
    rng = np.random.default_rng(1)
    arm, mesh = armature.create_hand_rig(bpy.context, preset="flat")
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    for eb in arm.data.edit_bones:
        eb.roll = rng.uniform(-np.pi, np.pi)
    bpy.ops.object.mode_set(mode="OBJECT")
    arm.matrix_world = _world(rng)
    scene.matrix_world = _world(rng, offset=(0.0, -0.6, 0.0))
    bpy.context.view_layer.update()

    p = _pose(rng)
    out = hand64(p["global_orient"], p["pose"], p["transl"])
    rest_j = hand64.j_template.numpy()
    r, t = opencv_from_blender_matrix_world(np.array(scene.matrix_world))
    cam_from_arm = np.eye(4)
    cam_from_arm[:3, :3], cam_from_arm[:3, 3] = r, t
    cam_from_arm = cam_from_arm @ np.array(arm.matrix_world)
    depth = [0] * 16
    for j, par in enumerate(skeleton.PARENTS):
        depth[j] = 0 if par < 0 else depth[par] + 1
    for level in range(max(depth) + 1):  # parents first: Blender solves each bone from its parent
        for j in (j for j in range(16) if depth[j] == level):
            skin = out.transforms[0, j].numpy().copy()  # joint -> camera; moves rest points:
            skin[:3, 3] -= skin[:3, :3] @ rest_j[j]
            rest = np.array(arm.data.bones[ap.MANO_BONE_NAMES[j]].matrix_local)
            posed = np.linalg.inv(cam_from_arm) @ skin @ rest
            arm.pose.bones[ap.MANO_BONE_NAMES[j]].matrix = Matrix(posed.tolist())
        bpy.context.view_layer.update()

    np.testing.assert_allclose(_deformed_camera_vertices(mesh, scene), out.vertices[0].numpy(), atol=1e-4)
    _assert_same_pose(armature.read_pose(arm, scene), p, 1e-5)


def test_hand_inside_a_body_rig(scene, hand64):
    """The wrist bone has a posed parent (a forearm), as in an SMPL-X body rig."""
    rng = np.random.default_rng(2)
    arm, mesh = armature.create_hand_rig(bpy.context, preset="flat")
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    forearm = arm.data.edit_bones.new("right_elbow")
    forearm.head, forearm.tail = (0.25, 0.01, 0.0), (0.0, 0.0, 0.0)
    arm.data.edit_bones["right_wrist"].parent = forearm
    bpy.ops.object.mode_set(mode="OBJECT")
    elbow = arm.pose.bones["right_elbow"]
    elbow.rotation_mode = "QUATERNION"
    elbow.rotation_quaternion = rng.normal(size=4).tolist()
    elbow.location = (0.02, -0.01, 0.03)
    arm.matrix_world = _world(rng)
    scene.matrix_world = _world(rng, offset=(0.0, -0.6, 0.0))
    p = _pose(rng)
    armature.write_pose(arm, scene, p)
    _assert_same_pose(armature.read_pose(arm, scene), p, 1e-5)
    np.testing.assert_allclose(_deformed_camera_vertices(mesh, scene), _hand_model_vertices(hand64, p), atol=1e-4)
