"""SyntheticDataset on a tiny rendered dataset: the batch contract and its consistency."""

import numpy as np
import pytest
import torch
import trimesh
from scipy.ndimage import binary_dilation

from conftest import small_config
from ddfho.data import batch as B
from ddfho.data.crop import crop_image, to_crop_pixels
from ddfho.data.factory import build_dataset
from ddfho.data.items import collate
from ddfho.data.synthetic import SyntheticDataset
from ddfho.errors import DdfhoError

pytestmark = pytest.mark.bpy

S, R, M, P = 64, 1000, 64, 512
CONTRACT = {
    B.IMAGE: ((3, S, S), torch.float32), B.K: ((3, 3), torch.float32), B.NORM_TO_CAM: ((4, 4), torch.float32),
    B.HAND_TO_NORM: ((4, 4), torch.float32),
    B.JOINTS_N: ((21, 3), torch.float32), B.JOINT_FRAMES_N: ((16, 4, 4), torch.float32),
    B.RAYS_O: ((R, 3), torch.float32), B.RAYS_D: ((R, 3), torch.float32), B.RAYS_HIT: ((R,), torch.float32),
    B.RAYS_DIST: ((R,), torch.float32), B.SYM_A_O: ((M, 3), torch.float32), B.SYM_A_D: ((M, 3), torch.float32),
    B.SYM_B_O: ((M, 3), torch.float32), B.SYM_B_D: ((M, 3), torch.float32), B.SYM_HIT: ((M,), torch.float32),
    B.SYM_MASK: ((M,), torch.float32), B.CATEGORY: ((), torch.int64), B.INDEX: ((), torch.int64),
}


def check_contract(item, sdf=False):
    want = dict(CONTRACT)
    if sdf:
        want[B.POINTS] = ((P, 3), torch.float32)
        want[B.SDF] = ((P,), torch.float32)
    assert set(item) == set(want)
    for k, (shape, dtype) in want.items():
        assert tuple(item[k].shape) == shape, k
        assert item[k].dtype == dtype, k
        assert torch.isfinite(item[k].float()).all(), k


@pytest.fixture(scope="module")
def ds(synth_root, hand32):
    return SyntheticDataset(synth_root, "train", small_config(), train=False, hand=hand32)


def test_contract_and_collate(ds, hand32, synth_root):
    items = [ds[i] for i in range(len(ds))]
    for it in items:
        check_contract(it)
        assert 0 <= it[B.CATEGORY] < 8
        assert it[B.IMAGE].min() >= 0 and it[B.IMAGE].max() <= 1
    batch = collate(items)
    assert batch[B.RAYS_O].shape == (len(items), R, 3)
    tds = build_dataset(synth_root, "train", small_config(), train=True, hand=hand32, sdf=True)
    assert isinstance(tds, SyntheticDataset)
    check_contract(tds[0], sdf=True)


def test_frames_match_meta(ds):
    for i in range(len(ds)):
        item, ex = ds.get(i)
        meta = ex["record"].info["meta"]
        np.testing.assert_allclose(ex["hand_to_normalised"], meta["normalised_frame"]["hand_to_normalised"], atol=1e-6)
        o2h = np.array(meta["object"]["object_to_hand"])
        np.testing.assert_allclose(ex["hand_to_camera"] @ o2h, meta["object"]["object_to_camera"], atol=1e-6)
        # joint frames: rotation unchanged, translation = joints_n of the 16 MANO joints
        np.testing.assert_allclose(item[B.JOINT_FRAMES_N][:, :3, 3], item[B.JOINTS_N][:16], atol=1e-5)
        # joints_n through norm_to_cam and K land on the meta keypoints (mapped into the crop)
        jc = item[B.JOINTS_N].double() @ item[B.NORM_TO_CAM][:3, :3].double().T + item[B.NORM_TO_CAM][:3, 3].double()
        np.testing.assert_allclose(jc[:, 2].numpy().min() > 0, True)
        from ddfho.hand.skeleton import KEYPOINT_TO_EXTENDED

        jc_kp = jc[list(KEYPOINT_TO_EXTENDED)]
        uv = (jc_kp @ item[B.K].double().T)
        uv = (uv[:, :2] / uv[:, 2:]).numpy()
        want = to_crop_pixels(np.array(meta["hand"]["keypoints_2d"]), ex["box"], S)
        np.testing.assert_allclose(uv, want, atol=0.02)


