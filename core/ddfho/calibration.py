"""A calibrated visibility threshold: the cut-off on the predicted visibility above which
reconstruction keeps a ray's hit, chosen on a validation split (``ddfho calibrate``).

For each sample of the split and each quality level asked, the model is queried on the
very rays reconstruction asks at that level (the query views of
:meth:`ddfho.recon.reconstruct.Reconstructor.query_views`, from the model's inputs only;
their coarse pass uses the default threshold 0.8) and the true object is cast on the
same rays. Then for every candidate threshold ``t`` the kept hits (visibility > ``t``)
go through reconstruction's outlier filter and are scored against the true surface as
``ddfho evaluate`` scores its "points" (hand frame, metres, 12,000 surface samples;
``docs/metrics.md``): F-score at 5 and 10 mm and precision at 5 mm. Also counted: the
**false-to-true hit ratio within 1 cm**, kept rays that truly miss the object but pass
within 1 cm of its surface, per kept ray that truly hits it (the halo around the object).

**Criterion**: the threshold with the highest mean points F@5mm over the samples (ties:
the lower threshold), per quality level. The result is stored in the checkpoint's
``extra["calibration"]`` (:func:`store_calibration`); :func:`ddfho.checkpoint.load_model`
hands it to the model and :class:`ddfho.recon.reconstruct.Reconstructor` uses it for its
point cloud and for its Poisson mesh (made from those same hits) when no threshold is
given (the coarse pass and the depth fusion's mesh keep 0.8: the criterion scores the
points only). A level not calibrated uses the nearest calibrated one.
"""

from __future__ import annotations

import math
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import torch

from ddfho.errors import DdfhoError
from ddfho.quality import QUALITIES

#: Thresholds tried (visibility probabilities).
#: Models trained on many near-miss rays can be under-confident early in training, so the
#: range reaches down to 0.2 (an A/B run at 400 steps peaked at the former lowest, 0.5).
CANDIDATES = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.88, 0.9, 0.92, 0.94, 0.95, 0.96, 0.97, 0.98, 0.99)
#: Reconstruction's threshold when a model carries none.
DEFAULT_THRESHOLD = 0.8
#: "Near the surface" for the false-to-true hit ratio: 1 cm, normalised units.
NEAR = 0.05
LEVELS = QUALITIES  # the quality presets, fastest first


def ray_surface_distance(origins: np.ndarray, dirs: np.ndarray, mesh_n, limit: float = NEAR,
                         step: float = 0.01, surface_points: int = 40000, seed: int = 0) -> np.ndarray:
    """Approximate closest approach of each ray (``t >= 0``) to a mesh, for rays passing
    within ``limit`` of it (others get ``inf``).

    The surface is ``surface_points`` area-weighted samples (about 1 mm apart on a
    hand-held object) and each ray is sampled every ``step`` (normalised units, 0.01 =
    2 mm; at 1 cm from the surface that overestimates by 0.05 mm at most) where it
    crosses the object's bounding sphere grown by ``limit``: the result is within about
    a millimetre of the true distance. (N, 3) float arrays in, (N,) out.
    """
    from scipy.spatial import cKDTree

    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    out = np.full(len(o), np.inf)
    import trimesh

    pts, _ = trimesh.sample.sample_surface(mesh_n, surface_points, seed=seed)
    pts = np.asarray(pts, dtype=np.float64)
    centre = 0.5 * (pts.min(0) + pts.max(0))
    radius = float(np.linalg.norm(pts - centre, axis=1).max()) + limit
    oc = centre - o
    b = np.einsum("ij,ij->i", oc, d)
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - radius * radius)
    near = np.flatnonzero((disc > 0) & (b + np.sqrt(np.maximum(disc, 0.0)) > 0))
    if len(near) == 0:
        return out
    root = np.sqrt(disc[near])
    t0, t1 = np.maximum(b[near] - root, 0.0), b[near] + root
    k = int(math.ceil(float((t1 - t0).max()) / step)) + 1
    tree = cKDTree(pts)
    best = np.full(len(near), np.inf)
    for j in range(k):  # march all candidate rays together
        t = np.minimum(t0 + j * step, t1)
        dist, _ = tree.query(o[near] + t[:, None] * d[near], k=1, distance_upper_bound=limit + step)
        best = np.minimum(best, dist)
    out[near] = np.where(best <= limit, best, np.inf)
    return out


