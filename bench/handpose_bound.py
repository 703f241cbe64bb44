"""How good must the 2-D keypoints be?  The hand fit's root-relative error when it is
given each sample's *true* 2-D keypoints, with Gaussian pixel noise added.

    .venv/bin/python bench/handpose_bound.py data/hd24 [--noise 0,2,5,10,20] [--limit N] [--seed 0]

Runs :func:`ddfho.handpose.fit.fit_hand` exactly as ``ddfho hand detect`` runs it on
MediaPipe's keypoints (2-D points only, the fit's default weights) on every finished
sample, once per noise level (independent, isotropic, per keypoint and axis, pixels).
Prints per level: the mean and median root-relative keypoint error (mm, both wrists at
the origin), how many samples are within 15 mm, and the error left after the best
rotation of the fitted hand onto the true one ("rotation-aligned": the share of the
error that is articulation rather than global rotation).  A detector is only as good
as the noise level whose row it matches.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def _rotation_aligned_mm(fitted: np.ndarray, true: np.ndarray) -> float:
    """Mean distance (mm) of root-relative (21, 3) keypoints after the best rotation (Kabsch)."""
    a, b = fitted - fitted[0], true - true[0]
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    R = u @ np.diag([1.0, 1.0, d]) @ vt
    return float(np.linalg.norm(a @ R.T - b, axis=1).mean() * 1000)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data")
    ap.add_argument("--noise", default="0,2,5,10,20", help="comma-separated pixel noise levels (std)")
    ap.add_argument("--limit", type=int)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from ddfho.handpose.fit import fit_hand

    samples = sorted(p for p in (Path(args.data) / "samples").iterdir() if (p / "meta.json").is_file())
    samples = samples[: args.limit] if args.limit else samples
    metas = [json.loads((s / "meta.json").read_text()) for s in samples]
    print(f"{len(metas)} samples of {args.data}; fit from the true 2-D keypoints plus noise")
    print("noise px | root-relative mean / median mm | within 15 mm | rotation-aligned mean mm | s / fit")
    for sigma in (float(x) for x in args.noise.split(",")):
        rng = np.random.default_rng(args.seed)
        errs, aligned = [], []
        t0 = time.perf_counter()
        for m in metas:
            K = np.asarray(m["camera"]["K"])
            true3 = np.asarray(m["hand"]["keypoints_3d"])
            uv = np.asarray(m["hand"]["keypoints_2d"]) + rng.normal(size=(21, 2)) * sigma
            fit = fit_hand(uv, K, side=m["hand"]["side"])
            errs.append(float(np.linalg.norm((fit.keypoints_3d - fit.keypoints_3d[0]) - (true3 - true3[0]),
                                             axis=1).mean() * 1000))
            aligned.append(_rotation_aligned_mm(fit.keypoints_3d, true3))
        e = np.asarray(errs)
        print(f"{sigma:8.1f} | {e.mean():6.1f} / {np.median(e):6.1f} | {int((e <= 15).sum()):3d} of {len(e)} | "
              f"{np.mean(aligned):6.1f} | {(time.perf_counter() - t0) / len(e):.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
