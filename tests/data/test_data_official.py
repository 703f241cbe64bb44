"""ObMan, HO3D and MOW readers on tiny fixtures written in their official layouts.

Each fixture is written from the dataset toolkit's own reading of its files, not from
the reader's assumptions, and each test checks the reader against that reading (an
"oracle" transcribed from the toolkit, in the test), so a misread field fails:

* ObMan: hassony2/obman ``obman/obman.py`` (``cam_intr``, ``cam_extr = diag(1, -1, -1)``,
  ``get_obj_verts_faces``: ``cam_extr @ affine_transform @ [v, 1]`` on the stored
  ``model_normalized.obj`` vertices, ``obj_scale`` not applied again; ``get_verts3d``;
  ``get_segm``: channel 0 of the BGR image, object = 100, right hand 22/24); DDF-HO's
  ``nnutils/hand_utils.py`` ``extract_rt_pose`` reads ``affine_transform`` the same way.
* HO3D: shreyashampali/ho3d ``vis_HO3D.py`` (``forwardKinematics``: MANO with
  ``flat_hand_mean=True``, ``fullpose = handPose``, ``trans = handTrans``; objects
  ``v @ Rodrigues(objRot).T + objTrans``) and ``utils/vis_utils.py``
  (``project_3D_points``: OpenGL -> OpenCV by diag(1, -1, -1), then ``camMat``).
* MOW: zhec/mow ``demo.py`` + ``utils.py`` (``center_vertices``: mean-centred, y
  negated; ``PerspectiveRenderer.Model``: ``(v @ R + t) * s``; K of a max(W, H) square
  image with unit normalised focal) and DDF-HO's ``datasets/mow.py`` (``hand_pose`` =
  global + articulation relative to MANO's mean, ``trans``, ``hand_R/hand_t/hand_s``
  composed the same way, ``ndc_to_screen_intr``).
"""

import copy
import json
import pickle

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image
from scipy.ndimage import binary_dilation
from scipy.spatial.transform import Rotation

from conftest import small_config
from data_scene import make_scene, render_mask
from ddfho.data import batch as B
from ddfho.data.factory import build_dataset, detect_layout
from ddfho.io_utils import write_mesh

GT = dict(gt_rays=4000, gt_pairs=256)
FLIP = np.diag([1.0, -1.0, -1.0])  # the toolkits' cam_extr / coordChangeMat (its own inverse)


def _png(path, arr):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path)


def _pkl(path, d):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        pickle.dump(d, fh)


def _posed(hand, go, pose, transl):
    """Vertices and 21 keypoints (OpenPose order) of the hand posed in float64."""
    f = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=hand.v_template.dtype)  # noqa: E731
    with torch.no_grad():
        out = hand(f(go), f(pose), f(transl))
    return out.vertices[0].double().numpy(), out.keypoints[0].double().numpy()


def _reader_hand(hand, rec):
    return _posed(hand, rec.global_orient, rec.pose, rec.transl)


def _reader_object(rec):
    v = np.asarray(rec.load_mesh().vertices, dtype=np.float64)
    T = np.asarray(rec.object_to_camera, dtype=np.float64)
    return v @ T[:3, :3].T + T[:3, 3]


def _raw_vertices(path):
    return np.asarray(trimesh.load(path, force="mesh", process=False).vertices, dtype=np.float64)


