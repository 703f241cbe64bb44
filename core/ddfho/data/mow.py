"""Reader for the MOW layout (``docs/datasets.md``; the parts marked *assumed* there are
our reading of the release, check them against your copy)::

    mow/poses.json           a list of entries (or a dict image_id -> entry), each with
                             image_id, obj_name, hand_pose (48 = global + 45, or 45 with
                             hand_global_orient), hand_trans (3), hand_scale (float, default 1),
                             R (3x3), t (3), s (float): object -> camera, x = s R v + t,
                             optional K (3x3) or focal (pixels), optional side
    mow/images/<image_id>.jpg (or .png)
    mow/models/<obj_name or image_id>.obj
    mow/masks/<image_id>.png (optional: object mask, non-zero = object)
    mow/splits/{train,val,test}.txt (optional: image ids)

The camera frame is OpenCV.  A scaled hand (``hand_scale`` != 1, x = hand_scale x MANO)
is handled exactly by shrinking the whole scene about the camera centre by
1 / hand_scale (the image and K do not change).  Without ``K``/``focal`` the camera is
assumed to have fx = fy = max(W, H) and a centred principal point.  Without split
files, image ids (sorted) are split 8/1/1 by position: j % 10 -> train, test, train,
val, then six train (as ``ddfho synth``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ddfho.data.items import LAYOUTS_HELP, HandObjectDataset, Record
from ddfho.data.official import find_image, find_mesh, flat_articulation, split_48
from ddfho.data.synthetic import category_index, load_mesh
from ddfho.data.transforms import load_raw, load_rgb
from ddfho.errors import DdfhoError

SPLIT_PATTERN = ("train", "test", "train", "val", "train", "train", "train", "train", "train", "train")


def is_mow(root: Path) -> bool:
    root = Path(root)
    return (root / "poses.json").is_file() and (root / "images").is_dir()


class MOWDataset(HandObjectDataset):
    """MOW items (see module doc).  ``hand``: the MANO model (``ddfho.hand.load_hand(path)``)."""

    def __init__(self, root, split: str, cfg, train: bool, hand=None, seed: int = 0, sdf: bool = False,
                 flat_hand_mean: bool = True, cache_dir=None, **builder_kwargs):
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
        lst = self.root / "splits" / f"{split}.txt"
        if lst.is_file():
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
                go = np.asarray(e["hand_global_orient"], dtype=np.float64)
            transl = np.asarray(e["hand_trans"], dtype=np.float64).reshape(3)
            R = np.asarray(e["R"], dtype=np.float64).reshape(3, 3)
            t = np.asarray(e["t"], dtype=np.float64).reshape(3)
            s = float(np.asarray(e.get("s", 1.0)).reshape(-1)[0])
        except KeyError as exc:
            raise DdfhoError(f"{where} lacks {exc}; docs/datasets.md lists the keys the MOW reader needs") from None
        pose = flat_articulation(pose, self.hand, self.flat_hand_mean)
        hs = float(np.asarray(e.get("hand_scale", 1.0)).reshape(-1)[0])
        if not hs > 0:
            raise DdfhoError(f"{where}: hand_scale must be positive, got {hs}")
        image = load_rgb(find_image(self.root / "images", iid))
        H, W = image.shape[:2]
        if e.get("K") is not None:
            K = np.asarray(e["K"], dtype=np.float64).reshape(3, 3)
        else:
            f = float(e.get("focal", max(W, H)))
            K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
        o2c = np.eye(4)
        o2c[:3, :3] = s * R / hs
        o2c[:3, 3] = t / hs
        name = str(e.get("obj_name", iid))
        mesh_path = find_mesh([self.root / "models" / name, self.root / "models" / iid])
        mask = None
        mdir = self.root / "masks"
        if mdir.is_dir():
            try:
                m = load_raw(find_image(mdir, iid))
                mask = (m if m.ndim == 2 else m[..., 0]) > 0
            except DdfhoError:
                mask = None
        return Record(index=i, image=image, K=K, side=str(e.get("side", "right")), global_orient=go, pose=pose,
                      transl=transl, betas=e.get("hand_beta"), mesh=lambda p=str(mesh_path): load_mesh(p),
                      object_to_camera=o2c, category=category_index(name), object_mask=mask,
                      cache_dir=self.cache_dir, cache_key=iid, info={"entry": e})
