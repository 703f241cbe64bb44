"""How far the model's hits lie from the true surface, and whether its query views agree in their errors.

Reads a cache of ``bench/mesh_variants.py cache`` (the model's answers to its query views, with the
true object) and casts every query ray at the true object (Embree):

    .venv/bin/python bench/view_agreement.py runs/meshvar/val-draft-final [--calibration 48]

Prints, for the hits above the points' threshold:

- the along-ray error (true distance - predicted, mm) by visibility, and the share of hits whose ray
  misses the object, on the first ``--calibration`` samples and on the rest (a visibility-dependent
  depth bias, if there were one, would show as a median away from 0 and could be calibrated there);
- for the rest: each hit's error along the true surface's normal (mm, positive inside), by how
  squarely its ray meets the surface; then paired with the nearest hit of *another* view at the
  same true surface point (within 2 mm): their correlation, and the share within 5 mm of one
  view, of the two views' mean, and of either view.
  A single surface through the hits can do at best about what the views' mean does; a point cloud
  reaches the true surface when either view does.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

#: Visibility bins of the first table (their lower edge starts at the points' threshold).
VIS_EDGES = (0.7, 0.8, 0.9, 0.95, 0.97, 0.99, 1.01)
#: Bins of |cos| between a hit's ray and the true surface normal (the incidence table).
INCIDENCE_EDGES = (0.0, 0.3, 0.5, 0.7, 0.85, 1.01)
#: Two hits of different views count as one true surface point within this distance (m).
SAME_POINT_M = 0.002
#: Millimetres per metre (the cache's true object is in metres).
MM = 1000.0


def true_hits(z) -> dict:
    """Every query ray of a cached sample cast at the true object, in the hand frame (metres).

    Returns {"hit": (N,) bool, "pred": (N,) predicted distance m, "true": (N,) m (nan where it
    misses), "point": (N, 3) true hit, "cos": (N,) |cos| between ray and true face normal,
    "vis": (N,), "view": (N,) int}.
    """
    import trimesh

    from ddfho.recon.fusion import view_grids

    g = view_grids(int(z["views"]), int(z["size"]), centre=z["centre"], half=float(z["half"]),
                   radius=float(z["radius"]))
    n2h = z["cam_to_hand"] @ z["norm_to_cam"]  # normalised -> hand frame, with its scale
    rot, shift = n2h[:3, :3], n2h[:3, 3]
    origins = g.origins.reshape(-1, 3) @ rot.T + shift
    dirs = g.directions.reshape(-1, 3) @ rot.T
    scale = np.linalg.norm(dirs, axis=1)
    dirs = dirs / scale[:, None]
    mesh = trimesh.Trimesh(z["gt_v"], z["gt_f"], process=False)
    tri, ray, loc = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh).intersects_id(
        origins, dirs, multiple_hits=False, return_locations=True)
    n = len(origins)
    hit, true, point, cos = np.zeros(n, bool), np.full(n, np.nan), np.zeros((n, 3)), np.zeros(n)
    hit[ray], point[ray] = True, loc
    true[ray] = np.linalg.norm(loc - origins[ray], axis=1)
    cos[ray] = np.abs((mesh.face_normals[tri] * dirs[ray]).sum(1))
    vis = z["vis"].reshape(-1).astype(np.float64)
    return {"hit": hit, "pred": z["dist"].reshape(-1) * scale, "true": true, "point": point, "cos": cos,
            "vis": vis, "view": np.repeat(np.arange(int(z["views"])), n // int(z["views"]))}


def depth_table(samples: list[dict], threshold: float) -> list[str]:
    vis = np.concatenate([s["vis"] for s in samples])
    hit = np.concatenate([s["hit"] for s in samples])
    err = np.concatenate([(s["true"] - s["pred"]) * MM for s in samples])
    lines = []
    edges = [threshold, *(e for e in VIS_EDGES if e > threshold)]
    for lo, hi in zip(edges[:-1], edges[1:]):
        inbin = (vis > lo) & (vis <= hi)
        if not inbin.any():
            continue
        e = err[inbin & hit]
        q = np.percentile(e, [10, 25, 50, 75, 90]) if len(e) else [np.nan] * 5
        lines.append(f"| {lo:.2f}-{min(hi, 1):.2f} | {inbin.sum() / (vis > threshold).sum():.2f} | "
                     f"{(inbin & ~hit).sum() / inbin.sum():.2f} | " + " / ".join(f"{x:+.1f}" for x in q) + " |")
    return lines


def view_pairs(samples: list[dict], threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Normal errors (mm) of each kept hit and of the nearest other-view hit at the same true point."""
    from scipy.spatial import cKDTree

    mine_all, other_all = [], []
    for s in samples:
        keep = np.nonzero(s["hit"] & (s["vis"] > threshold))[0]
        normal_err = (s["pred"] - s["true"]) * s["cos"] * MM
        for v in np.unique(s["view"][keep]):
            mine, others = keep[s["view"][keep] == v], keep[s["view"][keep] != v]
            if not len(others):
                continue
            d, j = cKDTree(s["point"][others]).query(s["point"][mine], distance_upper_bound=SAME_POINT_M)
            ok = np.isfinite(d)
            mine_all.append(normal_err[mine[ok]])
            other_all.append(normal_err[others[j[ok]]])
    return np.concatenate(mine_all), np.concatenate(other_all)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cache", help="a bench/mesh_variants.py cache folder")
    p.add_argument("--calibration", type=int, default=48, help="the first N samples form the first half")
    args = p.parse_args(argv)
    folder = Path(args.cache)
    threshold = json.loads((folder / "meta.json").read_text())["points_threshold"]
    files = sorted(folder.glob("[0-9]*.npz"))
    halves = {f"first {args.calibration}": files[:args.calibration], f"the other {len(files) - args.calibration}":
              files[args.calibration:]}
    print(f"{folder}: {len(files)} samples, points threshold {threshold}")
    loaded = {}
    for name, part in halves.items():
        loaded[name] = [true_hits(np.load(f)) for f in part]
        print(f"\nalong-ray error, {name}\n\n| visibility | share of hits | rays that miss | true - predicted, "
              "mm: p10 / p25 / median / p75 / p90 |\n|---|---:|---:|---|")
        print("\n".join(depth_table(loaded[name], threshold)))
    rest = loaded[list(halves)[-1]]
    print(f"\nnormal error by incidence, {list(halves)[-1]}\n\n| abs cos(ray, true normal) | share of hits | "
          "median abs normal error, mm | within 5 mm |\n|---|---:|---:|---:|")
    keep = [s["hit"] & (s["vis"] > threshold) for s in rest]
    cos = np.concatenate([s["cos"][k] for s, k in zip(rest, keep)])
    err = np.concatenate([((s["pred"] - s["true"]) * s["cos"] * MM)[k] for s, k in zip(rest, keep)])
    for lo, hi in zip(INCIDENCE_EDGES[:-1], INCIDENCE_EDGES[1:]):
        m = (cos >= lo) & (cos < hi)
        print(f"| {lo:.2f}-{min(hi, 1):.2f} | {m.mean():.2f} | {np.median(np.abs(err[m])):.2f} | "
              f"{(np.abs(err[m]) < 5).mean():.3f} |")
    a, b = view_pairs(rest, threshold)
    within = lambda e: (np.abs(e) < 5).mean()  # noqa: E731
    print(f"\nviews at the same true point ({len(a):,} pairs): correlation of their normal errors {np.corrcoef(a, b)[0, 1]:.2f}; "
          f"median |error| {np.median(np.abs(a)):.2f} mm (signed {np.median(a):+.2f}, p10 / p90 "
          f"{np.percentile(a, 10):+.1f} / {np.percentile(a, 90):+.1f})")
    print(f"within 5 mm: one view {within(a):.3f}, the two views' mean {within((a + b) / 2):.3f}, "
          f"either view {(np.minimum(np.abs(a), np.abs(b)) < 5).mean():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