def test_hits_lie_on_the_object_and_project_onto_its_mask(ds, synth_root):
    for i in range(len(ds)):
        item, ex = ds.get(i)
        meta = ex["record"].info["meta"]
        hit = item[B.RAYS_HIT] > 0.5
        assert hit.sum() > 50
        pn = (item[B.RAYS_O] + item[B.RAYS_DIST][:, None] * item[B.RAYS_D])[hit].double()
        T = item[B.NORM_TO_CAM].double()
        pc = (pn @ T[:3, :3].T + T[:3, 3]).numpy()
        mesh = trimesh.load(synth_root / meta["object"]["mesh"], force="mesh", process=False)
        o2c = np.array(meta["object"]["object_to_camera"])
        mc = trimesh.Trimesh(mesh.vertices @ o2c[:3, :3].T + o2c[:3, 3], mesh.faces, process=False)
        _, dist, _ = trimesh.proximity.closest_point(mc, pc)
        assert np.max(dist) < 1e-3
        # only the visible surface is on the object's pixels: take hits facing the camera
        uv = pc @ item[B.K].double().numpy().T
        uv = uv[:, :2] / uv[:, 2:]
        # 64-px renders: silhouette points (tangent rays aim there) may round onto a
        # boundary pixel the renderer gave the background, so allow one pixel
        mask = binary_dilation(ex["mask"].numpy())
        depth_ok = _visible(mc, pc)
        px = np.round(uv[depth_ok]).astype(int)
        inside = (px >= 0).all(1) & (px < S).all(1)
        on = mask[px[inside, 1], px[inside, 0]]
        segm = crop_image(ex["record"].info["segm"], ex["box"], S, mode="nearest")[0].numpy()
        hand = segm[px[inside, 1], px[inside, 0]] == 1  # the hand occludes part of the object
        assert inside.sum() > 20 and on[~hand].mean() > 0.9 and (on | hand).mean() > 0.9


def _visible(mesh_cam, pts):
    """Points not occluded by the object itself (first hit from the camera)."""
    d = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    loc, idx, _ = mesh_cam.ray.intersects_location(np.zeros_like(d), d, multiple_hits=False)
    first = np.full(len(pts), np.inf)
    first[idx] = np.linalg.norm(loc, axis=1)
    return np.linalg.norm(pts, axis=1) < first + 1e-4


def test_training_mode_is_deterministic_per_seed(synth_root, hand32):
    a = SyntheticDataset(synth_root, "train", small_config(), train=True, hand=hand32, seed=3)
    b = SyntheticDataset(synth_root, "train", small_config(), train=True, hand=hand32, seed=3)
    c = SyntheticDataset(synth_root, "train", small_config(), train=True, hand=hand32, seed=4)
    ia, ib, ic = a[0], b[0], c[0]
    for k in ia:
        assert torch.equal(ia[k], ib[k]), k
    assert not torch.equal(ia[B.RAYS_O], ic[B.RAYS_O])
    assert not torch.equal(ia[B.IMAGE], ic[B.IMAGE])
    a.set_epoch(1)
    assert not torch.equal(a[0][B.RAYS_O], ia[B.RAYS_O])
    # eval mode: a fixed subset
    e1 = SyntheticDataset(synth_root, "train", small_config(), train=False, hand=hand32, seed=3)[0]
    e2 = SyntheticDataset(synth_root, "train", small_config(), train=False, hand=hand32, seed=9)[0]
    for k in e1:
        assert torch.equal(e1[k], e2[k]), k


def _to_camera(item, key_o, key_d=None):
    """Points (and unit directions) of an item, from its normalised frame to the camera's."""
    T = item[B.NORM_TO_CAM].double()
    p = item[key_o].double() @ T[:3, :3].T + T[:3, 3]
    if key_d is None:
        return p
    d = item[key_d].double() @ T[:3, :3].T
    return p, d / d.norm(dim=-1, keepdim=True)


