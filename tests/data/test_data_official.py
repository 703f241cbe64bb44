"""ObMan, HO3D and MOW readers on tiny fixtures written in their official layouts."""

import json
import pickle

import numpy as np
import pytest
import torch
from PIL import Image

from conftest import small_config
from data_scene import make_scene
from ddfho.data import batch as B
from ddfho.data.factory import build_dataset, detect_layout
from ddfho.data.official import GL_TO_CV, pose_to_frame, rigid
from ddfho.geometry.rotations_numpy import matrix_to_axis_angle as matrix_axis_angle
from ddfho.hand.mirror import left_to_right_pose, mirror_image, mirror_intrinsics

GT = dict(gt_rays=4000, gt_pairs=256)
F4 = rigid(GL_TO_CV, np.zeros(3))


def _png(path, arr):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path)


def _pkl(path, d):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        pickle.dump(d, fh)


def _check(ds, n=2):
    assert len(ds) == n
    for i in range(n):
        item, ex = ds.get(i)
        assert item[B.IMAGE].shape == (3, 64, 64) and item[B.RAYS_O].shape == (1000, 3)
        assert item[B.SYM_A_O].shape == (64, 3) and item[B.K].dtype == torch.float32
        # GT hits in the normalised frame -> camera -> crop pixels land on the object's mask
        hit = item[B.RAYS_HIT] > 0.5
        assert hit.sum() > 50
        pn = (item[B.RAYS_O] + item[B.RAYS_DIST][:, None] * item[B.RAYS_D])[hit].double()
        T = item[B.NORM_TO_CAM].double()
        pc = pn @ T[:3, :3].T + T[:3, 3]
        uv = pc @ item[B.K].double().T
        px = np.round((uv[:, :2] / uv[:, 2:]).numpy()).astype(int)
        mask = ex["mask"].numpy()
        ok = (px >= 0).all(1) & (px < 64).all(1)
        from scipy.ndimage import binary_dilation

        on = binary_dilation(mask)[px[ok, 1], px[ok, 0]]
        assert ok.mean() > 0.9 and on.mean() > 0.97  # every hit is on the object, seen or not (a box)


@pytest.fixture(scope="module")
def scenes(hand32):
    return [make_scene(hand32, seed=s) for s in (0, 1)]


def test_obman(tmp_path, scenes, hand32):
    root = tmp_path / "obman"
    from ddfho.io_utils import write_mesh

    for j, sc in enumerate(scenes):
        name = f"{j:08d}"
        d = root / "train"
        K = np.array([[480.0, 0, 128], [0, 480.0, 128], [0, 0, 1]])
        from data_scene import render_mask

        mask = render_mask(sc["mesh"], _rescale(sc["object_to_camera"]), K, 256, 256)
        img = np.zeros((256, 256, 3), np.uint8)
        img[mask] = 200
        _png(d / "rgb" / f"{name}.jpg", img)
        segm = np.zeros((256, 256, 3), np.uint8)
        segm[mask] = 100
        _png(d / "segm" / f"{name}.png", segm)
        mesh_path = tmp_path / "shapenet" / f"box{j}.obj"
        write_mesh(mesh_path, sc["mesh"].vertices, sc["mesh"].faces)
        o2c = _rescale(sc["object_to_camera"])
        kp = sc["keypoints"] + (o2c[:3, 3] - sc["object_to_camera"][:3, 3])
        _pkl(d / "meta" / f"{name}.pkl", {
            "coords_3d": kp @ GL_TO_CV.T, "coords_2d": np.zeros((21, 2)), "verts_3d": np.zeros((778, 3)),
            "hand_pose": sc["pose"], "pca_pose": np.zeros(45), "side": "right",
            "affine_transform": F4 @ o2c, "obj_path": str(mesh_path), "obj_scale": 1.0,
            "class_id": "02876657", "sample_id": str(j)})
    assert detect_layout(root) == "obman" and detect_layout(tmp_path) == "obman"
    ds = build_dataset(root, "train", small_config(), train=False, hand=hand32, **GT)
    _check(ds)
    assert ds[0][B.CATEGORY] == 0  # bottle
    assert (root / "cache" / "train" / "rays").is_dir()


def _rescale(o2c):
    """ObMan's camera is 480 px focal on 256 px: push the scene back so it fits the frame."""
    T = o2c.copy()
    T[2, 3] += 1.2
    return T


