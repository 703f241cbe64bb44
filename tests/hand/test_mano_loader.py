"""Loading an official-format MANO pickle, written here in MANO's structure.

The test file is built from the open hand plus 16 joint vertices and 5 tip
vertices, so its J_regressor and tips reproduce the open skeleton exactly; random
shape and pose blend shapes are added and checked against direct numpy formulas.
"""

import pickle
import sys
import types

import numpy as np
import pytest
import scipy.sparse
import torch
from scipy.spatial.transform import Rotation

from ddfho.errors import DdfhoError
from ddfho.hand import load_hand, skeleton
from ddfho.hand.mano import load_mano, read_mano_pickle
from ddfho.hand.template_skeleton import rest_extended_joints


class _Ch:  # how chumpy objects are pickled: their __dict__ holds the array as 'x'
    def __init__(self, x):
        self.x = np.asarray(x, dtype=np.float64)
        self._dirty_vars = set()
        self._itr = None


def _dump_with_chumpy(obj, path):
    chumpy = types.ModuleType("chumpy")
    ch = types.ModuleType("chumpy.ch")
    _Ch.__module__, _Ch.__qualname__ = "chumpy.ch", "Ch"
    ch.Ch = _Ch
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch")}
    sys.modules.update({"chumpy": chumpy, "chumpy.ch": ch})
    try:
        with open(path, "wb") as fh:
            pickle.dump(obj, fh, protocol=2)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def _fake_mano(hand, num_betas=10, seed=0):
    rng = np.random.default_rng(seed)
    ext = rest_extended_joints()
    v_open = hand.v_template.numpy()
    n_open = len(v_open)
    v = np.concatenate([v_open, ext[:16], ext[16:]])
    nv = len(v)
    weights = np.zeros((nv, 16))
    weights[:n_open] = hand.weights.numpy()
    weights[n_open + np.arange(16), np.arange(16)] = 1.0
    for i, f in enumerate(skeleton.FINGERS):
        weights[n_open + 16 + i, skeleton.FINGER_JOINTS[f][2]] = 1.0
    jreg = scipy.sparse.csc_matrix((np.ones(16), (np.arange(16), n_open + np.arange(16))), shape=(16, nv))
    shapedirs = 0.002 * rng.standard_normal((nv, 3, num_betas))
    posedirs = np.zeros((nv, 3, 135))
    wrist_only = np.nonzero(weights[:, 0] > 0.999)[0][:50]
    weights[wrist_only] = np.eye(16)[0]  # exactly rigid with the wrist
    posedirs[wrist_only] = 0.001 * rng.standard_normal((len(wrist_only), 3, 135))
    comps = np.linalg.qr(rng.standard_normal((45, 45)))[0]
    kintree = np.array([[4294967295] + list(skeleton.PARENTS[1:]), list(range(16))], dtype=np.int64)
    data = {
        "v_template": _Ch(v), "f": hand.faces.numpy().astype(np.uint32), "J_regressor": jreg,
        "weights": _Ch(weights), "kintree_table": kintree, "shapedirs": _Ch(shapedirs),
        "posedirs": posedirs, "hands_components": comps, "hands_mean": 0.1 * rng.standard_normal(45),
        "bs_style": "lbs", "bs_type": "lrotmin", "J": _Ch(ext[:16]),
    }
    tips = list(range(n_open + 16, n_open + 21))
    return data, tips, wrist_only


@pytest.fixture(scope="module")
def mano_file(tmp_path_factory, hand64):
    data, tips, wrist_only = _fake_mano(hand64)
    path = tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl"
    _dump_with_chumpy(data, path)
    return path, data, tips, wrist_only


def test_reads_chumpy_entries_without_chumpy(mano_file):
    path, data, _, _ = mano_file
    assert "chumpy" not in sys.modules
    arrays = read_mano_pickle(path)
    np.testing.assert_array_equal(arrays["v_template"], data["v_template"].x)
    np.testing.assert_array_equal(arrays["J_regressor"], data["J_regressor"].toarray())
    assert "chumpy" not in sys.modules