def test_training_pose_noise_perturbs_the_input_hand_not_the_truth(synth_root, hand32):
    """data.pose_noise: the model sees a perturbed hand, drawn afresh every epoch, but its
    ground truth (rays, hits, distances, mirrored pairs, SDF points) stays the true object
    in the camera; evaluation items ignore it."""
    clean = SyntheticDataset(synth_root, "train", small_config(), train=True, hand=hand32, seed=3, sdf=True)
    noisy = SyntheticDataset(synth_root, "train", small_config(pose_noise=0.1), train=True, hand=hand32, seed=3,
                             sdf=True)
    for i in range(len(clean)):
        a, b = clean[i], noisy[i]
        assert (a[B.JOINTS_N] - b[B.JOINTS_N]).abs().max() > 0.01
        assert (a[B.NORM_TO_CAM] - b[B.NORM_TO_CAM]).abs().max() > 1e-3
        for o, d in ((B.RAYS_O, B.RAYS_D), (B.SYM_A_O, B.SYM_A_D), (B.SYM_B_O, B.SYM_B_D)):
            (pa, da), (pb, db) = _to_camera(a, o, d), _to_camera(b, o, d)
            torch.testing.assert_close(pb, pa, atol=2e-5, rtol=0)
            torch.testing.assert_close(db, da, atol=2e-5, rtol=0)
        assert torch.equal(a[B.RAYS_HIT], b[B.RAYS_HIT]) and torch.equal(a[B.SYM_HIT], b[B.SYM_HIT])
        torch.testing.assert_close(b[B.RAYS_DIST], a[B.RAYS_DIST], atol=1e-5, rtol=0)  # the frames' scale is equal
        torch.testing.assert_close(_to_camera(b, B.POINTS), _to_camera(a, B.POINTS), atol=2e-5, rtol=0)
        torch.testing.assert_close(b[B.SDF], a[B.SDF], atol=1e-5, rtol=0)
    first = noisy[0][B.JOINTS_N]
    noisy.set_epoch(1)
    assert (noisy[0][B.JOINTS_N] - first).abs().max() > 0.01
    e_noisy = SyntheticDataset(synth_root, "train", small_config(pose_noise=0.1), train=False, hand=hand32)[0]
    e_clean = SyntheticDataset(synth_root, "train", small_config(), train=False, hand=hand32)[0]
    for k in e_clean:
        assert torch.equal(e_noisy[k], e_clean[k]), k


def test_sdf_points_sign_and_cache(synth_root, hand32):
    ds = SyntheticDataset(synth_root, "train", small_config(), train=False, hand=hand32, sdf=True)
    item, ex = ds.get(0)
    assert (synth_root / "cache" / "sdf" / "0000000.npz").is_file()
    pts = item[B.POINTS].double().numpy()
    sdf = item[B.SDF].numpy()
    assert np.abs(pts).max() < 1.5 and (sdf < 0).any() and (sdf > 0).any()
    mesh = ex["record"].load_mesh()
    T = ex["object_to_normalised"]
    mn = trimesh.Trimesh(mesh.vertices @ T[:3, :3].T + T[:3, 3], mesh.faces, process=False)
    inside = mn.contains(pts)
    clear = np.abs(sdf) > 0.005
    assert np.all((sdf[clear] < 0) == inside[clear])
    again = SyntheticDataset(synth_root, "train", small_config(), train=False, hand=hand32, sdf=True)[0]
    assert torch.equal(again[B.SDF], item[B.SDF])


def test_wrong_layout(tmp_path, cfg):
    (tmp_path / "samples").mkdir()
    with pytest.raises(DdfhoError, match="missing dataset.json.*supported layouts"):
        SyntheticDataset(tmp_path, "train", cfg, train=False)
    with pytest.raises(DdfhoError, match="no known dataset layout.*obman"):
        build_dataset(tmp_path, "train", cfg, train=False)
    with pytest.raises(DdfhoError, match="unknown dataset kind"):
        build_dataset(tmp_path, "train", cfg, train=False, kind="coco")
