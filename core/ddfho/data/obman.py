"""Reader for the official ObMan layout (``docs/datasets.md``)::

    obman/{train,val,test}/rgb/<id>.jpg     256 x 256 renders
    obman/{train,val,test}/segm/<id>.png    object = 100, hand = 22 / 24 (first channel as OpenCV reads it)
    obman/{train,val,test}/meta/<id>.pkl    coords_2d, coords_3d, verts_3d, hand_pose, pca_pose, side,
                                            affine_transform, obj_path, obj_scale, class_id, sample_id, ...

Read as the dataset's toolkit reads it (hassony2/obman ``obman/obman.py``; DDF-HO's
``nnutils/hand_utils.py`` ``extract_rt_pose`` agrees): camera at the origin, identity
rotation, ``cam_intr`` fx = fy = 480, principal point (128, 128); ``cam_extr`` =
diag(1, -1, -1) takes the 3-D annotations from Blender camera axes to OpenCV; object
vertices in the camera = ``cam_extr @ affine_transform @ [v, 1]`` with ``v`` the
vertices of ``model_normalized.obj`` as stored (``obj_scale`` is inside
``affine_transform``); the segmentation is the first channel OpenCV reads (blue in RGB
order).  The mesh is ``obj_path`` when it exists, else re-rooted under
``shapenet_root`` (the part after ``ShapeNetCore.v2/``), else the toolkit's own
``ShapeNetCore.v2/<class_id>/<sample_id>/models/model_normalized.obj``.
ddfho's reading of the hand (see docs/datasets.md): ``hand_pose`` is the 45-D
articulation with zero = flat hand (``flat_hand_mean=False`` adds MANO's mean); the
global rotation and translation come from a rigid fit of the articulated hand's
keypoints to ``coords_3d`` (OpenPose order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddfho.data.items import LAYOUTS_HELP, HandObjectDataset, Record
from ddfho.data.official import (GL_TO_CV, find_image, find_mesh, fit_global, flat_articulation, load_pickle, need,
                                 split_48)
from ddfho.data.synthetic import category_index, load_mesh
from ddfho.data.transforms import load_raw, load_rgb
from ddfho.errors import DdfhoError
from ddfho.hand.mirror import left_to_right_pose, mirror_axis_angle, mirror_points

OBMAN_K = np.array([[480.0, 0.0, 128.0], [0.0, 480.0, 128.0], [0.0, 0.0, 1.0]])
OBMAN_OBJECT_LABEL = 100
#: ShapeNet synsets of ObMan's eight categories -> ddfho category names.
SHAPENET_SYNSETS = {
    "02876657": "bottle", "02880940": "bowl", "02942699": "camera", "02946921": "can",
    "02992529": "cellphone", "03593526": "jar", "03624134": "knife", "04074963": "remote",
}


def is_obman(root: Path) -> bool:
    root = Path(root)
    return any((root / s / "meta").is_dir() and (root / s / "rgb").is_dir() for s in ("train", "val", "test"))


class ObManDataset(HandObjectDataset):
    """ObMan items (see module doc).  ``hand``: the MANO model (``ddfho.hand.load_hand(path)``)."""

    def __init__(self, root, split: str, cfg, train: bool, hand=None, seed: int = 0, sdf: bool = False,
                 shapenet_root=None, flat_hand_mean: bool = True, cache_dir=None, **builder_kwargs):
        super().__init__(cfg, train, hand=hand, seed=seed, sdf=sdf, **builder_kwargs)
        self.root = Path(root)
        if not is_obman(self.root) and (self.root / "obman").is_dir():
            self.root = self.root / "obman"
        if split not in ("train", "val", "test"):
            raise DdfhoError(f"unknown ObMan split '{split}'; use train, val or test")
        self.dir = self.root / split
        missing = [d for d in ("rgb", "segm", "meta") if not (self.dir / d).is_dir()]
        if missing:
            raise DdfhoError(f"{self.dir} is not an ObMan split folder: missing {', '.join(missing)}; {LAYOUTS_HELP}")
        self.names = sorted(p.stem for p in (self.dir / "meta").glob("*.pkl"))
        if not self.names:
            raise DdfhoError(f"{self.dir / 'meta'} holds no .pkl files; download ObMan's annotations")
        self.shapenet_root = Path(shapenet_root) if shapenet_root else None
        self.flat_hand_mean = flat_hand_mean
        self.cache_dir = Path(cache_dir) if cache_dir else self.root / "cache" / split
        self.split = split

    def __len__(self) -> int:
        return len(self.names)

    def _mesh_path(self, obj_path: str) -> Path:
        p = Path(str(obj_path))
        cands = [p, self.root / p] if not p.is_absolute() else [p]
        parts = p.parts
        roots = [r for r in (self.shapenet_root, self.root / "ShapeNetCore.v2", self.root.parent / "ShapeNetCore.v2")
                 if r is not None]
        if "ShapeNetCore.v2" in parts:
            rel = Path(*parts[parts.index("ShapeNetCore.v2") + 1:])
            cands += [r / rel for r in roots]
        if p.suffix == ".pkl":
            cands = [c.with_suffix(".obj") for c in cands] + cands
        return find_mesh(cands)

    def record(self, i: int) -> Record:
        name = self.names[i]
        mpath = self.dir / "meta" / f"{name}.pkl"
        meta = load_pickle(mpath)
        image = load_rgb(find_image(self.dir / "rgb", name))
        segm = load_raw(find_image(self.dir / "segm", name))
        if segm.ndim == 3:
            segm = segm[..., 2]  # OpenCV's first channel (BGR) is RGB's third
        mask = segm == OBMAN_OBJECT_LABEL
        go, pose = split_48(need(meta, "hand_pose", mpath))
        pose = flat_articulation(pose, self.hand, self.flat_hand_mean)
        betas = meta.get("shape")
        kp = need(meta, "coords_3d", mpath).reshape(-1, 3) @ GL_TO_CV.T
        side = str(meta.get("side", "right"))
        if side == "left":  # fit the mirror image with the right model, then mirror the pose back
            go, transl = fit_global(self.hand, mirror_axis_angle(pose), mirror_points(kp), betas)
            go, _, transl = left_to_right_pose(go, pose, transl)
        else:
            go, transl = fit_global(self.hand, pose, kp, betas)
        A = need(meta, "affine_transform", mpath)
        o2c = np.eye(4)
        o2c[:3] = GL_TO_CV @ A[:3]
        cls = str(meta.get("class_id", ""))
        obj_path = meta.get("obj_path")
        if obj_path is None:  # the toolkit's own path: ShapeNetCore.v2/<class_id>/<sample_id>/models/...
            if "sample_id" not in meta:
                raise DdfhoError(f"{mpath} has neither 'obj_path' nor 'class_id'/'sample_id'; "
                                 "re-download ObMan's annotations")
            obj_path = f"ShapeNetCore.v2/{cls}/{meta['sample_id']}/models/model_normalized.obj"
        mesh_path = self._mesh_path(obj_path)
        # sample_id names the ShapeNet model, not the sample: the index is the item's position
        return Record(index=i, image=image, K=OBMAN_K.copy(), side=side, global_orient=go, pose=pose, transl=transl,
                      betas=betas, mesh=lambda p=str(mesh_path): load_mesh(p), object_to_camera=o2c,
                      category=category_index(SHAPENET_SYNSETS.get(cls, cls)), object_mask=mask,
                      cache_dir=self.cache_dir, cache_key=name, info={"meta": meta})