def score_thresholds(origins, dirs, vis, dist, gt_hit, near_miss, n2h, gt_surface, thresholds=CANDIDATES,
                     seed: int = 0, outlier_radius: float = 0.05, min_neighbours: int = 8) -> dict:
    """Scores of one sample at each threshold: ``{t: {f@5mm, f@10mm, precision@5mm,
    false_near, true, n_points}}``.

    Args:
        origins, dirs: (N, 3) the query rays (normalised frame); vis, dist: (N,) the
            model's visibility probability and distance on them.
        gt_hit: (N,) bool, the rays that truly hit the object.
        near_miss: (N,) bool, true misses passing within 1 cm of the surface.
        n2h: 4x4 normalised -> hand frame (metres); gt_surface: (M, 3) true surface
            samples in the hand frame.
    """
    from ddfho.evaluate import N_SURFACE
    from ddfho.metrics import evaluate_points
    from ddfho.recon.meshing import remove_outliers

    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    vis = np.asarray(vis)
    dist = np.asarray(dist, dtype=np.float64)
    out = {}
    for t in thresholds:
        keep = vis > t
        pts = remove_outliers(o[keep] + dist[keep, None] * d[keep], outlier_radius, min_neighbours)
        pts = pts @ n2h[:3, :3].T + n2h[:3, 3]
        if len(pts) > N_SURFACE:
            pts = pts[np.random.default_rng(seed).choice(len(pts), N_SURFACE, replace=False)]
        s = evaluate_points(pts, gt_surface)
        out[f"{t:g}"] = {"f@5mm": s["f@5mm"], "f@10mm": s["f@10mm"], "precision@5mm": s["precision@5mm"],
                         "false_near": int((keep & near_miss).sum()), "true": int((keep & gt_hit).sum()),
                         "n_points": int(len(pts))}
    return out


def sample_rows(recons: dict, dataset, i: int) -> dict:
    """Per-level threshold scores of sample ``i`` of ``dataset`` (one JSON-able row);
    ``recons``: level -> :class:`~ddfho.recon.reconstruct.Reconstructor`, whose query
    views (:meth:`~ddfho.recon.reconstruct.Reconstructor.query_views`) are scored."""
    import trimesh

    from ddfho.data import batch as B
    from ddfho.ddf import RayCaster
    from ddfho.evaluate import N_SURFACE
    from ddfho.metrics import sample_surface

    item, ex = dataset.get(i, extras=True)
    mesh = ex["record"].load_mesh()
    T = ex["object_to_normalised"]
    faces = np.asarray(mesh.faces)
    if np.linalg.det(T[:3, :3]) < 0:
        faces = faces[:, [0, 2, 1]]
    mesh_n = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) @ T[:3, :3].T + T[:3, 3], faces,
                             process=False)
    gt_v, gt_f, _ = dataset.ground_truth(i)
    gt = sample_surface(gt_v, gt_f, n=N_SURFACE, seed=i)
    n2h = np.linalg.inv(item[B.HAND_TO_NORM].double().numpy())
    caster = RayCaster(mesh_n)
    row = {"index": int(item[B.INDEX]), "category": dataset.category_name(i)}
    for level, recon in recons.items():
        grids, vis, dist = recon.query_views(item)
        o, d = grids.origins, grids.directions
        gt_hit, _ = caster.cast(o, d)
        near = np.zeros(len(o), dtype=bool)
        near[~gt_hit] = np.isfinite(ray_surface_distance(o[~gt_hit], d[~gt_hit], mesh_n, NEAR, seed=i))
        row[level] = score_thresholds(o, d, vis, dist, gt_hit, near, n2h, gt, seed=i,
                                      outlier_radius=recon.outlier_radius, min_neighbours=recon.min_neighbours)
        row[level]["rays"] = {"n": int(len(o)), "true_hits": int(gt_hit.sum()), "near_misses": int(near.sum())}
    return row


def summarise(rows: list[dict], level: str) -> dict:
    """Mean scores per threshold over ``rows`` (and per category), for one level."""
    table = {}
    for t in (k for k in rows[0][level] if k != "rays"):
        cells = [r[level][t] for r in rows]
        true = sum(c["true"] for c in cells)
        table[t] = {k: float(np.mean([c[k] for c in cells])) for k in ("f@5mm", "f@10mm", "precision@5mm")}
        table[t]["false_per_true_1cm"] = float(sum(c["false_near"] for c in cells) / true) if true else math.inf
        by_cat = {}
        for r, c in zip(rows, cells):
            by_cat.setdefault(r["category"], []).append(c)
        table[t]["categories"] = {
            cat: {"f@5mm": float(np.mean([c["f@5mm"] for c in cs])),
                  "precision@5mm": float(np.mean([c["precision@5mm"] for c in cs])),
                  "false_per_true_1cm": float(sum(c["false_near"] for c in cs) / max(1, sum(c["true"] for c in cs))),
                  "samples": len(cs)}
            for cat, cs in sorted(by_cat.items())}
    return table


def best_threshold(table: dict) -> float:
    """The threshold of ``table`` with the highest mean points F@5mm (ties: the lower one)."""
    return float(max(table, key=lambda t: (table[t]["f@5mm"], -float(t))))


