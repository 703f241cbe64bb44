"""Reader for the MOW release (``docs/datasets.md``), read as its toolkit and DDF-HO read it::

    mow/poses.json           a list of entries (or a dict image_id -> entry), each with
                             image_id, hand_pose (48 = global + 45), trans (3),
                             hand_R (3x3), hand_t (3), hand_s, R (3x3), t (3), s
    mow/images/<image_id>.jpg (or .png)
    mow/models/<image_id>.obj
    mow/{train,test}.lst     (optional, DDF-HO's split lists; "val" reads test.lst)
    mow/masks/<image_id>.png (optional, ddfho's own: object mask, non-zero = object)

The official reading (zhec/mow ``demo.py`` and its ``utils.py`` renderer; DDF-HO's
``datasets/mow.py`` from IHOI), in the OpenCV camera frame (x right, y down):

* hand: ``x_cam = hand_s (hand_R^T x_mano + hand_t)`` with ``x_mano`` the MANO hand
  posed by ``hand_pose`` and ``trans`` (MANO's convention: rotation about the rest root
  joint, then ``trans``); the 45 articulation values are relative to MANO's mean pose
  (DDF-HO adds ``hands_mean``; ``flat_hand_mean=True`` reads them as flat-hand-zero);
* object: ``x_cam = s (R^T v + t)`` with ``v`` the model's vertices centred on their
  mean and mirrored in y (``center_vertices``; faces reversed to keep the winding);
* camera: fx = fy = L and principal point (L/2, L/2) in continuous pixels, L = max(W,
  H) (the renderer pads the image to L x L at the bottom/right), i.e. cx = cy = L/2 -
  0.5 with ddfho's integer pixel centres.

The hand scale is absorbed exactly by shrinking the whole scene by ``1 / hand_s``
about the camera centre (the image and K do not change).  Without split lists, image
ids (sorted) are split 8/1/1 by position: j % 10 -> train, test, train, val, then six
train (as ``ddfho synth``).  The release's ``demo.py`` passes ``hand_pose`` to a MANO
layer built with 45 PCA components; DDF-HO reads the same values as axis-angles, as
this reader does.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from ddfho.data.items import LAYOUTS_HELP, HandObjectDataset, Record
from ddfho.data.official import find_image, find_mesh, flat_articulation, pose_to_frame, rest_root, rigid, split_48
from ddfho.data.synthetic import load_mesh
from ddfho.data.transforms import load_raw, load_rgb
from ddfho.errors import DdfhoError

SPLIT_PATTERN = ("train", "test", "train", "val", "train", "train", "train", "train", "train", "train")


def is_mow(root: Path) -> bool:
    root = Path(root)
    return (root / "poses.json").is_file() and (root / "images").is_dir()


class MOWDataset(HandObjectDataset):
    """MOW items (see module doc).  ``hand``: the MANO model (``ddfho.hand.load_hand(path)``)."""

    def __init__(self, root, split: str, cfg, train: bool, hand=None, seed: int = 0, sdf: bool = False,
                 flat_hand_mean: bool = False, cache_dir=None, **builder_kwargs):
        super().__init__(cfg, train, hand=hand, seed=seed, sdf=sdf, **builder_kwargs)
        self.root = Path(root)
        if not is_mow(self.root) and is_mow(self.root / "mow"):
            self.root = self.root / "mow"
        missing = [p for p in ("poses.json", "images", "models") if not (self.root / p).exists()]
        if missing:
            raise DdfhoError(f"{self.root} is not a MOW folder: missing {', '.join(missing)}; {LAYOUTS_HELP}")
        if split not in ("train", "val", "test"):
            raise DdfhoError(f"unknown MOW split '{split}'; use train, val or test")
        try:
            data = json.loads((self.root / "poses.json").read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DdfhoError(f"{self.root / 'poses.json'} is not valid JSON ({exc}); re-download it") from None
        if isinstance(data, dict):
            data = [{"image_id": k, **v} for k, v in data.items()]
        entries = {str(e["image_id"]): e for e in data}
        lists = [self.root / f"{'test' if split == 'val' else split}.lst", self.root / "splits" / f"{split}.txt"]
        lst = next((p for p in lists if p.is_file()), None)
        if lst is not None:
            ids = [x for x in lst.read_text().split() if x]
        else:
            ids = [k for j, k in enumerate(sorted(entries)) if SPLIT_PATTERN[j % 10] == split]
        unknown = [x for x in ids if x not in entries]
        if unknown:
            raise DdfhoError(f"{lst}: image ids {unknown[:3]} are not in poses.json")
        self.ids, self.entries = ids, entries
        self.flat_hand_mean = flat_hand_mean
        self.cache_dir = Path(cache_dir) if cache_dir else self.root / "cache"
        self.split = split

    def __len__(self) -> int:
        return len(self.ids)

    def record(self, i: int) -> Record:
        iid = self.ids[i]
        e = self.entries[iid]
        where = f"poses.json entry {iid}"
        try:
            go, pose = split_48(e["hand_pose"])
            if go is None:
                raise DdfhoError(f"{where}: hand_pose has 45 values; MOW's hand_pose holds 48 (global + articulation)")
            trans = np.asarray(e["trans"], dtype=np.float64).reshape(3)
            hand_R = np.asarray(e["hand_R"], dtype=np.float64).reshape(3, 3)
            hand_t = np.asarray(e["hand_t"], dtype=np.float64).reshape(3)
            hs = float(np.asarray(e["hand_s"], dtype=np.float64).reshape(-1)[0])
            R = np.asarray(e["R"], dtype=np.float64).reshape(3, 3)
            t = np.asarray(e["t"], dtype=np.float64).reshape(3)
            s = float(np.asarray(e["s"], dtype=np.float64).reshape(-1)[0])
        except KeyError as exc:
            raise DdfhoError(f"{where} lacks {exc}; docs/datasets.md lists the keys the MOW reader needs") from None
        if not hs > 0:
            raise DdfhoError(f"{where}: hand_s must be positive, got {hs}")
        pose = flat_articulation(pose, self.hand, self.flat_hand_mean)
        betas = e.get("hand_beta")
        # x_cam / hand_s = hand_R^T x_mano + hand_t: a rigid map of the MANO hand
        go, transl = pose_to_frame(go, trans, rest_root(self.hand, betas), rigid(hand_R.T, hand_t))
        image = load_rgb(find_image(self.root / "images", iid))
        H, W = image.shape[:2]
        L = float(max(W, H))
        K = np.array([[L, 0.0, L / 2 - 0.5], [0.0, L, L / 2 - 0.5], [0.0, 0.0, 1.0]])
        o2c = np.eye(4)
        o2c[:3, :3] = (s / hs) * R.T
        o2c[:3, 3] = (s / hs) * t
        mesh_path = find_mesh([self.root / "models" / iid])
        mask = None
        mdir = self.root / "masks"
        if mdir.is_dir():
            try:
                m = load_raw(find_image(mdir, iid))
                mask = (m if m.ndim == 2 else m[..., 0]) > 0
            except DdfhoError:
                mask = None
        return Record(index=i, image=image, K=K, side="right", global_orient=go, pose=pose, transl=transl,
                      betas=betas, mesh=lambda p=str(mesh_path): centred_mirrored_mesh(load_mesh(p)),
                      object_to_camera=o2c, category=-1, object_mask=mask,
                      cache_dir=self.cache_dir, cache_key=iid, info={"entry": e})


def centred_mirrored_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The MOW model as its pose is given for: vertices centred on their mean, y negated,
    faces reversed (so the mirrored mesh keeps outward normals)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    v = (v - v.mean(0)) * np.array([1.0, -1.0, 1.0])
    return trimesh.Trimesh(v, np.asarray(mesh.faces)[:, ::-1], process=False)
