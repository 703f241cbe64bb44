"""The open hand mesh: closed, hand-sized, realistic thickness, no gross self-intersection."""

import numpy as np
import pytest
import torch
import trimesh

from ddfho.hand import preset_pose, skeleton
from ddfho.hand.quality import self_intersection_fraction
from ddfho.hand.template_skeleton import rest_extended_joints


def _mesh(verts, faces):
    return trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=False)


def _thickness_along_y(mesh, x, z):
    """Length of the mesh's cross-section along a vertical (y) line through (x, z)."""
    origin = np.array([[x, -0.2, z]])
    locs, _, _ = mesh.ray.intersects_location(origin, np.array([[0.0, 1.0, 0.0]]), multiple_hits=True)
    ys = np.sort(locs[:, 1])
    assert len(ys) >= 2 and len(ys) % 2 == 0
    return ys[-1] - ys[0]


def test_rest_mesh_is_a_closed_genus0_surface(hand64):
    m = _mesh(hand64.v_template, hand64.faces)
    assert m.is_watertight and m.is_winding_consistent
    assert m.euler_number == 2  # one closed surface, fingers not fused into loops
    assert m.volume > 0  # outward normals
    assert 2.0e-4 < m.volume < 5.0e-4  # an adult hand plus wrist stub is about 300-450 cm^3


def test_rest_mesh_has_hand_proportions_and_thickness(hand64):
    m = _mesh(hand64.v_template, hand64.faces)
    ext = rest_extended_joints()
    assert 0.18 < m.extents[0] < 0.24  # fingertip to forearm stub
    mid = 0.5 * (ext[4] + ext[5])  # middle of the middle finger's proximal phalanx
    finger = _thickness_along_y(m, mid[0], mid[2])
    assert 0.014 < finger < 0.022
    palm = _thickness_along_y(m, -0.05, 0.0)
    assert 0.020 < palm < 0.034
    assert palm > finger
    # the tips of the mesh reach the fingertip keypoints (within 3 mm)
    for f in skeleton.FINGERS:
        tip = ext[skeleton.TIP_IDS[f]]
        assert np.min(np.linalg.norm(m.vertices - tip, axis=1)) < 0.003


def test_skinning_weights_are_a_partition_of_unity(hand64):
    w = hand64.weights
    assert (w >= 0).all()
    torch.testing.assert_close(w.sum(1), torch.ones(len(w), dtype=w.dtype))
    # fingertip vertices follow their distal joint
    for f in skeleton.FINGERS:
        tip = torch.as_tensor(rest_extended_joints()[skeleton.TIP_IDS[f]])
        near = (hand64.v_template - tip).norm(dim=1) < 0.006
        assert w[near, skeleton.FINGER_JOINTS[f][2]].min() > 0.9


@pytest.mark.parametrize("name", ["flat", "relaxed", "fist", "wrap", "pinch", "tripod", "palm_support"])
def test_presets_keep_the_mesh_closed_and_free_of_gross_self_intersection(hand64, name):
    out = hand64(pose=torch.as_tensor(preset_pose(name)))
    m = _mesh(out.vertices[0], hand64.faces)
    assert m.is_watertight and m.volume > 0
    # volume is roughly preserved by skinning (no collapsed joints)
    assert abs(m.volume / _mesh(hand64.v_template, hand64.faces).volume - 1) < 0.08
    assert self_intersection_fraction(m.vertices, m.faces) < 0.02


def test_self_intersection_check_catches_a_finger_through_the_palm(hand64):
    # index bent 170 degrees at the knuckle drives it through the palm
    pose = np.zeros(45)
    pose[0:3] = [0.0, 0.0, np.radians(170)]
    out = hand64(pose=torch.as_tensor(pose))
    assert self_intersection_fraction(out.vertices[0], hand64.faces) > 0.03


def test_grasp_presets_bring_the_fingertips_together(hand64):
    def tip_gap(name, a, b):
        kp = hand64(pose=torch.as_tensor(preset_pose(name)), vertices=False).keypoints[0]
        return float((kp[a] - kp[b]).norm())

    assert tip_gap("pinch", 4, 8) < 0.02  # thumb tip meets index tip
    assert tip_gap("tripod", 4, 8) < 0.025 and tip_gap("tripod", 4, 12) < 0.025
    assert tip_gap("flat", 4, 8) > 0.08
    fist = hand64(pose=torch.as_tensor(preset_pose("fist"))).vertices[0]
    flat = hand64().vertices[0]
    assert np.ptp(fist[:, 0].numpy()) < 0.7 * np.ptp(flat[:, 0].numpy())
