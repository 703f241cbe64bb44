"""Armature <-> MANO pose (numpy, no bpy): Blender's bone chain simulated in float64."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ddfho.errors import DdfhoError
from ddfho.geometry.blender_camera import opencv_from_blender_matrix_world
from ddfho.hand import armature_pose as ap
from ddfho.hand import skeleton
from ddfho.hand.model import HandModel
from ddfho.hand.template_skeleton import rest_extended_joints

REST = rest_extended_joints()


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return ap.quaternion_to_matrix(q)


def rigid(rot, trans) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, trans
    return m


def random_rig(rng, joints21=REST, frame=np.eye(4)):
    """Rest matrices of a rig with heads at ``frame @ joints`` and random rest rotations
    (every bone a random roll and more), as Blender's ``bone.matrix_local``."""
    heads = {s["name"]: s["head"] for s in ap.bone_specs(joints21)}
    return {n: frame @ rigid(random_rotation(rng), h) for n, h in heads.items()}


def random_pose(rng, scale=0.6):
    return dict(global_orient=rng.normal(size=3), pose=rng.normal(scale=scale, size=45),
                transl=rng.normal(scale=0.3, size=3))


def random_worlds(rng):
    arm = rigid(random_rotation(rng), rng.normal(size=3))
    cam = rigid(random_rotation(rng), rng.normal(size=3))
    return arm, cam


def blender_chain(rest, local, root_location) -> dict[str, np.ndarray]:
    """Posed armature-space matrices as Blender computes them: P_j = P_par B_par^-1 B_j L_j."""
    out = {}
    for spec in ap.bone_specs():
        name, parent = spec["name"], spec["parent"]
        basis = rigid(ap.quaternion_to_matrix(local[name]), root_location if parent is None else np.zeros(3))
        chain = rest[name] @ basis
        out[name] = chain if parent is None else out[parent] @ np.linalg.inv(rest[parent]) @ chain
    return out


def camera_joints(rest, local, root_location, arm, cam) -> np.ndarray:
    """The 16 posed bone heads (MANO joints), OpenCV camera frame (16, 3)."""
    r, t = opencv_from_blender_matrix_world(cam)
    posed = blender_chain(rest, local, root_location)
    heads = np.stack([(arm @ posed[n])[:3, 3] for n in ap.MANO_BONE_NAMES])
    return heads @ r.T + t


def joint_model(joints16) -> HandModel:
    """A HandModel whose 'mesh' is its 16 joints (one weight each), float64."""
    return HandModel(v_template=joints16, faces=[[0, 1, 2]], weights=np.eye(16), j_template=joints16,
                     tip_rest=REST[16:], name="joints", dtype=torch.float64)


def model_joints(model, p) -> np.ndarray:
    out = model(p["global_orient"], p["pose"], p["transl"])
    np.testing.assert_allclose(out.vertices[0].numpy(), out.joints[0].numpy(), atol=1e-12)
    return out.joints[0].numpy()


def assert_same_pose(a, b, atol=1e-9):
    for k in ("global_orient", "pose", "transl"):
        np.testing.assert_allclose(a[k], b[k], atol=atol, err_msg=k)


# ---------------------------------------------------------------- rig layout

def test_bone_specs_layout():
    specs = ap.bone_specs()
    assert [s["name"] for s in specs] == list(ap.RIG_BONE_NAMES)
    assert len(ap.RIG_BONE_NAMES) == 21 and ap.TIP_BONE_NAMES[0] == "right_thumb_tip"
    by_name = {s["name"]: s for s in specs}
    for j, name in enumerate(ap.MANO_BONE_NAMES):
        parent = skeleton.PARENTS[j]
        assert by_name[name]["parent"] == (ap.MANO_BONE_NAMES[parent] if parent >= 0 else None)
        np.testing.assert_array_equal(by_name[name]["head"], REST[j])
    np.testing.assert_array_equal(by_name["right_wrist"]["tail"], REST[4])
    np.testing.assert_array_equal(by_name["right_index1"]["tail"], REST[2])
    np.testing.assert_array_equal(by_name["right_thumb3"]["tail"], REST[skeleton.TIP_IDS["thumb"]])
    tip = by_name["right_pinky_tip"]
    assert tip["parent"] == "right_pinky3"
    np.testing.assert_array_equal(tip["head"], REST[skeleton.TIP_IDS["pinky"]])
    assert np.linalg.norm(tip["tail"] - tip["head"]) == pytest.approx(0.01)
    names = [s["name"] for s in specs]
    assert all(s["parent"] is None or names.index(s["parent"]) < i for i, s in enumerate(specs))


