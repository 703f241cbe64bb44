"""Add ray kinds to the cached ground truth of a ``ddfho synth`` dataset, or redraw
them, from its stored objects: no re-render (``ddfho rays DIR``).

For each sample (``samples/<id>/rays.npz``):

1. the object (``objects/<instance>.ply``, object frame) is put into the sample's
   normalised frame with ``meta.json``'s ``object.object_to_hand`` and
   ``normalised_frame.hand_to_normalised``;
2. a prefix of the stored rays is cast again and must give the stored hits (else the
   object or the frames changed since rendering and the sample is refused);
3. :func:`ddfho.ddf.ground_truth.extend_ground_truth` draws the kinds asked (seeded by
   the dataset's seed, the sample index and the kind: a rerun gives the same rays),
   keeping every stored ray of the other kinds exactly;
4. ``rays.npz`` is replaced atomically (complete or unchanged).

A kind already stored with at least the count asked is skipped, so an interrupted
run resumes where it stopped; ``redo`` draws the asked kinds again.
"""

from __future__ import annotations

import time
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ddfho.errors import DdfhoError

#: What ``ddfho rays DIR`` adds when no ``--add`` is given (12,000 rays of each new kind).
DEFAULT_ADD = {"near_miss": 12000, "offset_aimed": 12000, "test_like": 12000}
#: Stored rays cast again per sample to check the object and frames still fit.
CHECK_RAYS = 512


@dataclass
class RaysReport:
    updated: list[int] = field(default_factory=list)
    already_done: int = 0
    seconds: float = 0.0
    hit_rate: dict[str, float] = field(default_factory=dict)  # per added kind, over the updated samples


def parse_additions(items) -> dict[str, int]:
    """``["near_miss=12000", ...]`` -> ``{"near_miss": 12000, ...}`` (checked)."""
    from ddfho.ddf.rayset import TRAINING_KIND_NAMES

    out = {}
    for item in items:
        name, sep, value = str(item).partition("=")
        name = name.strip()
        try:
            n = int(value)
        except ValueError:
            n = -1
        if not sep or n < 1:
            raise DdfhoError(f"--add '{item}' must look like KIND=N with N >= 1 (e.g. near_miss=12000)")
        if name not in TRAINING_KIND_NAMES:
            raise DdfhoError(f"--add: unknown ray kind {name!r}; training kinds are {', '.join(TRAINING_KIND_NAMES)}")
        out[name] = n
    return out


def sample_object_normalised(root: Path, meta: dict) -> trimesh.Trimesh:
    """The sample's object mesh in its normalised frame (from ``meta.json``)."""
    from ddfho.data.synthetic import load_mesh

    try:
        T = np.asarray(meta["normalised_frame"]["hand_to_normalised"], dtype=np.float64) @ \
            np.asarray(meta["object"]["object_to_hand"], dtype=np.float64)
        mesh = load_mesh(Path(root) / meta["object"]["mesh"])
    except KeyError as exc:
        raise DdfhoError(f"sample {meta.get('index', '?')}: meta.json lacks {exc}; re-render that sample") from None
    faces = np.asarray(mesh.faces)
    if np.linalg.det(T[:3, :3]) < 0:
        faces = faces[:, [0, 2, 1]]
    return trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) @ T[:3, :3].T + T[:3, 3], faces, process=False)


def _check_stored(index: int, arrays: dict, caster) -> None:
    k = min(CHECK_RAYS, len(arrays["origins"]))
    if k == 0:
        raise DdfhoError(f"sample {index} has no ground-truth rays; re-render it")
    hit, dist = caster.cast(arrays["origins"][:k], arrays["dirs"][:k])
    agree = float(np.mean(hit == arrays["hit"][:k]))
    both = hit & arrays["hit"][:k]
    off = float(np.median(np.abs(dist[both] - arrays["dist"][:k][both]))) if both.any() else 0.0
    if agree < 0.99 or off > 1e-4:
        raise DdfhoError(f"sample {index}: its stored rays do not fit its stored object ({agree:.1%} of the hits "
                         f"agree, median distance change {off:.2g}); was the object or the dataset changed? "
                         "re-render the sample instead")


def _write_rays(path: Path, arrays: dict) -> None:
    from ddfho.io_utils import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:  # a file object: numpy won't append ".npz" to the name
            np.savez_compressed(fh, **arrays)


def update_dataset_rays(root, counts: dict[str, int] | None = None, splits=None, redo: bool = False,
                        limit: int | None = None, progress: bool = False) -> RaysReport:
    """Add (or with ``redo`` redraw) the ray kinds ``counts`` in every sample of ``splits``
    (default: all finished samples) of the synthetic dataset at ``root``."""
    from ddfho.ddf.casting import RayCaster
    from ddfho.ddf.ground_truth import extend_ground_truth, kind_counts
    from ddfho.data.sample_format import finished_samples, read_json, read_split, sample_name
    from ddfho.data.synthetic import check_synthetic_layout
    from ddfho.io_utils import hold_folder_lock

    root = Path(root)
    check_synthetic_layout(root)
    counts = dict(DEFAULT_ADD if counts is None else counts)
    if splits:
        ids = sorted({i for s in splits for i in read_split(root, s)} & finished_samples(root))
    else:
        ids = sorted(finished_samples(root))
    if limit is not None:
        ids = ids[:limit]
    seed = int(read_json(root / "dataset.json").get("settings", {}).get("seed", 0))
    report = RaysReport()
    hits: dict[str, list[float]] = {}
    start = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(ids), unit="sample", desc="rays", dynamic_ncols=True)
    with closing(hold_folder_lock(root / "cache" / "rays-update", "ray update")):
        for index in ids:
            folder = root / "samples" / sample_name(index)
            path = folder / "rays.npz"
            try:
                with np.load(path, allow_pickle=False) as z:
                    arrays = {k: z[k] for k in z.files}
            except (OSError, ValueError, EOFError) as exc:
                raise DdfhoError(f"{path} is not readable ({exc}); re-render sample {index}") from None
            have = kind_counts(arrays)
            if not redo and all(have.get(name, 0) >= n for name, n in counts.items()):
                report.already_done += 1
            else:
                mesh_n = sample_object_normalised(root, read_json(folder / "meta.json"))
                caster = RayCaster(mesh_n)
                _check_stored(index, arrays, caster)
                new, done = extend_ground_truth(arrays, mesh_n, counts, (seed, index), redo=redo, caster=caster)
                if done:
                    _write_rays(path, new)
                    report.updated.append(index)
                    from ddfho.ddf.rayset import KIND_NAMES

                    for name in done:
                        sel = new["kind"] == KIND_NAMES.index(name)
                        hits.setdefault(name, []).append(float(new["hit"][sel].mean()))
                else:
                    report.already_done += 1
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    report.seconds = time.perf_counter() - start
    report.hit_rate = {name: float(np.mean(v)) for name, v in hits.items()}
    return report
