"""Rendered masks and depth agree with an independent Embree ray cast through the same K."""

import numpy as np
import pytest
import trimesh

from render_reference import iou, mesh_of, raycast

pytestmark = pytest.mark.bpy

W = H = 128


def _render(hand, obj, K, **kw):
    from ddfho.render import render_sample, sample_appearance

    app = sample_appearance(np.random.default_rng(kw.pop("seed", 0)))
    return render_sample(hand, obj, K, W, H, appearance=app, samples=kw.pop("samples", 2), device="cpu", **kw)


def _random_extrinsics(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    return q, rng.normal(size=3)


def _to_world(mesh, R, t):
    v, f = mesh
    return (v - t) @ R, f  # x_world = R^T (x_cam - t)


@pytest.mark.parametrize("extrinsics", ["camera_frame", "world_frame"])
def test_segmentation_and_depth_match_ray_cast(posed_hand, K128, extrinsics):
    box = trimesh.creation.box((0.06, 0.09, 0.05))
    box.apply_transform(trimesh.transformations.rotation_matrix(0.5, [0.3, 1.0, 0.2]))
    obj = mesh_of(box, (0.05, 0.01, 0.46))
    ref_segm, ref_depth = raycast([posed_hand, obj], K128, W, H)
    if extrinsics == "camera_frame":
        res = _render(posed_hand, obj, K128)
    else:  # the same view, given as world-frame meshes and a general camera (R, t)
        R, t = _random_extrinsics(3)
        res = _render(_to_world(posed_hand, R, t), _to_world(obj, R, t), K128, R=R, t=t)
    assert res.segm.shape == (H, W) and res.segm.dtype == np.uint8
    assert res.depth.shape == (H, W) and res.depth.dtype == np.float32
    assert res.rgb.shape == (H, W, 3) and res.rgb.dtype == np.uint8
    assert set(np.unique(res.segm)) <= {0, 1, 2}
    for label in (1, 2):
        assert (ref_segm == label).sum() > 300  # both are well in view
        assert iou(res.segm == label, ref_segm == label) >= 0.9
    # pixel-centre rays: nearly every pixel agrees, disagreements only on silhouettes
    assert (res.segm != ref_segm).mean() < 0.01
    for label in (1, 2):
        both = (res.segm == label) & (ref_segm == label)
        err = np.abs(res.depth[both] - ref_depth[both])
        assert np.median(err) < 1e-3
        assert np.percentile(err, 99) < 5e-3
    assert (res.depth[res.segm == 0] == 0).all() and (res.depth[res.segm > 0] > 0.3).all()


def test_depth_is_z_not_ray_length(K128):
    """A fronto-parallel plane at z = 0.5 filling the frame: depth is 0.5 everywhere,
    although the rays to the corners are longer."""
    plane = trimesh.creation.box((0.6, 0.6, 0.001))
    hand = mesh_of(trimesh.creation.icosphere(2, 0.01), (0.2, 0.2, 0.45))  # out of view
    res = _render(hand, mesh_of(plane, (0.0, 0.0, 0.5005)), K128)
    assert (res.segm == 2).all()
    assert np.abs(res.depth - 0.5).max() < 1e-4


def test_visible_ratio_hand_beside_object(posed_hand, K128):
    sphere = mesh_of(trimesh.creation.icosphere(3, 0.025), (0.0, 0.0, 0.5))
    v, f = posed_hand
    far_hand = (v + np.array([-0.12, 0.0, 0.0]), f)  # beside the object, not covering it
    res = _render(far_hand, sphere, K128)
    assert res.object_full_mask.sum() > 300
    assert res.visible_object_ratio > 0.99
    assert np.array_equal(res.object_full_mask, res.segm == 2)


def test_visible_ratio_hand_occluding(K128):
    obj = mesh_of(trimesh.creation.box((0.08, 0.08, 0.08)), (0.0, 0.0, 0.5))
    occluder = mesh_of(trimesh.creation.cylinder(0.02, 0.2), (0.015, 0.0, 0.4))  # a "finger" in front
    res = _render(occluder, obj, K128)
    ref_full, _ = raycast([None, obj], K128, W, H)
    ref_segm, _ = raycast([occluder, obj], K128, W, H)
    ref_ratio = (ref_segm == 2).sum() / (ref_full == 2).sum()
    assert iou(res.object_full_mask, ref_full == 2) > 0.97
    assert res.visible_object_ratio < 0.8
    assert abs(res.visible_object_ratio - ref_ratio) < 0.02
    # the full mask covers the visible object and the pixels the hand hides
    assert not ((res.segm == 2) & ~res.object_full_mask).any()


def test_object_out_of_view_has_zero_ratio(posed_hand, K128):
    obj = mesh_of(trimesh.creation.box((0.02, 0.02, 0.02)), (0.0, 0.0, -0.5))  # behind the camera
    res = _render(posed_hand, obj, K128)
    assert res.object_full_mask.sum() == 0 and res.visible_object_ratio == 0.0
    assert (res.segm == 1).sum() > 300