# ---------------------------------------------------------------- the conversion

def test_round_trip_random_rolls_and_worlds():
    rng = np.random.default_rng(1)
    for _ in range(10):
        rest = random_rig(rng)
        arm, cam = random_worlds(rng)
        p = random_pose(rng)
        local, loc = ap.armature_from_pose(rest, p["global_orient"], p["pose"], p["transl"], arm, cam)
        assert set(local) == set(ap.RIG_BONE_NAMES)
        for n in ap.TIP_BONE_NAMES:
            np.testing.assert_array_equal(local[n], [1, 0, 0, 0])
        assert_same_pose(ap.pose_from_armature(rest, local, loc, arm, cam), p)


def test_blender_chain_joints_equal_hand_model_joints():
    """The strongest check: Blender's P_j chain puts every joint where HandModel does."""
    rng = np.random.default_rng(2)
    model = joint_model(REST[:16])
    for _ in range(5):
        rest = random_rig(rng)
        arm, cam = random_worlds(rng)
        local = {n: rng.normal(size=4) for n in ap.RIG_BONE_NAMES}  # any (unnormalised) rotations
        loc = rng.normal(scale=0.1, size=3)
        p = ap.pose_from_armature(rest, local, loc, arm, cam)
        np.testing.assert_allclose(camera_joints(rest, local, loc, arm, cam), model_joints(model, p), atol=1e-12)


def test_rig_in_another_frame_and_root_not_at_origin():
    """A body rig (hand rest rotated and moved) for a model whose wrist is not at 0 (MANO)."""
    rng = np.random.default_rng(3)
    template = REST + np.array([0.09, -0.005, 0.007])  # a MANO-like rest: J_0 != 0
    model = joint_model(template[:16])
    for _ in range(5):
        frame = rigid(random_rotation(rng), rng.normal(size=3))
        rest = random_rig(rng, template, frame)
        arm, cam = random_worlds(rng)
        p = random_pose(rng)
        local, loc = ap.armature_from_pose(rest, p["global_orient"], p["pose"], p["transl"], arm, cam,
                                           template_joints=template)
        np.testing.assert_allclose(camera_joints(rest, local, loc, arm, cam), model_joints(model, p), atol=1e-12)
        assert_same_pose(ap.pose_from_armature(rest, local, loc, arm, cam, template_joints=template), p)


def test_root_matrix_of_a_parented_root():
    rng = np.random.default_rng(4)
    rest = random_rig(rng)
    arm, cam = random_worlds(rng)
    local = {n: rng.normal(size=4) for n in ap.RIG_BONE_NAMES}
    loc = rng.normal(scale=0.1, size=3)
    root = blender_chain(rest, local, loc)["right_wrist"]
    a = ap.pose_from_armature(rest, local, loc, arm, cam)
    b = ap.pose_from_armature(rest, local, np.zeros(3), arm, cam, root_matrix=root)
    assert_same_pose(a, b, 1e-12)


def test_finger_rotations_ignore_root_and_worlds():
    rng = np.random.default_rng(5)
    rest = random_rig(rng)
    arm, cam = random_worlds(rng)
    p = random_pose(rng)
    local, _ = ap.armature_from_pose(rest, p["global_orient"], p["pose"], p["transl"], arm, cam)
    fingers = ap.finger_rotations(rest, p["pose"])
    assert set(fingers) == set(ap.RIG_BONE_NAMES) - {"right_wrist"}
    for n, q in fingers.items():
        np.testing.assert_allclose(q, local[n], atol=1e-12)


def test_missing_bones_are_named():
    rng = np.random.default_rng(6)
    rest = random_rig(rng)
    arm, cam = random_worlds(rng)
    local = {n: [1.0, 0, 0, 0] for n in ap.MANO_BONE_NAMES}
    del rest["right_index2"], rest["right_thumb3"]
    with pytest.raises(DdfhoError, match="right_index2, right_thumb3"):
        ap.pose_from_armature(rest, local, np.zeros(3), arm, cam)
    with pytest.raises(DdfhoError, match="right_index2"):
        ap.armature_from_pose(rest, None, np.zeros(45), None, arm, cam)
    rest = random_rig(rng)
    del rest["right_ring_tip"]  # tip bones are optional
    ap.pose_from_armature(rest, local, np.zeros(3), arm, cam)
    del local["right_middle1"]
    with pytest.raises(DdfhoError, match="right_middle1"):
        ap.pose_from_armature(rest, local, np.zeros(3), arm, cam)


