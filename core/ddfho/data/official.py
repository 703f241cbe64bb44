"""Helpers shared by the readers of official layouts (ObMan, HO3D, MOW)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import torch

from ddfho.errors import DdfhoError
from ddfho.geometry.rotations_numpy import axis_angle_to_matrix, matrix_to_axis_angle

#: Blender / OpenGL camera axes -> OpenCV camera axes (a rotation by pi about x).
GL_TO_CV = np.diag([1.0, -1.0, -1.0])
MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb")


def load_pickle(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"annotation {path} is missing; check the dataset folder (docs/datasets.md)")
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh, encoding="latin1")
    except Exception as exc:  # unpickling raises anything
        raise DdfhoError(f"cannot read annotation {path} ({exc}); re-download that file") from None


def need(meta: dict, key: str, path) -> np.ndarray:
    v = meta.get(key)
    if v is None:
        raise DdfhoError(f"{path} has no '{key}'; this split carries no such annotation "
                         "(docs/datasets.md lists the keys each reader needs)")
    return np.asarray(v, dtype=np.float64)


def find_image(folder: Path, stem: str) -> Path:
    for suf in (".png", ".jpg", ".jpeg"):
        p = folder / f"{stem}{suf}"
        if p.is_file():
            return p
    raise DdfhoError(f"no image {folder / stem}.png/.jpg; check the dataset folder (docs/datasets.md)")


def find_mesh(candidates) -> Path:
    tried = []
    for c in candidates:
        c = Path(c)
        opts = [c] if c.suffix.lower() in MESH_SUFFIXES else []
        opts += [c.with_suffix(s) for s in MESH_SUFFIXES] if c.suffix else [Path(f"{c}{s}") for s in MESH_SUFFIXES]
        for p in opts:
            if p.is_file():
                return p
        tried.append(str(c))
    raise DdfhoError(f"object mesh not found (tried {', '.join(tried)}); download the object models and pass "
                     "their folder (docs/datasets.md)")


def rigid(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def flat_articulation(pose, hand, flat_hand_mean: bool) -> np.ndarray:
    """The 45-D articulation with zero = flat hand, as ddfho's hand model takes it.

    ``flat_hand_mean=False``: ``pose`` is relative to MANO's mean hand pose (MANO's own
    default), so ``hand.hands_mean`` is added.
    """
    pose = np.asarray(pose, dtype=np.float64)
    return pose if flat_hand_mean else pose + hand.hands_mean.double().numpy()


def rest_root(hand, betas=None) -> np.ndarray:
    b = None
    if betas is not None and hand.num_betas:
        b = torch.as_tensor(np.asarray(betas, dtype=np.float64)[: hand.num_betas], dtype=hand.v_template.dtype)[None]
    return hand.rest_joints(b)[0, 0].double().numpy()


def pose_to_frame(global_orient, transl, j0, T) -> tuple[np.ndarray, np.ndarray]:
    """MANO (global_orient, transl) of a hand posed in frame A, re-expressed in frame B = T A (rigid T).

    ``x_A = R (x_h - j0) + j0 + t``; ``x_B = T x_A`` gives ``R' = T_R R`` and
    ``t' = T_R (j0 + t) + T_t - j0``.
    """
    T = np.asarray(T, dtype=np.float64)
    R = T[:3, :3] @ axis_angle_to_matrix(global_orient)
    t = T[:3, :3] @ (j0 + np.asarray(transl, dtype=np.float64)) + T[:3, 3] - j0
    return matrix_to_axis_angle(R), t


def fit_global(hand, pose, keypoints_cam, betas=None) -> tuple[np.ndarray, np.ndarray]:
    """(global_orient, transl) aligning the articulated hand's 21 keypoints to ``keypoints_cam``.

    Kabsch on the OpenPose-order keypoints of the hand posed with zero global rotation and
    translation; exact when the keypoints come from the same hand model.
    """
    dt = hand.v_template.dtype
    b = None
    if betas is not None and hand.num_betas:
        b = torch.as_tensor(np.asarray(betas, dtype=np.float64)[: hand.num_betas], dtype=dt)[None]
    with torch.no_grad():
        kp = hand(pose=torch.as_tensor(np.asarray(pose, dtype=np.float64), dtype=dt), betas=b,
                  vertices=False).keypoints[0].double().numpy()
    y = np.asarray(keypoints_cam, dtype=np.float64).reshape(-1, 3)
    if y.shape != kp.shape:
        raise DdfhoError(f"hand keypoints have shape {y.shape}, expected (21, 3) in OpenPose order")
    mx, my = kp.mean(0), y.mean(0)
    U, _, Vt = np.linalg.svd((kp - mx).T @ (y - my))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    t_full = my - R @ mx  # x_cam = R x_h + t_full
    j0 = rest_root(hand, betas)
    transl = t_full - j0 + R @ j0
    return matrix_to_axis_angle(R), transl


def split_48(pose) -> tuple[np.ndarray | None, np.ndarray]:
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    if p.size == 48:
        return p[:3], p[3:]
    if p.size == 45:
        return None, p
    raise DdfhoError(f"hand pose has {p.size} values, expected 45 (articulation) or 48 (global + articulation)")