def _check(ds, silhouettes=None, n=2):
    """Items build, and the ground-truth hits (normalised frame -> camera -> crop pixels)
    land on the object: on its silhouette where given (seen or hidden by the hand), else
    on the item's object mask."""
    assert len(ds) == n
    for i in range(n):
        item, ex = ds.get(i)
        assert item[B.IMAGE].shape == (3, 64, 64) and item[B.RAYS_O].shape == (1000, 3)
        assert item[B.SYM_A_O].shape == (64, 3) and item[B.K].dtype == torch.float32
        hit = item[B.RAYS_HIT] > 0.5
        assert hit.sum() > 50
        pn = (item[B.RAYS_O] + item[B.RAYS_DIST][:, None] * item[B.RAYS_D])[hit].double()
        T = item[B.NORM_TO_CAM].double()
        uv = (pn @ T[:3, :3].T + T[:3, 3]) @ item[B.K].double().T
        px = np.round((uv[:, :2] / uv[:, 2:]).numpy()).astype(int)
        mask = ex["mask"].numpy() if silhouettes is None else silhouettes(i, ex)
        ok = (px >= 0).all(1) & (px < 64).all(1)
        on = binary_dilation(mask)[px[ok, 1], px[ok, 0]]
        assert ok.mean() > 0.9 and on.mean() > 0.97  # every hit is on the object (a box)


@pytest.fixture(scope="module")
def mano_like(hand32):
    """The open hand moved to where MANO's rest root joint is (not at the origin) and
    given a non-zero mean pose, so that readers that drop j0 or the mean fail here."""
    hand = copy.deepcopy(hand32)
    j0 = torch.tensor([0.0957, 0.0064, 0.0062])  # MANO's right-hand rest wrist, metres
    for buf in (hand.v_template, hand.j_template, hand.tip_rest):
        buf += j0
    hand.hands_mean.copy_(torch.linspace(-0.05, 0.05, 45))
    return hand


@pytest.fixture(scope="module")
def scenes(mano_like):
    return [make_scene(mano_like, seed=s) for s in (0, 1)]


# ---------------------------------------------------------------- ObMan

OBMAN_K = np.array([[480.0, 0, 128], [0, 480.0, 128], [0, 0, 1]])  # the toolkit's cam_intr
SHAPENET_PREFIX = "/sequoia/data2/dataset/shapenet/ShapeNetCore.v2"  # where obj_path points in the release


def _obman_official(meta, mesh_file, segm_file):
    """The toolkit's reading: object and hand vertices in the (OpenCV) camera, object mask."""
    v = _raw_vertices(mesh_file)
    hom = np.concatenate([v, np.ones((len(v), 1))], 1)
    obj = FLIP.dot(meta["affine_transform"].dot(hom.T).T[:, :3].T).T
    hand = FLIP.dot(meta["verts_3d"].T).T
    bgr = np.asarray(Image.open(segm_file))[..., ::-1]  # as cv2.imread gives it
    return obj, hand, bgr[:, :, 0] == 100