def test_ho3d(tmp_path, scenes, hand32):
    root = tmp_path / "HO3D_v2"
    frames = []
    for j, sc in enumerate(scenes):
        seq, frame = "ABF10", f"{j:04d}"
        frames.append(f"{seq}/{frame}")
        d = root / "train" / seq
        _png(d / "rgb" / f"{frame}.png", sc["image"])
        go_gl, tr_gl = pose_to_frame(sc["global_orient"], sc["transl"], sc["j0"], F4)
        o2gl = F4 @ sc["object_to_camera"]
        _pkl(d / "meta" / f"{frame}.pkl", {
            "handPose": np.concatenate([go_gl, sc["pose"]]), "handTrans": tr_gl, "handBeta": np.zeros(10),
            "camMat": sc["K"], "objRot": matrix_axis_angle(o2gl[:3, :3])[:, None], "objTrans": o2gl[:3, 3],
            "objName": "006_mustard_bottle", "handJoints3D": sc["keypoints"] @ GL_TO_CV.T})
    from ddfho.io_utils import write_mesh

    write_mesh(tmp_path / "models" / "006_mustard_bottle" / "textured_simple.obj",
               scenes[0]["mesh"].vertices, scenes[0]["mesh"].faces)
    (root / "train.txt").write_text("\n".join(frames) + "\n")
    assert detect_layout(root) == "ho3d"
    ds = build_dataset(root, "train", small_config(), train=False, hand=hand32, **GT)
    ds_masked = _with_masks(ds, scenes)
    _check(ds_masked)
    # the hand pose survived the OpenGL -> OpenCV change: same normalised-to-camera as the scene
    item, ex = ds.get(0)
    np.testing.assert_allclose(ex["hand_to_camera"][:3, 3], _h2c(hand32, scenes[0])[:3, 3], atol=1e-6)


def _h2c(hand, sc):
    from ddfho.geometry.frames import hand_to_world

    return hand_to_world(torch.as_tensor(sc["global_orient"]), torch.as_tensor(sc["transl"]),
                         torch.as_tensor(sc["j0"])).numpy()


class _with_masks:
    """HO3D has no masks in its layout: attach the fixture's for the projection check."""

    def __init__(self, ds, scenes):
        self.ds, self.scenes = ds, scenes

    def __len__(self):
        return len(self.ds)

    def get(self, i):
        rec = self.ds.record(i)
        rec.object_mask = self.scenes[i]["mask"]
        return self.ds.builder.build(rec, None, False, extras=True)


def test_mow_with_a_left_hand(tmp_path, scenes, hand32):
    root = tmp_path / "mow"
    entries = []
    from ddfho.io_utils import write_mesh

    for j, sc in enumerate(scenes):
        iid = f"img{j}"
        img, mask, K = sc["image"], sc["mask"], sc["K"]
        go, pose, tr = sc["global_orient"], sc["pose"], sc["transl"]
        o2c = sc["object_to_camera"]
        side = "right"
        if j == 1:  # the mirror image: a left hand (the box is mirror-symmetric in its own frame)
            M = np.diag([-1.0, 1, 1, 1])
            img, mask, K = mirror_image(img), mirror_image(mask), mirror_intrinsics(K, sc["W"])
            go, pose, tr = left_to_right_pose(go, pose, tr)
            o2c = M @ o2c @ M
            side = "left"
        _png(root / "images" / f"{iid}.png", img)
        _png(root / "masks" / f"{iid}.png", mask.astype(np.uint8) * 255)
        write_mesh(root / "models" / f"box{j}.obj", sc["mesh"].vertices, sc["mesh"].faces)
        entries.append({"image_id": iid, "obj_name": f"box{j}", "hand_pose": list(np.r_[go, pose]),
                        "hand_trans": list(tr), "hand_scale": 1.0, "R": o2c[:3, :3].tolist(),
                        "t": list(o2c[:3, 3]), "s": 1.0, "K": K.tolist(), "side": side})
    (root / "poses.json").write_text(json.dumps(entries))
    (root / "splits").mkdir()
    (root / "splits" / "train.txt").write_text("img0\nimg1\n")
    assert detect_layout(root) == "mow"
    ds = build_dataset(root, "train", small_config(), train=True, hand=hand32, seed=1, **GT)
    _check(ds)
    # the left sample is mirrored back into the right scene: same hand-to-camera
    _, ex = ds.get(1)
    np.testing.assert_allclose(ex["hand_to_camera"], _h2c(hand32, scenes[1]), atol=1e-6)
