"""Fitting the hand to 21 keypoints: a known pose is recovered from its own exact
keypoints, left hands come out as left hands, joint limits hold."""

import numpy as np
import pytest
import torch

from ddfho.errors import DdfhoError
from ddfho.hand.mirror import left_to_right_pose, mirror_intrinsics, mirror_points
from ddfho.hand.presets import preset_pose
from ddfho.handpose.fit import fit_hand, limit_excess

K = np.array([[480.0, 0.0, 127.5], [0.0, 480.0, 127.5], [0.0, 0.0, 1.0]])


def _project(p):
    return p[:, :2] / p[:, 2:] * 480.0 + 127.5


@pytest.fixture(scope="module")
def known(hand64):
    """A grasp-like pose seen from an oblique angle, 0.6 m in front of the camera."""
    pose = preset_pose("wrap") + 0.05 * np.random.default_rng(3).standard_normal(45)
    go = np.array([2.1, 0.4, -0.9])
    tr = np.array([0.03, -0.02, 0.6])
    kp = hand64(global_orient=torch.tensor(go), pose=torch.tensor(pose), transl=torch.tensor(tr),
                vertices=False).keypoints[0].numpy()
    assert limit_excess(torch.tensor(pose)[None]).item() == 0.0  # inside the joint limits
    return go, pose, tr, kp


def test_recovers_known_pose_from_exact_keypoints(hand64, known):
    _, _, _, kp = known
    # the 3-D points may come with any origin (MediaPipe's are around the hand's centre)
    fit = fit_hand(_project(kp), K, world=kp - kp.mean(0), side="right", hand=hand64, weight_3d=0.3)
    err = np.linalg.norm(fit.keypoints_3d - kp, axis=1)
    assert err.mean() < 0.002, f"mean keypoint error {1e3 * err.mean():.2f} mm"
    assert fit.reprojection_px < 0.5
    again = hand64(global_orient=torch.tensor(fit.global_orient), pose=torch.tensor(fit.pose),
                   transl=torch.tensor(fit.transl), vertices=False).keypoints[0].numpy()
    np.testing.assert_allclose(again, fit.keypoints_3d, atol=1e-9)  # the pose is what the keypoints say


def test_mirrored_input_gives_the_left_hand(hand64, known):
    """The mirror image of the right hand's keypoints fits as a left hand whose pose is
    the mirrored right pose, with keypoints on the mirrored points."""
    go, pose, tr, kp = known
    left = mirror_points(kp)
    Kl = mirror_intrinsics(K, 256)
    uv = np.stack([255.0 - _project(kp)[:, 0], _project(kp)[:, 1]], 1)
    fit = fit_hand(uv, Kl, world=left, side="left", hand=hand64, weight_3d=0.3)
    assert fit.side == "left"
    assert np.linalg.norm(fit.keypoints_3d - left, axis=1).mean() < 0.002
    g, p, t = left_to_right_pose(fit.global_orient, fit.pose, fit.transl)  # back to the right hand
    right = hand64(global_orient=torch.tensor(g), pose=torch.tensor(p), transl=torch.tensor(t),
                   vertices=False).keypoints[0].numpy()
    assert np.linalg.norm(right - kp, axis=1).mean() < 0.002


def test_two_d_only_stays_in_joint_limits(hand64, known):
    _, _, _, kp = known
    fit = fit_hand(_project(kp), K, world=None, hand=hand64)
    assert fit.reprojection_px < 2.0
    assert limit_excess(torch.tensor(fit.pose)[None]).item() < 1e-3
    rel = lambda a: a - a[0]  # noqa: E731
    assert np.linalg.norm(rel(fit.keypoints_3d) - rel(kp), axis=1).mean() < 0.015


def test_bad_keypoints_are_refused(hand64):
    with pytest.raises(DdfhoError, match="21 finite"):
        fit_hand(np.zeros((20, 2)), K, hand=hand64)
    with pytest.raises(DdfhoError, match="one pixel"):
        fit_hand(np.zeros((21, 2)), K, hand=hand64)
    with pytest.raises(DdfhoError, match="side"):
        fit_hand(np.zeros((21, 2)), K, side="both", hand=hand64)
