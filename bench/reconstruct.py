"""Seconds from image to mesh on this machine (`ddfho reconstruct` path, CPU), the
meshings (Poisson, the default; the depth fusion; the earlier voxel closing) timed side
by side in one run.

    .venv/bin/python bench/reconstruct.py --data DIR [--checkpoint CK | --config configs/cpu.yaml]
        [--quality draft|normal|high] [--n 3] [--threads 2] [--meshing poisson,fusion,closing]

Per sample of the dataset's test (else train) split and per meshing (each with its own
query rays: the object-centred views of Poisson and the fusion, the closing's full-ball
grids): building
the inputs (crop, hand frames, the hand's mesh), encoding the image, querying the DDF,
meshing (the point cloud, the mesh and the hand cut-back), and the total; then the median of each.  Also the
volume of the mesh inside the hand's mesh before and after the cut-back (cm³), the
faces, and the CPU seconds per sample (``time.process_time``: far less sensitive than
wall time to other jobs on a shared machine).  Without a checkpoint a randomly initialised model of the config is timed (its
query cost is the same; its meshes are not meaningful).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch


def main() -> None:
    from ddfho.checkpoint import load_model
    from ddfho.config import load_config
    from ddfho.data.factory import build_dataset, scoring_config
    from ddfho.errors import DdfhoError
    from ddfho.model.factory import build_model, count_parameters
    from ddfho.recon.fusion import view_grids
    from ddfho.recon.hygiene import hand_mesh_normalised, penetration_volume
    from ddfho.recon.reconstruct import COARSE, MESHINGS, QUALITY, Reconstructor

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--checkpoint")
    p.add_argument("--config", default="configs/cpu.yaml")
    p.add_argument("--quality", default="draft", choices=tuple(QUALITY))
    p.add_argument("--n", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--meshing", default=",".join(MESHINGS), help="comma-separated meshings to time")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.checkpoint:
        model, cfg = load_model(args.checkpoint)
    else:
        cfg = load_config(args.config)
        model = build_model(cfg).eval()
    read_cfg = scoring_config(cfg)  # the stored rays as they are (data.ray_mix unset), as `ddfho evaluate` reads them
    ds = build_dataset(args.data, "test", read_cfg, train=False)
    if len(ds) == 0:  # tiny sets may have no test samples
        ds = build_dataset(args.data, "train", read_cfg, train=False)
    recs = {m: Reconstructor(model, cfg, quality=args.quality, meshing=m) for m in args.meshing.split(",")}
    stages: dict[str, dict[str, list[float]]] = {m: {} for m in recs}
    extra: dict[str, list] = {f"{what}_{m}": [] for m in recs for what in ("faces", "pen_before", "pen_after")}
    scale_cm3 = None
    rays: dict[str, list[int]] = {m: [] for m in recs}
    cpu: dict[str, list[float]] = {m: [] for m in recs}  # CPU seconds of the whole sample (both encodes)
    n_coarse = len(view_grids(*COARSE).origins)
    with torch.no_grad():  # warm-up: the first forward pass allocates; time neither method with it
        next(iter(recs.values())).query_views(ds.get(0, extras=False))
    for i in range(min(args.n, len(ds))):
        order = list(recs.items())
        for meshing, rec in order if i % 2 == 0 else order[::-1]:  # alternating: both see the same load
            c0 = time.process_time()
            t0 = time.perf_counter()
            item = ds.get(i, extras=False)
            hand = hand_mesh_normalised(ds.builder, ds.observed_record(i))
            t1 = time.perf_counter()
            with torch.no_grad():
                rec.model.encode_image({k: v[None] for k, v in item.items() if isinstance(v, torch.Tensor)})
            t2 = time.perf_counter()
            grids, vis, dist = rec.query_views(item)  # encodes again + queries
            t3 = time.perf_counter()
            rays[meshing].append(len(grids.origins) + (n_coarse if meshing != "closing" else 0))
            try:
                mesh = rec.mesh_answers(grids, vis, dist, hand)  # the closing has no hand cut-back
            except DdfhoError as exc:
                print(f"sample {i} ({meshing}): {exc}")
                mesh = None
            t4 = time.perf_counter()
            cpu[meshing].append(time.process_time() - c0)
            for k, v in (("inputs", t1 - t0), ("encode", t2 - t1), ("query", t3 - t2 - (t2 - t1)),
                         ("mesh", t4 - t3), ("total", t4 - t0 - (t2 - t1))):
                stages[meshing].setdefault(k, []).append(v)
            if mesh is None:
                continue
            extra[f"faces_{meshing}"].append(len(mesh.faces))
            n2h = np.linalg.inv(item["hand_to_norm"].double().numpy())
            scale_cm3 = abs(np.linalg.det(n2h[:3, :3])) * 1e6  # normalised units³ -> cm³
            step = 0.01  # normalised units (2 mm)
            extra[f"pen_after_{meshing}"].append(penetration_volume(mesh.vertices, mesh.faces, *hand, step) * scale_cm3)
            if meshing != "closing":  # the closing has no hand cut-back
                before = rec.mesh_answers(grids, vis, dist, None)
                extra[f"pen_before_{meshing}"].append(penetration_volume(before.vertices, before.faces, *hand, step)
                                                      * scale_cm3)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}, torch {torch.__version__} ({torch.get_num_threads()} threads)")
    print(f"model {cfg.name}: {count_parameters(model) / 1e6:.2f}M parameters, quality {args.quality}")
    for meshing, rec in recs.items():
        print(f"{meshing}: {statistics.median(rays[meshing]):.0f} query rays (median), meshing {rec.resolution} "
              f"voxels; median seconds: "
              + ", ".join(f"{k} {statistics.median(v):.2f}" for k, v in stages[meshing].items())
              + f"; CPU seconds (all threads, the timing encode included) {statistics.median(cpu[meshing]):.2f}")
    for k, v in extra.items():
        if v:
            print(f"{k}: median {statistics.median(v):.3g}, mean {np.mean(v):.3g} "
                  f"({'faces' if k.startswith('faces') else 'cm³ inside the hand'}, {len(v)} samples)")


if __name__ == "__main__":
    main()
