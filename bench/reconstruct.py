"""Seconds from image to mesh on this machine (`ddfho reconstruct` path, CPU).

    .venv/bin/python bench/reconstruct.py --data DIR [--checkpoint CK | --config configs/cpu.yaml]
        [--quality draft|normal|high] [--n 3]

Times, per sample of the dataset's test (else train) split: building the inputs
(crop, hand frames), encoding the image, querying the DDF rays, meshing, and the
total.  Without a checkpoint a randomly initialised model of the config is timed
(its query cost is the same; meshing is timed on a sphere of points instead).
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
    from ddfho.data.factory import build_dataset
    from ddfho.model.factory import build_model, count_parameters
    from ddfho.recon.meshing import mesh_from_points
    from ddfho.recon.reconstruct import QUALITY, Reconstructor

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--checkpoint")
    p.add_argument("--config", default="configs/cpu.yaml")
    p.add_argument("--quality", default="draft", choices=tuple(QUALITY))
    p.add_argument("--n", type=int, default=3)
    args = p.parse_args()
    if args.checkpoint:
        model, cfg = load_model(args.checkpoint)
    else:
        cfg = load_config(args.config)
        model = build_model(cfg).eval()
    ds = build_dataset(args.data, "test", cfg, train=False)
    if len(ds) == 0:  # tiny sets may have no test samples
        ds = build_dataset(args.data, "train", cfg, train=False)
    rec = Reconstructor(model, cfg, quality=args.quality)
    stages: dict[str, list[float]] = {}
    for i in range(min(args.n, len(ds))):
        t0 = time.perf_counter()
        item = ds.get(i, extras=False)
        t1 = time.perf_counter()
        with torch.no_grad():
            rec.model.encode_image({k: v[None] for k, v in item.items() if isinstance(v, torch.Tensor)})
        t2 = time.perf_counter()
        points = rec.surface_points_n(item)  # encodes again + queries
        t3 = time.perf_counter()
        if len(points) < 200:  # an untrained model: time the meshing on a sphere of as many points as rays hit
            points = np.random.default_rng(0).normal(size=(20000, 3))
            points = 0.3 * points / np.linalg.norm(points, axis=1, keepdims=True)
        mesh_from_points(points, resolution=rec.resolution)
        t4 = time.perf_counter()
        for k, v in (("inputs", t1 - t0), ("encode", t2 - t1), ("query", t3 - t2 - (t2 - t1)), ("mesh", t4 - t3),
                     ("total", t4 - t0 - (t2 - t1))):
            stages.setdefault(k, []).append(v)
    views, grid, res = QUALITY[args.quality]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch "
          f"{torch.__version__} ({torch.get_num_threads()} threads)")
    print(f"model {cfg.name}: {count_parameters(model) / 1e6:.2f}M parameters, quality {args.quality} "
          f"({views} views x {grid}^2 = {views * grid * grid} rays, meshing {res}^3)")
    print("median seconds: " + ", ".join(f"{k} {statistics.median(v):.2f}" for k, v in stages.items()))


if __name__ == "__main__":
    main()