def calibrate(checkpoint, data_dir, split: str = "val", levels=("draft",), limit: int | None = None,
              device: str = "cpu", work: Path | None = None, progress: bool = True, data_kind: str = "auto",
              hand=None) -> dict:
    """Choose the visibility threshold per level on ``split`` (see the module docstring).

    ``work``: folder for the per-sample rows of an unfinished run (a rerun with the same
    arguments goes on from there). Returns the calibration record (to store with
    :func:`store_calibration`).
    """
    from ddfho.checkpoint import load_model
    from ddfho.data.factory import build_dataset, scoring_config
    from ddfho.evaluate import _Partial, rows_still_valid
    from ddfho.io_utils import hold_folder_lock
    from ddfho.recon.reconstruct import Reconstructor

    levels = tuple(levels)
    bad = [lv for lv in levels if lv not in LEVELS]
    if bad or not levels:
        raise DdfhoError(f"unknown quality level(s) {bad}; choose from {', '.join(LEVELS)}")
    model, cfg = load_model(checkpoint, map_location=device)
    if cfg.model.kind != "ddf":
        raise DdfhoError(f"{checkpoint} is an {cfg.model.kind.upper()} model; only DDF models have a visibility "
                         "threshold to calibrate")
    dataset = build_dataset(data_dir, split, scoring_config(cfg), train=False, kind=data_kind, hand=hand)
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    if n == 0:
        raise DdfhoError(f"{data_dir} has no '{split}' samples to calibrate on")
    stat = Path(checkpoint).stat()
    signature = {"checkpoint": str(Path(checkpoint).resolve()), "checkpoint_bytes": stat.st_size,
                 "data": str(Path(data_dir).resolve()), "split": split, "levels": list(levels),
                 "candidates": list(CANDIDATES)}
    work = Path(work) if work is not None else Path(checkpoint).resolve().parent / "calibration"
    start = time.perf_counter()
    with closing(hold_folder_lock(work, "calibration")):
        partial = _Partial(work / "rows.partial.jsonl", signature)
        rows = partial.rows()[:n]
        if len(kept := rows_still_valid(rows, dataset, range(n))) < len(rows):
            rows = kept
            partial.keep(rows)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, initial=len(rows), unit="sample", desc=f"calibrate on {split}", dynamic_ncols=True)
        # a fixed threshold for the coarse pass that bounds the query views, so the views
        # do not depend on a calibration the checkpoint may already hold
        recons = {lv: Reconstructor(model, cfg, quality=lv, threshold=DEFAULT_THRESHOLD, device=device)
                  for lv in levels}
        for i in range(len(rows), n):
            row = sample_rows(recons, dataset, i)
            rows.append(row)
            partial.append(row)
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    tables = {lv: summarise(rows, lv) for lv in levels}
    chosen = {lv: best_threshold(tables[lv]) for lv in levels}
    return {
        "visibility_threshold": chosen,
        "criterion": "highest mean points F@5mm over the samples (ties: the lower threshold)",
        "split": split, "data": _shown(data_dir), "samples": n, "seconds": round(time.perf_counter() - start, 1),
        "indices": [int(r["index"]) for r in rows],  # which samples: two calibrations compare only on the same ones
        "tables": tables,
    }


def _shown(path) -> str:
    import os

    rel = os.path.relpath(Path(path).resolve())
    return str(path) if rel.startswith("..") else rel


def thresholds_of(extra: dict | None) -> dict[str, float]:
    """The calibrated threshold of each level stored in a checkpoint's ``extra`` ({} if none)."""
    found = ((extra or {}).get("calibration") or {}).get("visibility_threshold") or {}
    return {k: float(v) for k, v in found.items() if k in LEVELS}


def threshold_for(thresholds: dict[str, float], quality: str) -> float:
    """The threshold for ``quality``: its calibrated one, else the nearest calibrated level's,
    else :data:`DEFAULT_THRESHOLD`."""
    if quality in thresholds:
        return float(thresholds[quality])
    if not thresholds or quality not in LEVELS:
        return DEFAULT_THRESHOLD
    q = LEVELS.index(quality)
    nearest = min(thresholds, key=lambda lv: (abs(LEVELS.index(lv) - q), -LEVELS.index(lv)))
    return float(thresholds[nearest])


def store_calibration(src, record: dict, dst=None) -> Path:
    """Write checkpoint ``src`` again (to ``dst``, default in place, atomically) with
    ``record`` as ``extra["calibration"]``; nothing else changes (weights keep their dtype)."""
    from ddfho.checkpoint import read_checkpoint
    from ddfho.io_utils import atomic_path

    data = read_checkpoint(src)
    data["extra"] = {**data.get("extra", {}), "calibration": record}
    dst = Path(dst) if dst is not None else Path(src)
    with atomic_path(dst) as tmp:
        torch.save(data, tmp)
    return dst
