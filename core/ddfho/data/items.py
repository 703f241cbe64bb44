"""From one hand-object observation (a :class:`~ddfho.data.record.Record`) to the batch-contract dict.

:class:`ItemBuilder` makes the dict of :mod:`ddfho.data.batch` from a record the same
way for every reader:

1. left hands are mirrored (image, mask, K, pose and object;
   :func:`ddfho.data.record.mirror_record`, ``ddfho.hand.mirror``);
2. the hand is posed with zero global rotation/translation: hand-frame joints and
   joint transforms, the normalised frame ``x_n = (x_h - c) / 0.2`` and
   ``norm_to_cam = hand_to_camera @ normalised_to_hand``;
3. the crop (``ddfho.data.crop``) around the projected hand keypoints only (never the
   object, so training, evaluation and a user's photo are cropped alike), jittered
   when training, colour jitter when training;
4. ground-truth rays: given (synthetic format) or cast and cached
   (:class:`ddfho.data.gt_cache.GroundTruthCache`); a subset per step
   (``data.ray_mix``); mirrored pairs for objects with a reflective symmetry;
5. optional SDF points (the SDF baseline), cached the same way.

With ``data.pose_noise`` (training only) the model sees a perturbed hand pose while the
ground truth stays the true object: the rays and SDF points, stored in the true hand's
normalised frame, are moved into the perturbed hand's (:func:`normalised_shift`), so the
model learns to put the object where the image shows it, not where exact finger joints
would put it.

:class:`HandObjectDataset` is the base of the readers' datasets; :func:`collate` stacks items.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from ddfho.data import batch as B
from ddfho.data.crop import crop_image, crop_intrinsics, points_box, square_box, to_crop_pixels
from ddfho.data.gt_cache import CACHE_VERSION, GroundTruthCache  # noqa: F401 - CACHE_VERSION re-exported
from ddfho.data.record import (  # noqa: F401 - re-exported: the readers import them from here
    LAYOUTS_HELP,
    SUPPORTED_LAYOUTS,
    Record,
    mirror_record,
    similarity_inverse,
)
from ddfho.data.transforms import color_jitter
from ddfho.errors import DdfhoError


def _subset(n_have: int, n_want: int, rng: np.random.Generator | None) -> np.ndarray:
    """Indices: random without replacement (rng given; with replacement only when too few),
    else the first ``n_want`` (the stored rays are shuffled, so a prefix is a fair sample)."""
    if n_have == 0:
        raise DdfhoError("a sample has no ground-truth rays; re-create it")
    if rng is not None:
        return rng.choice(n_have, size=n_want, replace=n_have < n_want)
    return np.arange(n_want) % n_have


def perturbed_pose(rec: Record, sigma: float, rng: np.random.Generator) -> Record:
    """``rec`` with Gaussian noise of ``sigma`` radians on its global rotation (3 draws)
    and then its 45 articulation angles (45 draws) of ``rng``."""
    return replace(rec, global_orient=np.asarray(rec.global_orient, dtype=np.float64) + rng.normal(0, sigma, 3),
                   pose=np.asarray(rec.pose, dtype=np.float64) + rng.normal(0, sigma, 45))


def normalised_shift(true_obj_to_n: np.ndarray, obj_to_n: np.ndarray) -> tuple[np.ndarray, float]:
    """The map from the true hand's normalised frame to another hand's (4x4 similarity,
    ``obj_to_n @ inverse(true_obj_to_n)``) and its scale (distances multiply by it)."""
    M = np.asarray(obj_to_n, dtype=np.float64) @ similarity_inverse(true_obj_to_n)
    return M, float(np.cbrt(np.linalg.det(M[:3, :3])))


def _moved_points(M: np.ndarray, points) -> np.ndarray:
    """Points (N, 3) through the similarity ``M`` (4x4): (N, 3) float64."""
    return np.asarray(points, dtype=np.float64) @ M[:3, :3].T + M[:3, 3]


def _moved_dirs(M: np.ndarray, scale: float, dirs) -> np.ndarray:
    """Unit directions (N, 3) through the similarity ``M`` of scale ``scale``: unit (N, 3)."""
    return np.asarray(dirs, dtype=np.float64) @ M[:3, :3].T / scale


class ItemBuilder:
    """Makes batch-contract dicts from :class:`Record` objects.

    Args:
        cfg: :class:`ddfho.config.Config` (data: image_size, crop_scale, crop_jitter,
            color_jitter, rays_per_object, sym_pairs_per_object; model.sdf_points_per_object).
        hand: a :class:`ddfho.hand.HandModel` (default: the open hand).
        sdf: also produce ``points``/``sdf`` (SDF baseline).
        gt_rays: rays cast and cached per sample when a reader has none (default 48000).
        gt_pairs: mirrored pairs cached per symmetric object (default 4096).
        sdf_pool: SDF points cached per sample (default 2 x sdf_points_per_object).
    """

    def __init__(self, cfg, hand=None, sdf: bool = False, gt_rays: int = 48000, gt_pairs: int = 4096,
                 sdf_pool: int | None = None):
        self.cfg = cfg
        self._hand = hand
        self.sdf = bool(sdf)
        P = int(cfg.model.sdf_points_per_object)
        self.cache = GroundTruthCache(gt_rays, gt_pairs, int(sdf_pool) if sdf_pool is not None else 2 * P)

    @property
    def hand(self):
        if self._hand is None:
            self._hand = default_hand()
        return self._hand

    # ------------------------------------------------------------------ hand
    def hand_frames(self, rec: Record) -> dict:
        """Hand-frame joints, joint transforms, hand->camera and hand->normalised (float64 numpy)."""
        from ddfho.ddf.frames import hand_to_normalised_matrix
        from ddfho.geometry.frames import hand_to_world

        hand = self.hand
        dt = hand.v_template.dtype
        betas = None
        if rec.betas is not None and hand.num_betas:
            betas = torch.as_tensor(np.asarray(rec.betas, dtype=np.float64)[: hand.num_betas], dtype=dt)[None]
        with torch.no_grad():
            out = hand(global_orient=None, pose=torch.as_tensor(np.asarray(rec.pose, dtype=np.float64), dtype=dt),
                       transl=None, betas=betas, vertices=False)
            j0 = hand.rest_joints(betas)[0, 0].double()
            h2c = hand_to_world(torch.as_tensor(np.asarray(rec.global_orient, dtype=np.float64)),
                                torch.as_tensor(np.asarray(rec.transl, dtype=np.float64)), j0).numpy()
        ext = out.extended_joints[0].double().numpy()
        T = out.transforms[0].double().numpy()
        h2n = hand_to_normalised_matrix(ext[1])
        return {"joints_h": ext, "transforms_h": T, "hand_to_camera": h2c, "hand_to_normalised": h2n}

    # ------------------------------------------------------------------ rays / sdf
    def gt_rays_for(self, rec: Record, obj_to_n: np.ndarray) -> dict:
        """Ground-truth rays (synthetic ``rays.npz`` keys): given, cached, or cast now."""
        return self.cache.rays(rec, obj_to_n)

    def sdf_points_for(self, rec: Record, obj_to_n: np.ndarray) -> dict:
        """SDF query points (pool, 3) and GT (pool,) in the normalised frame, cached."""
        return self.cache.sdf_points(rec, obj_to_n)

    # ------------------------------------------------------------------ the item
    def inputs(self, rec: Record, rng: np.random.Generator | None = None, train: bool = False) -> tuple[dict, dict]:
        """The model inputs of a record (no ground truth) and by-products.

        The crop depends on the hand only (its projected joints), never on the object,
        so training, evaluation and reconstruction of a user's photo crop alike.
        """
        from ddfho.geometry.camera import project

        cfg = self.cfg.data
        if rec.side not in ("right", "left"):
            raise DdfhoError(f"sample {rec.index}: hand side {rec.side!r} is neither 'right' nor 'left'")
        if rec.side == "left":
            rec = mirror_record(rec)
        fr = self.hand_frames(rec)
        h2c, h2n = fr["hand_to_camera"], fr["hand_to_normalised"]
        n2c = h2c @ similarity_inverse(h2n)
        joints_n = fr["joints_h"] @ h2n[:3, :3].T + h2n[:3, 3]
        frames_n = fr["transforms_h"].copy()
        frames_n[:, :3, 3] = fr["transforms_h"][:, :3, 3] @ h2n[:3, :3].T + h2n[:3, 3]
        K = np.asarray(rec.K, dtype=np.float64)
        joints_c = fr["joints_h"] @ h2c[:3, :3].T + h2c[:3, 3]
        if np.any(joints_c[:, 2] <= 1e-6):
            raise DdfhoError(f"sample {rec.index}: part of the hand is behind the camera; check the hand pose and "
                             "the camera (OpenCV frame, z forward)")
        kp2 = project(torch.from_numpy(joints_c), torch.from_numpy(K)).numpy()
        S = int(cfg.image_size)
        crop = square_box(points_box(kp2), cfg.crop_scale, cfg.crop_jitter if train else 0.0, rng)
        Kc = crop_intrinsics(K, crop, S)
        image = crop_image(rec.image, crop, S) / 255.0
        if train and cfg.color_jitter > 0:
            image = color_jitter(image, cfg.color_jitter, rng)
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        item = {
            B.IMAGE: image.float().contiguous(),
            B.K: f32(Kc),
            B.NORM_TO_CAM: f32(n2c),
            B.HAND_TO_NORM: f32(h2n),
            B.JOINTS_N: f32(joints_n),
            B.JOINT_FRAMES_N: f32(frames_n),
            B.CATEGORY: torch.tensor(int(rec.category), dtype=torch.int64),
            B.INDEX: torch.tensor(int(rec.index), dtype=torch.int64),
        }
        ex = {"box": crop, "hand_to_camera": h2c, "hand_to_normalised": h2n, "record": rec,
              "keypoints_2d_crop": to_crop_pixels(kp2, crop, S)}
        return item, ex

    def build(self, rec: Record, rng: np.random.Generator | None, train: bool, extras: bool = False,
              truth: Record | None = None):
        """The batch-contract dict (and, with ``extras``, a dict of by-products for checks).

        ``truth``: the record with the true hand pose when ``rec`` carries a perturbed one
        (training with ``data.pose_noise``): the ground truth is the true object, moved
        from the true hand's normalised frame into ``rec``'s.
        """
        cfg = self.cfg.data
        inputs, ex = self.inputs(rec, rng, train)
        rec = ex["record"]  # mirrored for left hands
        h2c, h2n = ex["hand_to_camera"], ex["hand_to_normalised"]
        o2c = np.asarray(rec.object_to_camera, dtype=np.float64)
        obj_to_n = h2n @ similarity_inverse(h2c) @ o2c
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        crop, S = ex["box"], int(cfg.image_size)
        gt_rec, gt_obj_to_n, shift = rec, obj_to_n, None
        if truth is not None:
            gt_rec = mirror_record(truth) if truth.side == "left" else truth
            fr = self.hand_frames(gt_rec)
            gt_obj_to_n = (fr["hand_to_normalised"] @ similarity_inverse(fr["hand_to_camera"])
                           @ np.asarray(gt_rec.object_to_camera, dtype=np.float64))
            shift = normalised_shift(gt_obj_to_n, obj_to_n)

        # ---- rays
        rays = self.gt_rays_for(gt_rec, gt_obj_to_n)
        R = int(cfg.rays_per_object)
        from ddfho.ddf.sampling import training_ray_indices

        idx = training_ray_indices(rays["kind"], R, cfg.ray_mix, rng if train else None)  # data.ray_mix's kinds
        M = int(cfg.sym_pairs_per_object)
        origins, dirs, dist = rays["origins"][idx], rays["dirs"][idx], rays["dist"][idx]
        if shift is not None:
            origins, dirs = _moved_points(shift[0], origins), _moved_dirs(*shift, dirs)
            dist = dist * shift[1]
        item = {
            **inputs,
            B.RAYS_O: f32(origins),
            B.RAYS_D: f32(dirs),
            B.RAYS_HIT: f32(rays["hit"][idx]),
            B.RAYS_DIST: f32(np.where(rays["hit"][idx], dist, 0.0)),
        }
        if "sym_a_origins" in rays and len(rays["sym_a_origins"]) and M > 0:
            j = _subset(len(rays["sym_a_origins"]), M, rng if train else None)
            pairs = [rays[k][j] for k in ("sym_a_origins", "sym_a_dirs", "sym_b_origins", "sym_b_dirs")]
            if shift is not None:
                pairs = [_moved_points(shift[0], pairs[0]), _moved_dirs(*shift, pairs[1]),
                         _moved_points(shift[0], pairs[2]), _moved_dirs(*shift, pairs[3])]
            item.update({
                B.SYM_A_O: f32(pairs[0]), B.SYM_A_D: f32(pairs[1]),
                B.SYM_B_O: f32(pairs[2]), B.SYM_B_D: f32(pairs[3]),
                B.SYM_HIT: f32(rays["sym_a_hit"][j]), B.SYM_MASK: torch.ones(M),
            })
        else:  # no pairs: placeholders with unit directions, masked out
            z = torch.zeros(M, 3)
            d = z.clone()
            d[:, 2] = 1.0
            item.update({B.SYM_A_O: z, B.SYM_A_D: d, B.SYM_B_O: z.clone(), B.SYM_B_D: d.clone(),
                         B.SYM_HIT: torch.zeros(M), B.SYM_MASK: torch.zeros(M)})
        if self.sdf:
            sd = self.sdf_points_for(gt_rec, gt_obj_to_n)
            P = int(self.cfg.model.sdf_points_per_object)
            k = _subset(len(sd["points"]), P, rng if train else None)
            points, sdf = sd["points"][k], sd["sdf"][k]
            if shift is not None:
                points, sdf = _moved_points(shift[0], points), sdf * shift[1]
            item[B.POINTS] = f32(points)
            item[B.SDF] = f32(sdf)
        if not extras:
            return item
        ex.update({"object_to_normalised": obj_to_n, "object_to_camera": o2c})
        if rec.object_mask is not None:
            ex["mask"] = crop_image(rec.object_mask.astype(np.float32), crop, S, mode="nearest")[0] > 0.5
        return item, ex


_DEFAULT_HAND = None


def default_hand():
    """The open hand (float32), built once per process."""
    global _DEFAULT_HAND
    if _DEFAULT_HAND is None:
        from ddfho.hand import open_hand

        _DEFAULT_HAND = open_hand()
    return _DEFAULT_HAND


class HandObjectDataset(torch.utils.data.Dataset):
    """Base class: subclasses implement ``__len__`` and ``record(i) -> Record``.

    Items are deterministic functions of (seed, epoch, i) in training mode (call
    :meth:`set_epoch` every epoch for fresh draws) and of i alone otherwise, whatever
    the number of DataLoader workers.
    """

    def __init__(self, cfg, train: bool, hand=None, seed: int = 0, sdf: bool = False, pose_noise: float = 0.0,
                 **builder_kwargs):
        self.cfg = cfg
        self.train = bool(train)
        self.seed = int(seed)
        self.epoch = 0
        self.pose_noise = float(pose_noise)
        self.builder = ItemBuilder(cfg, hand=hand, sdf=sdf, **builder_kwargs)

    @property
    def hand(self):
        return self.builder.hand

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def record(self, i: int) -> Record:  # pragma: no cover - abstract
        raise NotImplementedError

    def sample_index(self, i: int) -> int | None:
        """The sample id at position ``i`` without reading the sample (None where the
        layout has no cheap answer): lets a resumed evaluation check its rows."""
        return None

    def _rng(self, i: int) -> np.random.Generator | None:
        if not self.train:
            return None
        return np.random.default_rng([self.seed, self.epoch, int(i)])

    def observed_record(self, i: int) -> Record:
        """The record as the model sees it: with ``pose_noise`` (radians, Gaussian on the
        global rotation and the 45-D articulation, fixed per sample) added, as for the
        paper's noisy-pose evaluation."""
        rec = self.record(i)
        if self.pose_noise > 0:
            rec = perturbed_pose(rec, self.pose_noise, np.random.default_rng([self.seed, int(i), 7]))
        return rec

    def _build(self, i: int, extras: bool):
        rec = self.observed_record(i)
        sigma = float(getattr(self.cfg.data, "pose_noise", 0.0) or 0.0)
        if self.train and sigma > 0:  # data.pose_noise: a fresh perturbation every epoch
            noisy = perturbed_pose(rec, sigma, np.random.default_rng([self.seed, self.epoch, int(i), 13]))
            return self.builder.build(noisy, self._rng(i), self.train, extras=extras, truth=rec)
        return self.builder.build(rec, self._rng(i), self.train, extras=extras)

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        return self._build(i % len(self), extras=False)

    def get(self, i: int, extras: bool = True):
        """Like ``dataset[i]`` but also returns by-products (crop box, cropped mask, frames)."""
        return self._build(i % len(self), extras=extras)

    def ground_truth(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The true object surface of sample ``i`` in the true hand frame (metres).

        Returns:
            vertices (V, 3), faces (F, 3), and the camera -> true hand frame 4x4
            (apply it to predictions in the camera frame).  Left hands: as mirrored.
        """
        rec = self.record(i)
        if rec.side == "left":
            rec = mirror_record(rec)
        h2c = self.builder.hand_frames(rec)["hand_to_camera"]
        c2h = similarity_inverse(h2c)
        mesh = rec.load_mesh()
        o2h = c2h @ np.asarray(rec.object_to_camera, dtype=np.float64)
        v = np.asarray(mesh.vertices, dtype=np.float64) @ o2h[:3, :3].T + o2h[:3, 3]
        return v, np.asarray(mesh.faces), c2h

    def category_name(self, i: int) -> str:
        from ddfho.shapes import CATEGORIES

        c = int(self.record(i).category)
        return CATEGORIES[c] if 0 <= c < len(CATEGORIES) else "unknown"


def collate(items: list[dict]) -> dict:
    """Stack items into a batch (leading dim B); all items must share keys and shapes."""
    if not items:
        raise DdfhoError("cannot collate an empty list of items")
    keys = set(items[0])
    for it in items[1:]:
        if set(it) != keys:
            raise DdfhoError(f"items have different keys ({sorted(keys ^ set(it))}); "
                             "build all datasets of a batch with the same sdf setting")
    out = {}
    for k in items[0]:
        shapes = {tuple(it[k].shape) for it in items}
        if len(shapes) > 1:
            raise DdfhoError(f"items disagree on the shape of '{k}' ({sorted(shapes)}); use one config for all datasets")
        out[k] = torch.stack([it[k] for it in items])
    return out
