"""Make docs/images/examples.png: the default model on the shipped examples.

For each example (test-split photos the model never saw), the photo's hand-centred
crop with three surfaces projected into it: the previous default meshing, the depth
fusion (grey shading), the Poisson mesh (coloured from the photo, as ``ddfho
reconstruct`` writes it) and the true object; both meshes cut back at the hand; the F-scores of each mesh against the true surface
(docs/metrics.md) in the titles.

    .venv/bin/python docs/make_examples_figure.py [--checkpoint CK] [--quality draft] \\
        [-o docs/images/examples.png]

Prints one line per example and meshing: F@5mm, F@10mm, CD x1e4 and the seconds it took.
The PNG is saved with a 256-colour palette (under 500 KB).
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


def _shaded(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int, colours=None):
    """Surface samples (n, 3) sorted far to near and their RGB (n, 3) in [0, 1]: the
    vertex colours of the sample's face (or white) times a shade from the view ray."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pts, face_idx = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = mesh.face_normals[face_idx]
    view = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    shade = 0.45 + 0.55 * np.abs((normals * view).sum(1))
    base = np.ones((n, 3)) if colours is None else colours[np.asarray(faces)[face_idx, 0], :3] / 255.0
    order = np.argsort(-pts[:, 2])
    return pts[order], (shade[:, None] * base)[order]


def _meshes(ex, checkpoint, quality):
    """{label: (vertices, faces, colours or None, seconds)} of both meshings, camera frame."""
    import torch

    from ddfho.checkpoint import load_model
    from ddfho.data.transforms import load_rgb
    from ddfho.hand.pose_file import read_pose_file
    from ddfho.recon.inputs import read_camera
    from ddfho.recon.photo import reconstruct_mesh
    from ddfho.recon.reconstruct import Reconstructor

    image = load_rgb(ex.image)
    K = read_camera(ex.camera, image.shape[1], image.shape[0])
    pose = read_pose_file(ex.hand)
    t0 = time.perf_counter()
    verts, faces, colours = reconstruct_mesh(image, K, pose, checkpoint, quality=quality, colour=True)
    t1 = time.perf_counter()
    from ddfho.recon.inputs import hand_mesh_of, inference_item

    model, cfg = load_model(checkpoint)
    item, extra = inference_item(image, K, pose, cfg)
    with torch.no_grad():
        old = Reconstructor(model, cfg, quality=quality, meshing="fusion")(item, hand=hand_mesh_of(extra))
    t2 = time.perf_counter()
    return image, K, {"previous meshing (depth fusion)": (old.vertices_camera, old.faces, None, t2 - t1),
                      "Poisson, photo colours": (verts, faces, colours, t1 - t0)}


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh
    from PIL import Image

    from ddfho.default_model import resolve_checkpoint
    from ddfho.examples import example, list_examples
    from ddfho.io_utils import atomic_path
    from ddfho.metrics import evaluate_points, sample_surface

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", help="default: the shipped default model")
    p.add_argument("--quality", default="draft")
    p.add_argument("-o", "--output", default=str(ROOT / "docs" / "images" / "examples.png"))
    args = p.parse_args(argv)
    checkpoint = resolve_checkpoint(args.checkpoint)
    names = list_examples()
    fig, axes = plt.subplots(3, len(names), figsize=(2.6 * len(names), 8.2), dpi=100, squeeze=False)
    for col, name in enumerate(names):
        ex = example(name)
        image, K, meshes = _meshes(ex, checkpoint, args.quality)
        gt = trimesh.load(ex.ground_truth, force="mesh", process=False)
        gt_pts = sample_surface(gt.vertices, gt.faces, n=10000, seed=0)
        gt_uv = _project(np.asarray(gt.vertices), K)
        lo, hi = gt_uv.min(0), gt_uv.max(0)
        centre, half = (lo + hi) / 2, max(hi - lo) * 0.8 + 8
        rows = [(label, v, f, c, evaluate_points(sample_surface(v, f, n=10000, seed=0), gt_pts))
                for label, (v, f, c, seconds) in meshes.items()]
        for label, (v, f, c, seconds) in meshes.items():
            s = evaluate_points(sample_surface(v, f, n=10000, seed=0), gt_pts)
            print(f"{name} {label}: F@5mm {s['f@5mm']:.3f}  F@10mm {s['f@10mm']:.3f}  CD x1e4 {s['cd_x1e4']:.3f}  "
                  f"{seconds:.1f} s", flush=True)
        rows.append(("true object", np.asarray(gt.vertices), np.asarray(gt.faces),
                     np.tile(np.array([[230, 80, 60, 255]], dtype=np.uint8), (len(gt.vertices), 1)), None))
        for row, (label, v, f, c, s) in enumerate(rows):
            ax = axes[row, col]
            ax.imshow(image)
            pts, rgb = _shaded(v, f, 6000, seed=col, colours=c)
            uv = _project(pts, K)
            ax.scatter(uv[:, 0], uv[:, 1], s=1.4, c=np.clip(rgb, 0, 1), alpha=0.9, linewidths=0)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] + half, centre[1] - half)
            ax.set_xticks([])
            ax.set_yticks([])
            title = name if row == 0 else ""
            if s is not None:
                title += f"\nF@5 {s['f@5mm']:.2f}  F@10 {s['f@10mm']:.2f}"
            ax.set_title(title.strip(), fontsize=8)
            if col == 0:
                ax.set_ylabel(label, fontsize=8)
    fig.suptitle(f"Default model ({Path(checkpoint).name}), {args.quality} quality, on the shipped test examples",
                 fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    small = io.BytesIO()
    Image.open(io.BytesIO(buf.getvalue())).convert("RGB").quantize(256).save(small, format="PNG", optimize=True)
    with atomic_path(Path(args.output)) as tmp:
        tmp.write_bytes(small.getvalue())
    print(f"wrote {args.output} ({len(small.getvalue()) / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
