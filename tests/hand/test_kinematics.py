"""Forward kinematics of the MANO tree: rest pose, locality, batching, gradients."""

import numpy as np
import pytest
import torch

from ddfho.hand import skeleton
from ddfho.hand.kinematics import forward_kinematics
from ddfho.hand.template_skeleton import rest_extended_joints


def _random_pose(batch, scale=0.6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(batch, 3, generator=g, dtype=torch.float64),
            scale * torch.randn(batch, 45, generator=g, dtype=torch.float64),
            0.1 * torch.randn(batch, 3, generator=g, dtype=torch.float64))


def test_zero_pose_gives_rest_skeleton(hand64):
    out = hand64()
    rest = torch.as_tensor(rest_extended_joints())
    torch.testing.assert_close(out.extended_joints[0], rest)
    torch.testing.assert_close(out.vertices[0], hand64.v_template)
    # every joint frame is the identity rotation at rest
    torch.testing.assert_close(out.transforms[0, :, :3, :3], torch.eye(3, dtype=torch.float64).expand(16, 3, 3))


def test_translation_and_global_rotation_act_rigidly_about_the_wrist(hand64):
    go = torch.tensor([0.3, -1.1, 0.4], dtype=torch.float64)
    tr = torch.tensor([0.05, -0.02, 0.6], dtype=torch.float64)
    rest = hand64()
    posed = hand64(global_orient=go, transl=tr)
    from ddfho.geometry.rotations import axis_angle_to_matrix

    R = axis_angle_to_matrix(go)
    j0 = hand64.j_template[0]
    expect = (rest.vertices[0] - j0) @ R.T + j0 + tr
    torch.testing.assert_close(posed.vertices[0], expect)


@pytest.mark.parametrize("joint", [1, 5, 9, 13, 14])
def test_rotating_one_joint_moves_only_its_descendants(hand64, joint):
    pose = torch.zeros(45, dtype=torch.float64)
    pose[(joint - 1) * 3:(joint - 1) * 3 + 3] = torch.tensor([0.4, -0.3, 0.9])
    rest = hand64(vertices=False).extended_joints[0]
    moved = hand64(pose=pose, vertices=False).extended_joints[0]
    changed = {int(i) for i in torch.nonzero((moved - rest).norm(dim=1) > 1e-9)}
    expected = skeleton.descendants(joint, skeleton.EXTENDED_PARENTS)
    assert changed == expected
    # bone lengths are preserved
    for a, b in skeleton.BONES:
        assert torch.isclose((moved[a] - moved[b]).norm(), (rest[a] - rest[b]).norm())


def test_batched_equals_looped(hand64):
    go, pose, tr = _random_pose(5)
    batched = hand64(global_orient=go, pose=pose, transl=tr)
    for i in range(5):
        single = hand64(global_orient=go[i], pose=pose[i], transl=tr[i])
        torch.testing.assert_close(batched.vertices[i], single.vertices[0])
        torch.testing.assert_close(batched.keypoints[i], single.keypoints[0])
        torch.testing.assert_close(batched.transforms[i], single.transforms[0])


def test_gradcheck_forward_kinematics():
    rest = torch.as_tensor(rest_extended_joints()[:16])
    go, pose, tr = _random_pose(2, seed=3)
    pose[0, :6] = 0.0  # include the zero-angle branch of Rodrigues
    inputs = tuple(x.clone().requires_grad_(True) for x in (go, pose, tr))
    assert torch.autograd.gradcheck(lambda g, p, t: forward_kinematics(g, p, t, rest), inputs)


def test_gradients_reach_pose_through_skinned_vertices(hand64):
    pose = torch.zeros(1, 45, dtype=torch.float64, requires_grad=True)
    out = hand64(pose=pose)
    out.vertices.sum().backward()
    grad = pose.grad.reshape(15, 3)
    assert torch.isfinite(grad).all() and (grad.abs().sum(1) > 0).all()


def test_keypoint_order_is_openpose(hand64):
    kp = hand64().keypoints[0].numpy()
    ext = rest_extended_joints()
    names = skeleton.KEYPOINT_NAMES
    assert names[0] == "wrist" and np.allclose(kp[0], ext[0])
    # each finger's 4 keypoints run from the palm outwards, tip last
    for f, start in zip(("thumb", "index", "middle", "ring", "pinky"), (1, 5, 9, 13, 17)):
        assert names[start + 3] == f"{f}_tip"
        d = np.linalg.norm(kp[start:start + 4] - kp[0], axis=1)
        assert np.all(np.diff(d) > 0)
        assert np.allclose(kp[start + 3], ext[skeleton.TIP_IDS[f]])


def test_hand_proportions():
    ext = rest_extended_joints()
    length = np.linalg.norm(ext[skeleton.TIP_IDS["middle"]] - ext[0])
    assert 0.17 <= length <= 0.19
    knuckle_width = np.linalg.norm(ext[1] - ext[7])
    assert 0.05 <= knuckle_width <= 0.075