def test_obman(tmp_path, scenes, mano_like):
    """A right hand and a left hand (the mirror image; ObMan's ``side``), an object
    stored at ShapeNet's normalised size with ``obj_scale`` inside ``affine_transform``,
    the hand partly covering the object in the segmentation."""
    from ddfho.hand.mirror import left_to_right_pose, mirror_points

    root, d = tmp_path / "obman", tmp_path / "obman" / "train"
    files, silhouettes = [], []
    for j, sc in enumerate(scenes):
        name, sid, cls, scale = f"{j:08d}", f"{j}a7ba1f4c892e2da30711cdbdbc7392{j}", "02876657", 0.12
        push = np.array([0.0, 0.0, 1.2])  # 480 px focal on 256 px: the scene moves back to fit
        o2c = sc["object_to_camera"].copy()
        o2c[:3, 3] += push
        go, pose, transl = sc["global_orient"], sc["pose"], sc["transl"] + push
        verts, kp = _posed(mano_like, go, pose, transl)
        box = sc["mesh"]
        side = "right"
        if j == 1:  # a left hand: the mirror image of the right scene (the box is mirror-symmetric)
            M = np.diag([-1.0, 1, 1, 1])
            o2c = M @ o2c @ M
            verts, kp = mirror_points(verts), mirror_points(kp)
            go, pose, transl = left_to_right_pose(go, pose, transl)  # the left hand's own parameters
            side = "left"
        # ShapeNet stores the model normalised; obj_scale and the pose live in affine_transform
        mesh_file = tmp_path / "ShapeNetCore.v2" / cls / sid / "models" / "model_normalized.obj"
        write_mesh(mesh_file, box.vertices / scale, box.faces)
        A = np.diag([1.0, -1, -1, 1]) @ o2c @ np.diag([scale, scale, scale, 1.0])
        silhouette = render_mask(box, o2c, OBMAN_K, 256, 256)
        rows = np.nonzero(silhouette.any(1))[0]
        covered = silhouette & (np.arange(256)[:, None] < rows.min() + (rows.max() - rows.min()) // 4)
        segm = np.zeros((256, 256, 3), np.uint8)  # RGB order as written; the toolkit reads BGR
        segm[..., 2][silhouette] = 100  # BGR 0 ("all"): object 100, hand 22 in front of it
        segm[..., 2][covered] = 22
        segm[..., 1][covered] = 22  # BGR 1 ("hand" render)
        segm[..., 0][silhouette] = 100  # BGR 2 ("obj" render: the whole object)
        _png(d / "segm" / f"{name}.png", segm)
        img = np.zeros((256, 256, 3), np.uint8)
        img[silhouette] = 200
        _png(d / "rgb" / f"{name}.jpg", img)
        meta = {"coords_3d": FLIP.dot(kp.T).T, "coords_2d": np.zeros((21, 2)), "verts_3d": FLIP.dot(verts.T).T,
                "hand_pose": pose, "pca_pose": np.zeros(45), "side": side, "affine_transform": A,
                "obj_path": f"{SHAPENET_PREFIX}/{cls}/{sid}/models/model_normalized.obj", "obj_scale": scale,
                "class_id": cls, "sample_id": sid, "depth_min": 0.0, "depth_max": 0.0}
        _pkl(d / "meta" / f"{name}.pkl", meta)
        files.append((meta, mesh_file, d / "segm" / f"{name}.png"))
        silhouettes.append(silhouette)
    assert detect_layout(root) == "obman" and detect_layout(tmp_path) == "obman"
    ds = build_dataset(root, "train", small_config(), train=False, hand=mano_like, **GT)
    for i, (meta, mesh_file, segm_file) in enumerate(files):
        rec = ds.record(i)
        obj, hand, mask = _obman_official(meta, mesh_file, segm_file)
        assert rec.index == i and rec.side == meta["side"]
        np.testing.assert_array_equal(rec.K, OBMAN_K)
        np.testing.assert_allclose(_reader_object(rec), obj, atol=1e-9)
        np.testing.assert_array_equal(rec.object_mask, mask)
        if rec.side == "right":
            np.testing.assert_allclose(_reader_hand(mano_like, rec)[0], hand, atol=2e-5)
        else:  # the left hand is the mirror image of the right model posed by the mirrored parameters
            right = _posed(mano_like, *left_to_right_pose(rec.global_orient, rec.pose, rec.transl))[0]
            np.testing.assert_allclose(mirror_points(right), hand, atol=2e-5)

    def silhouette_in_crop(i, ex):  # a left sample is mirrored into a right one (u -> W - 1 - u)
        sil = silhouettes[i][:, ::-1] if files[i][0]["side"] == "left" else silhouettes[i]
        return _in_crop(sil, ex)

    _check(ds, silhouette_in_crop)
    assert ds[0][B.CATEGORY] == 0  # bottle
    assert (root / "cache" / "train" / "rays").is_dir()


def _in_crop(full_image_mask, ex):
    """A full-image mask taken through the item's crop."""
    from ddfho.data.crop import crop_image

    return crop_image(full_image_mask.astype(np.float32), ex["box"], 64, mode="nearest")[0].numpy() > 0.5


# ---------------------------------------------------------------- HO3D

def _rotvec(R):
    return Rotation.from_matrix(R).as_rotvec()


def test_ho3d(tmp_path, scenes, mano_like):
    """Annotations in HO3D's OpenGL camera frame; the reader's hand and object in the
    OpenCV frame equal the toolkit's forward kinematics (in OpenGL) flipped by
    coordChangeMat."""
    root = tmp_path / "HO3D_v2"
    frames, metas = [], []
    for j, sc in enumerate(scenes):
        seq, frame = "ABF10", f"{j:04d}"
        frames.append(f"{seq}/{frame}")
        d = root / "train" / seq
        _png(d / "rgb" / f"{frame}.png", sc["image"])
        # the scene's hand and object seen from OpenGL axes: x_gl = FLIP x_cv; MANO turns
        # about the rest root joint j0, then adds trans, so trans_gl = FLIP (j0 + t) - j0
        go_gl = _rotvec(FLIP @ Rotation.from_rotvec(sc["global_orient"]).as_matrix())
        trans_gl = FLIP @ (sc["j0"] + sc["transl"]) - sc["j0"]
        o2gl = np.diag([1.0, -1, -1, 1]) @ sc["object_to_camera"]
        meta = {"handPose": np.concatenate([go_gl, sc["pose"]]), "handTrans": trans_gl, "handBeta": np.zeros(10),
                "camMat": sc["K"], "objRot": _rotvec(o2gl[:3, :3])[:, None], "objTrans": o2gl[:3, 3],
                "objName": "006_mustard_bottle", "handJoints3D": FLIP.dot(sc["keypoints"].T).T}
        _pkl(d / "meta" / f"{frame}.pkl", meta)
        metas.append(meta)
    mesh_file = tmp_path / "models" / "006_mustard_bottle" / "textured_simple.obj"
    write_mesh(mesh_file, scenes[0]["mesh"].vertices, scenes[0]["mesh"].faces)
    (root / "train.txt").write_text("\n".join(frames) + "\n")
    assert detect_layout(root) == "ho3d"
    ds = build_dataset(root, "train", small_config(), train=False, hand=mano_like, **GT)
    for i, meta in enumerate(metas):
        rec = ds.record(i)
        # the toolkit: forwardKinematics(handPose, handTrans, handBeta) in OpenGL, then coordChangeMat
        joints_gl = _posed(mano_like, meta["handPose"][:3], meta["handPose"][3:], meta["handTrans"])[1]
        rodrigues = Rotation.from_rotvec(meta["objRot"].ravel()).as_matrix()  # cv2.Rodrigues(objRot)[0]
        obj_gl = _raw_vertices(mesh_file) @ rodrigues.T + meta["objTrans"]
        np.testing.assert_allclose(_reader_hand(mano_like, rec)[1], joints_gl @ FLIP.T, atol=2e-5)
        np.testing.assert_allclose(_reader_object(rec), obj_gl @ FLIP.T, atol=1e-9)
        np.testing.assert_array_equal(rec.K, meta["camMat"])
        # and that is the scene the fixture was made from
        np.testing.assert_allclose(ds.get(i)[1]["hand_to_camera"], _h2c(scenes[i]), atol=1e-6)
    _check(ds, lambda i, ex: _in_crop(scenes[i]["mask"], ex))  # HO3D ships no masks


def _h2c(sc):
    from ddfho.geometry.frames import hand_to_world

    return hand_to_world(torch.as_tensor(sc["global_orient"]), torch.as_tensor(sc["transl"]),
                         torch.as_tensor(sc["j0"])).numpy()


# ---------------------------------------------------------------- MOW

MOW_W, MOW_H = 150, 120
#: The renderer's camera for a W x H image: unit normalised focal over the L x L padded
#: square, L = max(W, H); principal point L/2 in continuous pixels = L/2 - 0.5 at ddfho's
#: integer pixel centres.
MOW_K = np.array([[150.0, 0, 74.5], [0, 150.0, 74.5], [0, 0, 1]])


def _mow_official(e, mesh_file, hand):
    """The toolkit's reading (demo.py / DDF-HO): hand and object vertices in the camera."""
    go, art = np.asarray(e["hand_pose"][:3]), np.asarray(e["hand_pose"][3:])
    x_mano = _posed(hand, go, art + hand.hands_mean.double().numpy(), e["trans"])[0]  # DDF-HO adds hand_mean
    hand_cam = (x_mano @ np.asarray(e["hand_R"]) + e["hand_t"]) * e["hand_s"]
    v = _raw_vertices(mesh_file)
    v = (v - v.mean(0)) * [1.0, -1.0, 1.0]  # center_vertices(flip_y=True)
    obj_cam = (v @ np.asarray(e["R"]) + e["t"]) * e["s"]
    return hand_cam, obj_cam


def test_mow(tmp_path, mano_like):
    """Entries as the MOW release writes them, a scaled hand (hand_s != 1), MOW's
    articulation relative to MANO's mean pose, a wide image."""
    hand = mano_like
    root = tmp_path / "mow"
    entries, scenes = [], []
    for j in range(2):
        sc = make_scene(hand, W=MOW_W, H=MOW_H, seed=j, K=MOW_K)
        scenes.append(sc)
        iid = f"study_v_aJobyfOfMj{j}_frame000254"
        hand_s, s, hand_R = 1.25 + 0.1 * j, 0.9, Rotation.from_rotvec([0.3, -0.2, 0.5 + j]).as_matrix()
        hand_t = np.array([0.05, -0.02, 0.1])
        # scene (camera / hand_s) = hand_R^T x_mano + hand_t; MANO: R (x - j0) + j0 + trans
        R_sc = Rotation.from_rotvec(sc["global_orient"]).as_matrix()
        go = _rotvec(hand_R @ R_sc)
        trans = hand_R @ (sc["j0"] + sc["transl"] - hand_t) - sc["j0"]
        # the model file: scene box = (s / hand_s) (R^T center_vertices(v) + t)
        o2c = sc["object_to_camera"]
        k = hand_s / s
        box = sc["mesh"]
        v_file = box.vertices * k * [1.0, -1.0, 1.0] + [0.3, 0.1, -0.2]  # any offset: centring removes it
        write_mesh(root / "models" / f"{iid}.obj", v_file, box.faces[:, ::-1])
        entries.append({"image_id": iid, "hand_pose": list(np.r_[go, sc["pose"] - hand.hands_mean.numpy()]),
                        "trans": list(trans), "hand_R": hand_R.tolist(), "hand_t": list(hand_t), "hand_s": hand_s,
                        "R": o2c[:3, :3].T.tolist(), "t": list(o2c[:3, 3] * k), "s": s})
        _png(root / "images" / f"{iid}.jpg", sc["image"])
        _png(root / "masks" / f"{iid}.png", sc["mask"].astype(np.uint8) * 255)
    (root / "poses.json").write_text(json.dumps(entries))
    (root / "train.lst").write_text("\n".join(e["image_id"] for e in entries) + "\n")
    assert detect_layout(root) == "mow"
    ds = build_dataset(root, "train", small_config(), train=True, hand=hand, seed=1, **GT)
    for i, e in enumerate(entries):
        rec = ds.record(i)
        hand_cam, obj_cam = _mow_official(e, root / "models" / f"{e['image_id']}.obj", hand)
        # the reader shrinks the whole scene by 1 / hand_s about the camera (same image)
        np.testing.assert_allclose(_reader_hand(hand, rec)[0] * e["hand_s"], hand_cam, atol=2e-5)
        np.testing.assert_allclose(_reader_object(rec) * e["hand_s"], obj_cam, atol=1e-9)
        np.testing.assert_allclose(rec.K, MOW_K)
        np.testing.assert_allclose(ds.get(i)[1]["hand_to_camera"], _h2c(scenes[i]), atol=1e-6)
    _check(ds)
