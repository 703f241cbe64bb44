"""Time :func:`ddfho.render.render_sample` per stage on an ObMan-like sample.

``.venv/bin/python bench/render.py [--n 5] [--size 256] [--samples 16] [--device auto] [--denoise [--denoise-prefilter FAST]] [--threads 1]``
renders the open hand (``wrap`` preset, palm to the camera) beside a cylinder at
0.5 m with ObMan's camera (fx = fy = 480 at 256 px, scaled with ``--size``) and
prints the median and maximum seconds of each stage over ``--n`` draws (the first
render, which loads Cycles' kernels, is reported separately).
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def ob_man_like_sample(size: int = 256):
    """(hand (V, 3) / (F, 3), object trimesh, K) in the camera frame, metres."""
    import torch
    import trimesh

    from ddfho.hand import open_hand, preset_pose

    hand = open_hand(torch.float64)
    pose = torch.as_tensor(preset_pose("wrap")).reshape(1, 45)
    out = hand(pose=pose, global_orient=torch.tensor([[np.pi / 2, 0.3, 0.0]], dtype=torch.float64),
               transl=torch.zeros(1, 3, dtype=torch.float64))
    v = out.vertices[0].numpy()
    v = v - 0.5 * (v.min(0) + v.max(0)) + np.array([-0.03, 0.0, 0.5])
    obj = trimesh.creation.cylinder(0.03, 0.13)
    obj.apply_transform(trimesh.transformations.rotation_matrix(1.2, [1.0, 0.3, 0.0]))
    obj.apply_translation([0.065, 0.0, 0.5])
    f = 480.0 * size / 256.0
    K = np.array([[f, 0.0, (size - 1) / 2.0], [0.0, f, (size - 1) / 2.0], [0.0, 0.0, 1.0]])
    return (v, hand.faces.numpy()), obj, K


def main(argv=None) -> int:
    from ddfho.render import render_sample, sample_appearance

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--device", default="auto", choices=("auto", "cpu", "gpu"))
    ap.add_argument("--denoise", action="store_true")
    ap.add_argument("--denoise-prefilter", choices=("NONE", "FAST", "ACCURATE"), default=None,
                    help="OIDN's guide prefilter (default: ddfho.render.cycles.DENOISE_PREFILTER)")
    ap.add_argument("--threads", type=int, default=0, help="Cycles threads (0: one per core; a synth worker uses 1)")
    ap.add_argument("--backgrounds", default=None, help="folder of background images")
    args = ap.parse_args(argv)
    from ddfho.render import cycles

    if args.denoise_prefilter:
        cycles.DENOISE_PREFILTER = args.denoise_prefilter
    cycles.set_render_threads(args.threads)
    hand, obj, K = ob_man_like_sample(args.size)
    rows, device = [], None
    for i in range(args.n + 1):
        app = sample_appearance(np.random.default_rng(i), backgrounds=args.backgrounds)
        res = render_sample(hand, obj, K, args.size, args.size, appearance=app, samples=args.samples,
                            device=args.device, denoise=args.denoise)
        device = res.device
        if i == 0:
            first = res.timings
            continue
        rows.append(res.timings)
    stages = list(rows[0])
    report = {
        "size": args.size, "samples": args.samples, "denoise": args.denoise,
        "denoise_prefilter": cycles.DENOISE_PREFILTER if args.denoise else None, "threads": args.threads, "device": device, "n": args.n,
        "first_sample_total_s": round(first["total"], 3),
        "median_s": {k: round(float(np.median([r[k] for r in rows])), 3) for k in stages},
        "max_s": {k: round(float(np.max([r[k] for r in rows])), 3) for k in stages},
    }
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