def test_mano_model_reproduces_the_skeleton_and_mesh(mano_file, hand64):
    path, data, tips, _ = mano_file
    mano = load_mano(path, tip_vertex_ids=tips, dtype=torch.float64)
    g = torch.Generator().manual_seed(1)
    go, pose, tr = torch.randn(3, 3, generator=g), 0.5 * torch.randn(3, 45, generator=g), torch.randn(3, 3, generator=g)
    a = mano(go.double(), pose.double(), tr.double())
    b = hand64(go.double(), pose.double(), tr.double())
    torch.testing.assert_close(a.joints, b.joints)
    torch.testing.assert_close(a.keypoints, b.keypoints)
    n_open = len(hand64.v_template)
    # the vertices without pose correctives match the open hand's skinning
    moving = torch.ones(len(mano.v_template), dtype=torch.bool)
    moving[torch.as_tensor(mano_file[3])] = False
    torch.testing.assert_close(a.vertices[:, :n_open][:, moving[:n_open]], b.vertices[:, moving[:n_open]])


def test_shape_blend_shapes_move_mesh_and_joints(mano_file):
    path, data, tips, _ = mano_file
    mano = load_mano(path, tip_vertex_ids=tips, dtype=torch.float64)
    betas = torch.linspace(-1, 1, 10, dtype=torch.float64)
    out = mano(betas=betas)
    v = data["v_template"].x + data["shapedirs"].x @ betas.numpy()
    np.testing.assert_allclose(out.vertices[0].numpy(), v, atol=1e-12)
    np.testing.assert_allclose(out.joints[0].numpy(), data["J_regressor"] @ v, atol=1e-12)


def test_pose_correctives_follow_mano_formula(mano_file):
    path, data, tips, wrist_only = mano_file
    mano = load_mano(path, tip_vertex_ids=tips, dtype=torch.float64)
    pose = np.random.default_rng(2).normal(scale=0.4, size=45)
    out = mano(pose=torch.as_tensor(pose))
    rot = Rotation.from_rotvec(pose.reshape(15, 3)).as_matrix()
    feature = (rot - np.eye(3)).reshape(-1)  # 135
    expect = data["v_template"].x[wrist_only] + data["posedirs"][wrist_only] @ feature
    np.testing.assert_allclose(out.vertices[0, wrist_only].numpy(), expect, atol=1e-12)


def test_pca_poses(mano_file):
    path, data, tips, _ = mano_file
    mano = load_mano(path, tip_vertex_ids=tips, dtype=torch.float64)
    c = torch.tensor([0.5, -1.0, 0.25, 2.0, 0.0, 1.0], dtype=torch.float64)
    expect = c.numpy() @ data["hands_components"][:6]
    np.testing.assert_allclose(mano.pose_from_pca(c, flat_hand_mean=True)[0].numpy(), expect)
    np.testing.assert_allclose(mano.pose_from_pca(c)[0].numpy(), expect + data["hands_mean"])
    with pytest.raises(DdfhoError, match="PCA"):
        load_hand().pose_from_pca(c)


def test_default_tips_need_mano_topology(mano_file):
    with pytest.raises(DdfhoError, match="778"):
        load_mano(mano_file[0])


@pytest.mark.parametrize("content, message", [
    (b"\x00garbage", "cannot read MANO file"),
    (pickle.dumps([1, 2, 3]), "does not hold a MANO model"),
    (pickle.dumps({"v_template": np.zeros((5, 3))}), "no 'f' entry"),
])
def test_malformed_files_give_clear_errors(tmp_path, content, message):
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(content)
    with pytest.raises(DdfhoError, match=message):
        load_mano(path)


class _Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_refuses_to_construct_foreign_classes(tmp_path, capsys):
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(pickle.dumps({"v_template": _Evil()}, protocol=2))
    with pytest.raises(DdfhoError, match="refusing"):
        load_mano(path)
    assert "pwned" not in capsys.readouterr().out


def test_missing_file_and_wrong_tree(tmp_path, mano_file, hand64):
    with pytest.raises(DdfhoError, match="not found"):
        load_mano(tmp_path / "nope.pkl")
    data, tips, _ = _fake_mano(hand64)
    data["kintree_table"] = data["kintree_table"][:, ::-1].copy()
    path = tmp_path / "MANO_RIGHT.pkl"
    _dump_with_chumpy(data, path)
    with pytest.raises(DdfhoError, match="kinematic tree"):
        load_mano(path, tip_vertex_ids=tips)
