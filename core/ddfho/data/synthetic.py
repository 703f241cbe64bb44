"""Dataset over ddfho's synthetic format (``docs/dataset-format.md``)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from ddfho.data.items import LAYOUTS_HELP, HandObjectDataset, Record
from ddfho.data.sample_format import SEGM_LABELS, read_sample, read_split, sample_name
from ddfho.errors import DdfhoError


def category_index(name) -> int:
    from ddfho.shapes import CATEGORIES

    return CATEGORIES.index(name) if name in CATEGORIES else -1


def check_synthetic_layout(root: Path) -> None:
    root = Path(root)
    if not root.is_dir():
        raise DdfhoError(f"dataset folder {root} does not exist; {LAYOUTS_HELP}")
    missing = [p for p in ("dataset.json", "splits", "samples", "objects") if not (root / p).exists()]
    if missing:
        raise DdfhoError(f"{root} is not a ddfho synthetic dataset: missing {', '.join(missing)}; {LAYOUTS_HELP}")


@lru_cache(maxsize=64)
def _load_mesh(path: str) -> trimesh.Trimesh:
    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds
        raise DdfhoError(f"cannot read object mesh {path} ({exc}); re-create the dataset's objects/") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise DdfhoError(f"object mesh {path} has no triangles; re-create the dataset's objects/")
    return m


def load_mesh(path) -> trimesh.Trimesh:
    """A triangle mesh from a file (cached per process; OBJ/PLY/STL/OFF/GLB)."""
    p = Path(path)
    if not p.is_file():
        raise DdfhoError(f"object mesh {p} is missing; check the dataset's model folder (docs/datasets.md)")
    return _load_mesh(str(p))


class SyntheticDataset(HandObjectDataset):
    """Items of a ``ddfho synth`` folder, one per sample of ``split``.

    Args:
        root: the dataset folder (``DIR`` of ``ddfho synth --out DIR``).
        split: "train", "val" or "test".
        cfg: :class:`ddfho.config.Config`.
        train: training mode (random crop/colour jitter, random ray subsets).
        hand: hand model the dataset was made with (default: the open hand; a
            ``mano:<file>`` dataset needs ``ddfho.hand.load_hand(file)``).
        seed: seed of the training draws.
        sdf: also return SDF points (cached in ``DIR/cache/sdf/<id>.npz``).
        compact_rays: read each sample's ``rays.npz`` through its uncompressed float16 copy
            ``DIR/cache/rays16/<id>.npz`` (:func:`ddfho.ddf.storage.compact_rays_of`, written on
            first use); False: the full-precision file, decompressed on every read.
    """

    def __init__(self, root, split: str, cfg, train: bool, hand=None, seed: int = 0, sdf: bool = False,
                 compact_rays: bool = True, **builder_kwargs):
        super().__init__(cfg, train, hand=hand, seed=seed, sdf=sdf, **builder_kwargs)
        self.compact_rays = bool(compact_rays)
        self.root = Path(root)
        check_synthetic_layout(self.root)
        self.split = split
        self.ids = read_split(self.root, split)

    def __len__(self) -> int:
        return len(self.ids)

    def sample_index(self, i: int) -> int:
        return int(self.ids[i])

    def record(self, i: int) -> Record:
        sid = self.ids[i]
        s = read_sample(self.root, sid, rays=not self.compact_rays)
        rays = s.rays
        if self.compact_rays:
            from ddfho.ddf.storage import compact_rays_of

            name = sample_name(sid)
            rays = compact_rays_of(self.root / "samples" / name / "rays.npz",
                                   self.root / "cache" / "rays16" / f"{name}.npz")
        meta = s.meta
        try:
            h, o, cam = meta["hand"], meta["object"], meta["camera"]
            R = np.asarray(cam.get("R", np.eye(3)), dtype=np.float64)
            t = np.asarray(cam.get("t", np.zeros(3)), dtype=np.float64)
            if not (np.allclose(R, np.eye(3)) and np.allclose(t, 0.0)):
                raise DdfhoError(f"sample {sid} of {self.root}: camera R, t are not identity/zero; "
                                 "this reader expects the pose in the camera frame (docs/dataset-format.md)")
            rec = Record(
                index=sid, image=s.rgb, K=np.asarray(cam["K"], dtype=np.float64), side=h.get("side", "right"),
                global_orient=np.asarray(h["global_orient"], dtype=np.float64),
                pose=np.asarray(h["pose"], dtype=np.float64), transl=np.asarray(h["transl"], dtype=np.float64),
                betas=np.asarray(h["betas"]) if h.get("betas") is not None else None,
                mesh=lambda p=str(self.root / o["mesh"]): load_mesh(p),
                object_to_camera=np.asarray(o["object_to_camera"], dtype=np.float64),
                category=category_index(o.get("category")),
                object_mask=s.segm == SEGM_LABELS["object"],
                rays=rays, cache_dir=self.root / "cache", cache_key=sample_name(sid),
                info={"meta": meta, "segm": s.segm},
            )
        except KeyError as exc:
            raise DdfhoError(f"sample {sid} of {self.root}: meta.json lacks {exc}; re-render that sample") from None
        return rec
