"""Make docs/images/examples.png: the default model on the shipped examples.

For each example (test-split photos the model never saw), the photo's hand-centred
crop with the reconstructed surface projected into it, beside the same view of the
true object, and the F-scores of the mesh against the true surface (docs/metrics.md).

    .venv/bin/python docs/make_examples_figure.py [--checkpoint CK] [--quality draft] \\
        [-o docs/images/examples.png]

Prints one line per example: F@5mm, F@10mm, CD x1e4 and the seconds it took.
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame metres -> (N, 2) pixels (OpenCV)."""
    uvw = points @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def _shaded(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples (n, 3) sorted far to near, and their shade from the view ray."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pts, face_idx = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = mesh.face_normals[face_idx]
    view = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    shade = 0.35 + 0.65 * np.abs((normals * view).sum(1))
    order = np.argsort(-pts[:, 2])
    return pts[order], shade[order]


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh

    from ddfho.data.transforms import load_rgb
    from ddfho.default_model import resolve_checkpoint
    from ddfho.examples import example, list_examples
    from ddfho.hand.pose_file import read_pose_file
    from ddfho.io_utils import atomic_path
    from ddfho.metrics import evaluate_points, sample_surface
    from ddfho.recon.inputs import read_camera
    from ddfho.recon.photo import reconstruct_mesh

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", help="default: the shipped default model")
    p.add_argument("--quality", default="draft")
    p.add_argument("-o", "--output", default=str(ROOT / "docs" / "images" / "examples.png"))
    args = p.parse_args(argv)
    checkpoint = resolve_checkpoint(args.checkpoint)
    names = list_examples()
    fig, axes = plt.subplots(2, len(names), figsize=(2.6 * len(names), 5.6), dpi=110, squeeze=False)
    for col, name in enumerate(names):
        ex = example(name)
        image = load_rgb(ex.image)
        K = read_camera(ex.camera, image.shape[1], image.shape[0])
        t0 = time.perf_counter()
        verts, faces = reconstruct_mesh(image, K, read_pose_file(ex.hand), checkpoint, quality=args.quality)
        seconds = time.perf_counter() - t0
        gt = trimesh.load(ex.ground_truth, force="mesh", process=False)
        scores = evaluate_points(sample_surface(verts, faces, n=10000, seed=0),
                                 sample_surface(gt.vertices, gt.faces, n=10000, seed=0))
        print(f"{name}: F@5mm {scores['f@5mm']:.3f}  F@10mm {scores['f@10mm']:.3f}  "
              f"CD x1e4 {scores['cd_x1e4']:.3f}  {seconds:.1f} s", flush=True)
        gt_uv = _project(np.asarray(gt.vertices), K)
        lo, hi = gt_uv.min(0), gt_uv.max(0)
        centre, half = (lo + hi) / 2, max(hi - lo) * 0.8 + 8
        for row, (label, v, f, colour) in enumerate((("reconstructed", verts, faces, (0.1, 0.75, 0.3)),
                                                     ("true object", np.asarray(gt.vertices), gt.faces,
                                                      (0.9, 0.3, 0.2)))):
            ax = axes[row, col]
            ax.imshow(image)
            pts, shade = _shaded(v, f, 6000, seed=col)
            uv = _project(pts, K)
            ax.scatter(uv[:, 0], uv[:, 1], s=1.2, c=shade[:, None] * np.asarray(colour)[None], alpha=0.8,
                       linewidths=0)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] + half, centre[1] - half)
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(f"{name}\nF@5 {scores['f@5mm']:.2f}  F@10 {scores['f@10mm']:.2f}", fontsize=9)
            if col == 0:
                ax.set_ylabel(label, fontsize=9)
    fig.suptitle(f"Default model ({Path(checkpoint).name}), {args.quality} quality, on the shipped test examples",
                 fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    with atomic_path(Path(args.output)) as tmp:
        tmp.write_bytes(buf.getvalue())
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
