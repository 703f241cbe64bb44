"""Meshing variants scored on the model's cached answers, so that a choice of meshing
is measured on the same rays, not on a re-run of the model.

    # once: the model's query views and answers for the first N samples of a split
    nice .venv/bin/python bench/mesh_variants.py cache --data data/eval-v --split val --limit 48 \\
        --quality draft --out runs/meshvar/val-draft [--checkpoint CK]
    # then any number of variants on that cache (a table row each, overall and per category)
    .venv/bin/python bench/mesh_variants.py score runs/meshvar/val-draft --variant poisson --variant fusion

Each row gives the DDF points' and the mesh's F-5 / F-10 / CD x1e4 (as ``ddfho
evaluate`` scores them: in the true hand frame, 12,000 samples of the mesh), the mesh's
mean normal angle to the true surface (degrees), its faces and pieces, and the meshing
time per sample.  The variants are :data:`VARIANTS`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

#: Named meshing variants: keyword arguments of mesh_by_poisson ("method": "poisson") or
#: mesh_from_views (the fusion) on top of what Reconstructor passes (the threshold, the
#: hand, the face budget; the fusion also the points).
VARIANTS = {
    "fusion": {},  # the depth fusion with the kept-points slab, as shipped before Poisson
    "fusion-no-slab": {"points": None},
    "fusion-t0.5": {"threshold": 0.5},
    # Poisson reconstruction of the oriented hits (ddfho.recon.poisson, the default), at the points' threshold
    "poisson": {"method": "poisson"},
    "poisson-global-iso": {"method": "poisson", "local_iso": None},
    "poisson-no-crossed": {"method": "poisson", "crossed_radius": None},  # every hit facing its viewer (before)
    "poisson-s1.5": {"method": "poisson", "smooth_sigma": 1.5},
    "poisson-t0.5": {"method": "poisson", "threshold": 0.5},
    "poisson-t0.6": {"method": "poisson", "threshold": 0.6},
    "poisson-t0.65": {"method": "poisson", "threshold": 0.65},
    "poisson-t0.7": {"method": "poisson", "threshold": 0.7},
    "poisson-t0.9": {"method": "poisson", "threshold": 0.9},
    "poisson-r96": {"method": "poisson", "resolution": 96},
    "poisson-r96-s1.5": {"method": "poisson", "resolution": 96, "smooth_sigma": 1.5},
    "poisson-r128": {"method": "poisson", "resolution": 128},
    "poisson-r128-f20k": {"method": "poisson", "resolution": 128, "max_faces": 20000},
    # the Poisson mesh smoothed afterwards by Taubin's volume-keeping filter (trimesh), N passes
    "poisson-taubin5": {"method": "poisson", "taubin": 5},
    "poisson-taubin10": {"method": "poisson", "taubin": 10},
    "poisson-taubin20": {"method": "poisson", "taubin": 20},
    # screened Poisson (Kazhdan and Hoppe 2013) of the same oriented hits, by pymeshlab
    # (not a dependency: PYTHONPATH=DIR after `pip install --target DIR pymeshlab`)
    "screened-d6": {"method": "screened", "depth": 6},
    "screened-d7": {"method": "screened", "depth": 7},
    "screened-d7-w10": {"method": "screened", "depth": 7, "pointweight": 10.0},
    "screened-d7-w1": {"method": "screened", "depth": 7, "pointweight": 1.0},
}


def screened_poisson(grids, vis, dist, threshold, max_faces=None, depth=7, pointweight=4.0,
                     outlier_radius=0.05, min_neighbours=8):
    """Screened Poisson (pymeshlab) of the oriented hits that ddfho.recon.poisson meshes
    (the same outlier rule), decimated to ``max_faces``; not cut back to the hand."""
    import pymeshlab

    from ddfho.recon.meshing import SurfaceMesh, not_isolated
    from ddfho.recon.poisson import oriented_hits

    points, area, _ = oriented_hits(grids, vis, dist, threshold)
    keep = not_isolated(points, outlier_radius, min_neighbours)
    points, area = points[keep], area[keep]
    normals = area / np.linalg.norm(area, axis=1, keepdims=True)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=points, v_normals_matrix=normals))
    ms.generate_surface_reconstruction_screened_poisson(depth=depth, pointweight=pointweight, threads=1,
                                                          preclean=True)
    if max_faces:
        ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(max_faces), preservenormal=True)
    m = ms.current_mesh()
    return SurfaceMesh(m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64),
                       m.vertex_normal_matrix().astype(np.float64))


def _taubin(mesh, iterations: int):
    """``mesh`` (SurfaceMesh) after ``iterations`` passes of Taubin smoothing (lambda 0.5, nu -0.53)."""
    import trimesh

    from ddfho.recon.meshing import SurfaceMesh

    tm = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces, process=False)
    trimesh.smoothing.filter_taubin(tm, lamb=0.5, nu=-0.53, iterations=int(iterations))
    return SurfaceMesh(np.asarray(tm.vertices, dtype=np.float64), mesh.faces, np.asarray(tm.vertex_normals))


def _cache(args) -> int:
    import torch

    from ddfho.checkpoint import load_model
    from ddfho.data import batch as keys
    from ddfho.data.factory import build_dataset, scoring_config
    from ddfho.default_model import resolve_checkpoint
    from ddfho.recon.hygiene import hand_mesh_normalised
    from ddfho.recon.reconstruct import Reconstructor

    torch.set_num_threads(args.threads)
    ck = resolve_checkpoint(args.checkpoint)
    model, cfg = load_model(ck, map_location="cpu")
    dataset = build_dataset(args.data, args.split, scoring_config(cfg), train=False)
    recon = Reconstructor(model, cfg, quality=args.quality)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stat = Path(ck).stat()
    meta = {"checkpoint": str(ck), "checkpoint_bytes": stat.st_size, "checkpoint_mtime_ns": stat.st_mtime_ns,
            "data": args.data, "split": args.split, "quality": args.quality, "mesh_threshold": recon.threshold,
            "points_threshold": recon.points_threshold, "max_faces": recon.max_faces, "resolution": recon.resolution}
    old = json.loads((out / "meta.json").read_text()) if (out / "meta.json").is_file() else None
    if old is not None and old != meta:  # the cached answers are another model's (or split's, or quality's)
        sys.exit(f"{out} caches answers of another run ({old['checkpoint']}, {old['split']}, {old['quality']}); "
                 "use a new --out")
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    n = min(args.limit, len(dataset))
    for i in range(n):
        path = out / f"{i:04d}.npz"
        if path.is_file():
            continue
        item = dataset.get(i, extras=False)
        grids, vis, dist = recon.query_views(item)
        hv, hf = hand_mesh_normalised(dataset.builder, dataset.observed_record(i))
        gt_v, gt_f, cam_to_hand = dataset.ground_truth(i)
        tmp = out / f".{i:04d}.tmp.npz"
        np.savez(tmp, views=recon.views, size=recon.grid, centre=grids.centre, half=grids.half,
                 radius=grids.radius, vis=vis.astype(np.float32), dist=dist.astype(np.float32),
                 hand_v=hv, hand_f=hf, gt_v=gt_v, gt_f=gt_f, cam_to_hand=cam_to_hand,
                 norm_to_cam=item[keys.NORM_TO_CAM].double().numpy(),
                 category=dataset.category_name(i))
        tmp.replace(path)
        print(f"cached {i + 1}/{n}", flush=True)
    return 0


def _score_one(z, meta, kwargs):
    from ddfho.errors import DdfhoError
    from ddfho.evaluate import N_SURFACE
    from ddfho.metrics import evaluate_points, normal_angle, sample_surface
    from ddfho.recon.fusion import mesh_from_views, view_grids
    from ddfho.recon.meshing import remove_outliers

    grids = view_grids(int(z["views"]), int(z["size"]), centre=z["centre"], half=float(z["half"]),
                       radius=float(z["radius"]))
    vis, dist = z["vis"].astype(np.float64), z["dist"].astype(np.float64)
    hit = vis > meta["points_threshold"]
    pts = remove_outliers(grids.origins[hit] + dist[hit, None] * grids.directions[hit], 0.05, 8)
    n2h = z["cam_to_hand"] @ z["norm_to_cam"]
    to_hand = lambda p: p @ n2h[:3, :3].T + n2h[:3, 3]  # noqa: E731
    i = int(z["seed"]) if "seed" in z else 0
    gt = sample_surface(z["gt_v"], z["gt_f"], n=N_SURFACE, seed=i)
    p = to_hand(pts)
    if len(p) > N_SURFACE:
        p = p[np.random.default_rng(i).choice(len(p), N_SURFACE, replace=False)]
    on_points = evaluate_points(p, gt)
    kwargs = dict(kwargs)
    method = kwargs.pop("method", "fusion")
    taubin = kwargs.pop("taubin", 0)
    if method == "screened":
        mesh_fn = screened_poisson
        args = {"threshold": meta["points_threshold"], "max_faces": meta["max_faces"], **kwargs}
    elif method == "poisson":
        from ddfho.recon.poisson import mesh_by_poisson as mesh_fn

        args = {"resolution": meta["resolution"], "threshold": meta["points_threshold"],
                "hand": (z["hand_v"], z["hand_f"]), "max_faces": meta["max_faces"], **kwargs}
    else:
        mesh_fn = mesh_from_views
        args = {"resolution": meta["resolution"], "threshold": meta["mesh_threshold"],
                "hand": (z["hand_v"], z["hand_f"]), "max_faces": meta["max_faces"], "points": pts, **kwargs}
    start = time.perf_counter()
    try:
        mesh = mesh_fn(grids, vis, dist, **args)
        if taubin:
            mesh = _taubin(mesh, taubin)
    except DdfhoError:
        return on_points, evaluate_points(np.zeros((0, 3)), gt), None, 0, 0, time.perf_counter() - start
    seconds = time.perf_counter() - start
    mv = to_hand(mesh.vertices)
    on_mesh = evaluate_points(sample_surface(mv, mesh.faces, n=N_SURFACE, seed=i), gt)
    deg = normal_angle(mv, mesh.faces, z["gt_v"], z["gt_f"], n=N_SURFACE, seed=i)
    import trimesh

    pieces = len(trimesh.graph.connected_components(trimesh.Trimesh(mv, mesh.faces, process=False).face_adjacency,
                                                        nodes=np.arange(len(mesh.faces)), min_len=1))
    return on_points, on_mesh, deg, len(mesh.faces), pieces, seconds


def _score(args) -> int:
    import torch

    torch.set_num_threads(args.threads)
    folder = Path(args.cache)
    meta = json.loads((folder / "meta.json").read_text())
    files = sorted(folder.glob("[0-9]*.npz"))[: args.limit]
    print(f"{len(files)} cached samples of {meta['data']} {meta['split']} ({meta['quality']}), "
          f"mesh threshold {meta['mesh_threshold']}, points threshold {meta['points_threshold']}")
    print("| variant | points F-5 / F-10 / CD | mesh F-5 / F-10 / CD | normals | precision / recall at 5 mm | faces (median) | pieces (mean) "
          "| s / sample | no mesh | per category mesh F-5 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.variant:
        kwargs = VARIANTS[name]
        rows = []
        for f in files:
            z = dict(np.load(f, allow_pickle=False))
            z["seed"] = int(f.stem)
            rows.append((str(z["category"]), *_score_one(z, meta, kwargs)))
        def mean(key, which):
            """Mean over the samples; CD over its finite values (a sample without a mesh
            has CD inf), as ddfho.reports.summarise averages."""
            v = np.array([r[which][key] for r in rows], dtype=np.float64)
            return float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else float("inf")

        failed = sum(r[4] == 0 for r in rows)
        cats = {}
        for r in rows:
            cats.setdefault(r[0], []).append(r[2]["f@5mm"])
        degs = [r[3] for r in rows if r[3] is not None]
        print(f"| {name} | {mean('f@5mm', 1):.3f} / {mean('f@10mm', 1):.3f} / {mean('cd_x1e4', 1):.2f} | "
              f"{mean('f@5mm', 2):.3f} / {mean('f@10mm', 2):.3f} / {mean('cd_x1e4', 2):.2f} | "
              f"{np.mean(degs):.1f} | P/R@5 points {mean('precision@5mm', 1):.3f}/{mean('recall@5mm', 1):.3f} "
              f"mesh {mean('precision@5mm', 2):.3f}/{mean('recall@5mm', 2):.3f} | {int(np.median([r[4] for r in rows]))} | {np.mean([r[5] for r in rows]):.1f} | "
              f"{np.mean([r[6] for r in rows]):.2f} | {failed} | "
              + ", ".join(f"{c} {np.mean(v):.2f}" for c, v in sorted(cats.items())) + " |", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("cache", help="the model's answers on the first samples of a split")
    c.add_argument("--data", required=True)
    c.add_argument("--split", default="val")
    c.add_argument("--limit", type=int, default=48)
    c.add_argument("--quality", default="draft")
    c.add_argument("--checkpoint", default=None)
    c.add_argument("--out", required=True)
    c.add_argument("--threads", type=int, default=1)
    s = sub.add_parser("score", help="meshing variants on a cache")
    s.add_argument("cache")
    s.add_argument("--variant", action="append", choices=sorted(VARIANTS), required=True)
    s.add_argument("--limit", type=int, default=None)
    s.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    return _cache(args) if args.cmd == "cache" else _score(args)


if __name__ == "__main__":
    sys.exit(main())
