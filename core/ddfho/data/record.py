"""What every dataset reader produces: one hand-object observation (:class:`Record`).

Every reader (synthetic, ObMan, HO3D, MOW) turns a sample into a :class:`Record`:
image, intrinsics, hand side and MANO-convention pose **in the OpenCV camera frame**,
the object mesh (its own frame) with its object->camera transform, and the category.
:func:`mirror_record` turns a left-hand record into its right-hand mirror image
(``ddfho.hand.mirror``); :class:`ddfho.data.items.ItemBuilder` makes model items from records.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:  # trimesh (and networkx with it) loads only where a mesh is built
    import trimesh

#: Layouts :func:`ddfho.data.factory.build_dataset` understands (docs/datasets.md).
SUPPORTED_LAYOUTS = (
    "synthetic (ddfho synth: dataset.json, splits/, samples/, objects/)",
    "obman ({train,val,test}/{rgb,segm,meta})",
    "ho3d (HO3D_v2: {train,evaluation}/<seq>/{rgb,meta}, train.txt, evaluation.txt)",
    "mow (images/, models/, poses.json)",
)
LAYOUTS_HELP = "supported layouts: " + "; ".join(SUPPORTED_LAYOUTS) + " (see docs/datasets.md)"


@dataclass
class Record:
    """One observation, camera frame = OpenCV, metres.

    image (H, W, 3) uint8; K (3, 3); side "right"/"left"; global_orient (3), pose (45),
    transl (3) and betas (S or None): MANO-convention pose in the camera frame;
    mesh: the object mesh in its own frame (a trimesh or a zero-argument loader);
    object_to_camera (4, 4): object frame -> camera (rigid or a similarity);
    category: index into ``ddfho.shapes.CATEGORIES`` (-1 unknown); object_mask (H, W)
    bool or None; rays: ground-truth rays in the normalised frame in the synthetic
    format's ``rays.npz`` keys, or None (then cast and cached); cache_dir/cache_key:
    where derived files (rays, SDF points) of this sample are cached (None: never).
    """

    index: int
    image: np.ndarray
    K: np.ndarray
    side: str
    global_orient: np.ndarray
    pose: np.ndarray
    transl: np.ndarray
    mesh: trimesh.Trimesh | Callable[[], trimesh.Trimesh]
    object_to_camera: np.ndarray
    betas: np.ndarray | None = None
    category: int = -1
    object_mask: np.ndarray | None = None
    rays: dict | None = None
    cache_dir: Path | None = None
    cache_key: str | None = None
    info: dict = field(default_factory=dict)

    def load_mesh(self) -> trimesh.Trimesh:
        m = self.mesh() if callable(self.mesh) else self.mesh
        return m


def _mirror_transform(T) -> np.ndarray:
    """A 4x4 transform between two mirrored frames: ``M T M`` with M the x-reflection
    (``ddfho.hand.mirror``), i.e. T with its first row and first column negated, the corner kept."""
    from ddfho.hand.mirror import mirror_points

    out = np.array(T, dtype=np.float64, copy=True)
    out[:3] = mirror_points(out[:3].T).T  # rows: the output x flips
    out[:, :3] = mirror_points(out[:, :3])  # columns: the input x flips
    return out


def mirror_record(rec: Record) -> Record:
    """The right-hand mirror image of a left-hand record (docs/conventions.md, Left hands)."""
    from ddfho.hand.mirror import left_to_right_pose, mirror_faces, mirror_image, mirror_intrinsics, mirror_points

    W = rec.image.shape[1]
    go, pose, transl = left_to_right_pose(np.asarray(rec.global_orient, dtype=np.float64),
                                          np.asarray(rec.pose, dtype=np.float64),
                                          np.asarray(rec.transl, dtype=np.float64))
    mesh = rec.mesh

    def mirrored_mesh():
        import trimesh

        m = mesh() if callable(mesh) else mesh
        return trimesh.Trimesh(mirror_points(m.vertices), mirror_faces(np.asarray(m.faces)), process=False)

    mask = None if rec.object_mask is None else mirror_image(rec.object_mask)
    return replace(rec, image=mirror_image(rec.image), K=mirror_intrinsics(rec.K, W), side="right",
                   global_orient=go, pose=pose, transl=transl, mesh=mirrored_mesh,
                   object_to_camera=_mirror_transform(rec.object_to_camera),
                   object_mask=mask, info={**rec.info, "mirrored": True})


def similarity_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 similarity (rotation, uniform scale, translation), float64."""
    return np.linalg.inv(np.asarray(T, dtype=np.float64))
