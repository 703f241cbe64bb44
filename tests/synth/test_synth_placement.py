"""Placing a grasped object in front of the camera keeps the grasp rigid."""

import numpy as np
import torch
import trimesh

from ddfho.synth.placement import place_pair, visible_ratio_estimate


def test_placement_moves_hand_and_object_together(hand64):
    rng = np.random.default_rng(3)
    obj = trimesh.creation.cylinder(radius=0.03, height=0.18)
    go, pose, tr = np.array([0.3, -0.2, 1.0]), 0.3 * rng.standard_normal(45), np.array([0.02, 0.05, -0.01])
    K = np.array([[480.0, 0, 127.5], [0, 480.0, 127.5], [0, 0, 1]])
    wrist = hand64.j_template[0].numpy()
    p = place_pair(obj.vertices, go, tr, wrist, K, 256, 256, rng)
    in_object = hand64(torch.as_tensor(go), torch.as_tensor(pose), torch.as_tensor(tr)).vertices[0].numpy()
    in_camera = hand64(torch.as_tensor(p.global_orient), torch.as_tensor(pose), torch.as_tensor(p.transl)).vertices[0].numpy()
    T = p.object_to_camera
    np.testing.assert_allclose(in_object @ T[:3, :3].T + T[:3, 3], in_camera, atol=1e-9)
    # the object centre lands in the middle part of the image, in front of the camera
    c = T[:3, 3]
    assert c[2] > 0.3
    u, v = (K @ c)[:2] / c[2]
    assert 0.3 * 256 < u < 0.7 * 256 and 0.3 * 256 < v < 0.7 * 256


def test_visible_ratio_estimate():
    K = np.array([[480.0, 0, 63.5], [0, 480.0, 63.5], [0, 0, 1]])
    obj = trimesh.creation.box((0.05, 0.05, 0.05))
    obj.apply_translation([0, 0, 0.6])
    far = trimesh.creation.box((0.05, 0.05, 0.05))
    far.apply_translation([0.5, 0, 0.6])
    cover = trimesh.creation.box((0.03, 0.06, 0.01))
    cover.apply_translation([0.0125, 0, 0.5])
    assert visible_ratio_estimate(far, obj, K, 128, 128, step=1) == 1.0
    r = visible_ratio_estimate(cover, obj, K, 128, 128, step=1)
    assert 0.3 < r < 0.75