def test_scaled_armature_is_rejected():
    rng = np.random.default_rng(7)
    rest = random_rig(rng)
    arm, cam = random_worlds(rng)
    local = {n: [1.0, 0, 0, 0] for n in ap.MANO_BONE_NAMES}
    nearly = arm @ np.diag([1.005, 1.0, 1.0, 1.0])
    ap.pose_from_armature(rest, local, np.zeros(3), nearly, cam)
    for scale in ([1.05, 1.0, 1.0], [2.0, 2.0, 2.0], [-1.0, 1.0, 1.0]):
        with pytest.raises(DdfhoError, match="Ctrl\\+A"):
            ap.pose_from_armature(rest, local, np.zeros(3), arm @ np.diag([*scale, 1.0]), cam)


def test_rig_of_the_wrong_size_is_rejected():
    rng = np.random.default_rng(8)
    rest = random_rig(rng, REST * 100.0)  # modelled in centimetres
    arm, cam = random_worlds(rng)
    with pytest.raises(DdfhoError, match="metres"):
        ap.armature_from_pose(rest, None, np.zeros(45), None, arm, cam)


def test_imports_without_torch():
    code = ("import sys; sys.modules['torch'] = None\n"
            "from ddfho.hand import armature_pose, presets, rig_asset\n"
            "import numpy as np\n"
            "rest = {s['name']: np.eye(4) for s in armature_pose.bone_specs()}\n"
            "for s in armature_pose.bone_specs(): rest[s['name']][:3, 3] = s['head']\n"
            "armature_pose.armature_from_pose(rest, None, np.zeros(45), None, np.eye(4), np.eye(4))\n"
            "assert rig_asset.load_rig_asset()['weights'].shape[1] == 16\n"
            "assert 'torch' not in sys.modules or sys.modules['torch'] is None\n")
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root / "core"), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root)
    assert res.returncode == 0, res.stderr


# ---------------------------------------------------------------- the shipped rig asset

def test_shipped_rig_asset_is_the_hand_the_template_builds():
    """The asset must follow the template source; the build differs by CPU, so compare surfaces.

    Vertex positions from marching cubes and decimation move by up to ~0.6 mm between
    machines (and the vertex order changes), so the check is geometric: the same
    sizes, the same joints, surfaces within 1.5 mm of each other, the same skin weights
    at matching points.  Any real change to the template moves more than that.
    """
    import trimesh
    from scipy.spatial import cKDTree

    from ddfho.hand.rig_asset import REGENERATE, RIG_ASSET_PATH, build_rig_asset, load_rig_asset

    shipped, built = load_rig_asset(), build_rig_asset()
    fix = f"the shipped {RIG_ASSET_PATH.name} is out of date; regenerate it: `{REGENERATE}`"
    for key in ("vertices", "faces", "weights", "joints"):
        assert shipped[key].shape == built[key].shape and shipped[key].dtype == built[key].dtype, fix
    np.testing.assert_allclose(shipped["joints"], built["joints"], atol=1e-9, rtol=0, err_msg=fix)
    np.testing.assert_allclose(shipped["weights"].sum(1), 1.0, atol=1e-5)
    surfaces = [trimesh.Trimesh(a["vertices"], a["faces"], process=False) for a in (shipped, built)]
    for mesh, other in ((surfaces[0], built), (surfaces[1], shipped)):
        _, gap, _ = trimesh.proximity.closest_point(mesh, other["vertices"])
        # measured 0.63 mm max, 0.055 mm mean on an AMD EPYC; a template change moves more
        assert gap.max() < 1.5e-3 and gap.mean() < 1.5e-4, f"{fix} (surfaces {gap.max() * 1e3:.2f} mm apart)"
    nearest = cKDTree(shipped["vertices"]).query(built["vertices"])[1]
    assert np.abs(built["weights"] - shipped["weights"][nearest]).mean() < 0.01, fix
    assert RIG_ASSET_PATH.stat().st_size < 1_000_000
