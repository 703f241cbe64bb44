"""Reader for the official HO3D (v2) layout (``docs/datasets.md``)::

    HO3D_v2/train.txt, evaluation.txt        "<seq>/<frame>" per line
    HO3D_v2/{train,evaluation}/<seq>/rgb/<frame>.png (or .jpg)
    HO3D_v2/{train,evaluation}/<seq>/meta/<frame>.pkl
        handPose (48: global + 45 articulation, zero = flat hand), handTrans (3), handBeta (10),
        camMat (3x3), objRot (3, axis-angle), objTrans (3), objName
    models/<objName>/textured_simple.obj     YCB models (HO3D_v2/models or beside HO3D_v2)

Read as the HO3D toolkit reads it (shreyashampali/ho3d ``vis_HO3D.py`` and
``utils/vis_utils.py``): the hand is MANO with ``flat_hand_mean=True``, ``fullpose =
handPose``, ``trans = handTrans``, ``betas = handBeta``; object vertices are
``v @ Rodrigues(objRot).T + objTrans``; both are in the OpenGL camera frame (y up, z
backwards) and ``project_3D_points`` takes them to OpenCV by diag(1, -1, -1) before
``camMat`` (used as is, assumed in the pixel-centre convention).
Splits: "train" = train.txt in train/, "test" = evaluation.txt in evaluation/ (its hand
poses are withheld by the benchmark, so items need a meta with handPose), any other
name = ``<split>.txt`` listing frames of train/.  Without a list file every
``<seq>/meta/*.pkl`` of the folder is used.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddfho.data.items import LAYOUTS_HELP, HandObjectDataset, Record
from ddfho.data.official import (GL_TO_CV, find_image, find_mesh, flat_articulation, load_pickle, need,
                                 pose_to_frame, rest_root, rigid, split_48)
from ddfho.data.synthetic import category_index, load_mesh
from ddfho.data.transforms import load_rgb
from ddfho.errors import DdfhoError
from ddfho.geometry.rotations_numpy import axis_angle_to_matrix

#: YCB objects of HO3D with a matching ddfho category.
YCB_CATEGORIES = {
    "006_mustard_bottle": "bottle", "021_bleach_cleanser": "bottle", "024_bowl": "bowl",
    "002_master_chef_can": "can", "005_tomato_soup_can": "can", "010_potted_meat_can": "can",
    "019_pitcher_base": "jar",
}


def is_ho3d(root: Path) -> bool:
    root = Path(root)
    for s in ("train", "evaluation"):
        d = root / s
        if d.is_dir() and any((q / "meta").is_dir() and (q / "rgb").is_dir() for q in d.iterdir() if q.is_dir()):
            return True
    return False


class HO3DDataset(HandObjectDataset):
    """HO3D v2 items (see module doc).  ``hand``: the MANO model (``ddfho.hand.load_hand(path)``)."""

    def __init__(self, root, split: str, cfg, train: bool, hand=None, seed: int = 0, sdf: bool = False,
                 models_root=None, flat_hand_mean: bool = True, cache_dir=None, **builder_kwargs):
        super().__init__(cfg, train, hand=hand, seed=seed, sdf=sdf, **builder_kwargs)
        self.root = Path(root)
        if not is_ho3d(self.root) and (self.root / "HO3D_v2").is_dir():
            self.root = self.root / "HO3D_v2"
        folder = "evaluation" if split in ("test", "evaluation") else "train"
        listname = {"train": "train.txt", "test": "evaluation.txt", "evaluation": "evaluation.txt"}.get(
            split, f"{split}.txt")
        self.dir = self.root / folder
        if not self.dir.is_dir():
            raise DdfhoError(f"{self.root} is not an HO3D folder: missing {folder}/; {LAYOUTS_HELP}")
        lst = self.root / listname
        if lst.is_file():
            self.frames = [ln.strip() for ln in lst.read_text().split() if ln.strip()]
        elif split in ("train", "test", "evaluation"):
            self.frames = sorted(f"{p.parent.parent.name}/{p.stem}" for p in self.dir.glob("*/meta/*.pkl"))
        else:
            raise DdfhoError(f"HO3D split '{split}' needs a list file {lst} ('<seq>/<frame>' per line); "
                             "or use train / test")
        if not self.frames:
            raise DdfhoError(f"no HO3D frames for split '{split}' in {self.dir}; {LAYOUTS_HELP}")
        self.models_root = Path(models_root) if models_root else None
        self.flat_hand_mean = flat_hand_mean
        self.cache_dir = Path(cache_dir) if cache_dir else self.root / "cache" / folder
        self.split = split

    def __len__(self) -> int:
        return len(self.frames)

    def record(self, i: int) -> Record:
        seq, frame = self.frames[i].split("/")
        mpath = self.dir / seq / "meta" / f"{frame}.pkl"
        meta = load_pickle(mpath)
        image = load_rgb(find_image(self.dir / seq / "rgb", frame))
        go_gl, pose = split_48(need(meta, "handPose", mpath))
        if go_gl is None:
            raise DdfhoError(f"{mpath}: handPose has 45 values; HO3D's handPose holds 48 (global + articulation)")
        pose = flat_articulation(pose, self.hand, self.flat_hand_mean)
        betas = meta.get("handBeta")
        j0 = rest_root(self.hand, betas)
        F = rigid(GL_TO_CV, np.zeros(3))
        go, transl = pose_to_frame(go_gl, need(meta, "handTrans", mpath).reshape(3), j0, F)
        o2gl = rigid(axis_angle_to_matrix(need(meta, "objRot", mpath).reshape(3)), need(meta, "objTrans", mpath))
        name = str(meta.get("objName"))
        roots = [r for r in (self.models_root, self.root / "models", self.root.parent / "models") if r is not None]
        mesh_path = find_mesh([r / name / "textured_simple.obj" for r in roots])
        return Record(index=i, image=image, K=need(meta, "camMat", mpath).reshape(3, 3), side="right",
                      global_orient=go, pose=pose, transl=transl, betas=betas,
                      mesh=lambda p=str(mesh_path): load_mesh(p), object_to_camera=F @ o2gl,
                      category=category_index(YCB_CATEGORIES.get(name)), object_mask=None,
                      cache_dir=self.cache_dir, cache_key=f"{seq}-{frame}", info={"meta": meta})
