"""Left hands: a genuine left model (the mirror of the right one, as MANO's is),
posed in its own frame, equals the mirrored right hand with the converted pose."""

import numpy as np
import torch

from ddfho.geometry.rotations import axis_angle_to_matrix
from ddfho.hand.mirror import (left_to_right_pose, mirror_axis_angle, mirror_faces, mirror_image,
                               mirror_intrinsics, mirror_points)
from ddfho.hand.model import HandModel


def _left_model(right: HandModel) -> HandModel:
    return HandModel(
        name="left", v_template=mirror_points(right.v_template), faces=mirror_faces(right.faces),
        weights=right.weights, j_template=mirror_points(right.j_template),
        tip_rest=mirror_points(right.tip_rest), dtype=torch.float64)


def test_left_hand_is_the_mirrored_right_hand(hand64):
    left = _left_model(hand64)
    g = torch.Generator().manual_seed(0)
    go, pose, tr = torch.randn(4, 3, generator=g), 0.5 * torch.randn(4, 45, generator=g), torch.randn(4, 3, generator=g)
    go, pose, tr = go.double(), pose.double(), tr.double()
    posed_left = left(go, pose, tr)
    posed_right = hand64(*left_to_right_pose(go, pose, tr))
    torch.testing.assert_close(mirror_points(posed_right.vertices), posed_left.vertices)
    torch.testing.assert_close(mirror_points(posed_right.keypoints), posed_left.keypoints)


def test_mirroring_is_an_involution_and_conjugates_rotations():
    aa = torch.randn(10, 3, dtype=torch.float64)
    M = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64))
    torch.testing.assert_close(axis_angle_to_matrix(mirror_axis_angle(aa)), M @ axis_angle_to_matrix(aa) @ M)
    go, pose, tr = torch.randn(3), torch.randn(45), torch.randn(3)
    for a, b in zip(left_to_right_pose(*left_to_right_pose(go, pose, tr)), (go, pose, tr)):
        torch.testing.assert_close(a, b)


def test_mirrored_image_and_intrinsics_agree():
    W, H = 64, 48
    K = np.array([[80.0, 0.0, 30.2], [0.0, 80.0, 25.0], [0, 0, 1]])
    X = np.array([0.05, -0.02, 0.5])
    u = (K @ X)[:2] / X[2]
    Km = mirror_intrinsics(K, W)
    um = (Km @ mirror_points(X))[:2] / X[2]
    np.testing.assert_allclose(um, [W - 1 - u[0], u[1]])
    img = np.zeros((H, W, 3))
    img[10, 3] = 1.0
    assert mirror_image(img)[10, W - 1 - 3].sum() == 3.0
    assert np.array_equal(mirror_image(torch.as_tensor(img).permute(2, 0, 1)).permute(1, 2, 0).numpy(), mirror_image(img))
