"""DDF-HO forward throughput: rays/s of the ray query (image encoded once), encoding time, parameters.

For a "cpu" and a "paper" model configuration: ``configs/<name>.yaml`` (read with
:func:`ddfho.config.load_config`) when it exists and ``--builtin`` is not given,
otherwise the recommended values below. Per configuration:

- parameter count;
- image-encoding time (batch 1), CPU float32;
- rays/s of ``DDFHO.query`` (no grad, float32, CPU) at ``--rays`` rays per image,
  batch 1 and 2, median of ``--trials``;
- with CUDA: images/s of the full forward (encode + query of ``--rays`` rays per
  image) under AMP (float16 autocast), batch 1 and 8.

Inputs are synthetic (random image, hand and rays with the shapes of ``ddfho.data.batch``).

    .venv/bin/python bench/ddf_forward.py [--rays 20000] [--trials 3] [--builtin] [--configs cpu paper]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import torch

from ddfho.config import ModelConfig, load_config
from ddfho.geometry.camera import intrinsics, make_transform
from ddfho.geometry.rays import normalize
from ddfho.geometry.rotations import axis_angle_to_matrix
from ddfho.hand.skeleton import EXTENDED_PARENTS, NUM_JOINTS
from ddfho.model import build_model, count_parameters

ROOT = Path(__file__).resolve().parents[1]
#: Recommended model settings (the paper's: ResNet34, ~24.5M parameters; a CPU-trainable one).
RECOMMENDED = {
    "cpu": dict(encoder="resnet18", feature_dim=128, mlp_width=256),
    "paper": dict(encoder="resnet34", feature_dim=384, mlp_width=512),
}
IMAGE_SIZE = 224


def model_config(name: str, builtin: bool) -> tuple[ModelConfig, int, str]:
    path = ROOT / "configs" / f"{name}.yaml"
    if not builtin and path.is_file():
        cfg = load_config(path)
        return cfg.model, cfg.data.image_size, str(path.relative_to(ROOT))
    return ModelConfig(**RECOMMENDED[name]), IMAGE_SIZE, f"built-in {RECOMMENDED[name]}"


def synthetic_batch(b: int, r: int, size: int, device, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    joints = torch.zeros(b, len(EXTENDED_PARENTS), 3)
    for j, p in enumerate(EXTENDED_PARENTS):
        if p >= 0:
            joints[:, j] = joints[:, p] + 0.3 * normalize(torch.randn(b, 3, generator=g))
    frames = make_transform(axis_angle_to_matrix(torch.randn(b, NUM_JOINTS, 3, generator=g)), joints[:, :NUM_JOINTS])
    f = 1.5 * size
    batch = {
        "image": torch.rand(b, 3, size, size, generator=g),
        "K": intrinsics(f, f, (size - 1) / 2, (size - 1) / 2).float().expand(b, 3, 3).contiguous(),
        "norm_to_cam": make_transform(0.2 * axis_angle_to_matrix(0.5 * torch.randn(b, 3, generator=g)),
                                      torch.tensor([0.0, 0.0, 0.6]).expand(b, 3)),
        "joints_n": joints,
        "joint_frames_n": frames,
        "rays_o": torch.randn(b, r, 3, generator=g),
        "rays_d": normalize(torch.randn(b, r, 3, generator=g)),
    }
    return {k: v.to(device) for k, v in batch.items()}


def timed(fn, trials: int, sync=lambda: None) -> float:
    fn()  # warm-up (twice: the first call also pays one-off allocator / kernel set-up)
    fn()
    sync()
    times = []
    for _ in range(trials):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=20000, help="rays per image")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--builtin", action="store_true", help="ignore configs/*.yaml, use the recommended values")
    ap.add_argument("--configs", nargs="+", default=["cpu", "paper"], choices=sorted(RECOMMENDED))
    ap.add_argument("--no-cpu", action="store_true", help="skip the CPU timings (GPU only)")
    args = ap.parse_args()

    print(f"machine: {platform.platform()}; {platform.processor() or platform.machine()}; "
          f"{os.cpu_count()} CPUs; torch {torch.__version__} with {torch.get_num_threads()} threads")
    cuda = torch.cuda.is_available()
    if cuda:
        print(f"cuda: {torch.cuda.get_device_name(0)}")
    for name in args.configs:
        mcfg, size, source = model_config(name, args.builtin)
        model = build_model(mcfg).eval()
        print(f"\n[{name}] {source}: {count_parameters(model) / 1e6:.2f}M parameters, image {size}x{size}, "
              f"{args.rays} rays/image")
        if not args.no_cpu:
            with torch.no_grad():
                b1 = synthetic_batch(1, args.rays, size, "cpu")
                t_enc = timed(lambda: model.encode_image(b1), args.trials)
                print(f"  cpu float32 encode (batch 1): {t_enc * 1e3:.1f} ms")
                for b in (1, 2):
                    batch = synthetic_batch(b, args.rays, size, "cpu")
                    pyr = model.encode_image(batch)
                    t = timed(lambda: model.query(pyr, batch), args.trials)
                    print(f"  cpu float32 query batch {b}: {b * args.rays / t:,.0f} rays/s ({t:.2f} s)")
        if cuda:
            gm = model.to("cuda")
            sync = torch.cuda.synchronize
            with torch.no_grad(), torch.autocast("cuda", dtype=torch.float16):
                for b in (1, 8):
                    batch = synthetic_batch(b, args.rays, size, "cuda")
                    pyr = gm.encode_image(batch)
                    t_q = timed(lambda: gm.query(pyr, batch), max(args.trials, 5), sync)
                    t = timed(lambda: gm(batch), max(args.trials, 5), sync)
                    print(f"  cuda amp batch {b}: {b / t:,.1f} images/s (encode + {args.rays} rays each); "
                          f"query alone {b * args.rays / t_q:,.0f} rays/s")
            model.to("cpu")


if __name__ == "__main__":
    main()
