"""Seconds per training step of a config on this machine, split into the image
encoder, the ray queries (forward) and the backward pass, for several ray budgets.

    .venv/bin/python bench/train_step.py --data DIR [--config configs/cpu.yaml] [--rays 4096:512 1024:256]

DIR is any ddfho dataset with at least --batch training samples.  Each figure is the
median of --repeat steps after one warm-up step.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch


def step_times(cfg, data: str, batch_size: int, repeat: int) -> dict:
    from ddfho.data.factory import build_dataset
    from ddfho.model.factory import build_model

    ds = build_dataset(data, "train", cfg, train=True)
    items = [ds[i % len(ds)] for i in range(batch_size)]
    batch = {k: torch.stack([it[k] for it in items]) for k in items[0] if isinstance(items[0][k], torch.Tensor)}
    model = build_model(cfg.model)
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    times = {"encode": [], "forward": [], "backward": []}
    for rep in range(repeat + 1):
        t0 = time.perf_counter()
        model.encode_image(batch)
        t1 = time.perf_counter()
        pred, _ = model.forward_train(batch)  # encodes again: forward = this minus the encoder
        t2 = time.perf_counter()
        (pred["dist"].mean() + pred["vis_logit"].mean()).backward()
        t3 = time.perf_counter()
        opt.step()
        opt.zero_grad()
        if rep:
            times["encode"].append(t1 - t0)
            times["forward"].append(t2 - t1 - (t1 - t0))
            times["backward"].append(t3 - t2)
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    from ddfho.config import load_config

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--config", default="configs/cpu.yaml")
    p.add_argument("--rays", nargs="+", default=["4096:512", "1024:256"], metavar="RAYS:SYM_PAIRS")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    print(f"{os.cpu_count()} cores, {torch.get_num_threads()} torch threads, load {os.getloadavg()[0]:.1f}; "
          f"{args.config}, batch {args.batch}")
    for spec in args.rays:
        rays, sym = spec.split(":")
        cfg = load_config(args.config, [f"data.rays_per_object={rays}", f"data.sym_pairs_per_object={sym}"])
        cfg.train.batch_size = args.batch
        t = step_times(cfg, args.data, args.batch, args.repeat)
        total = sum(t.values())
        print(f"rays {rays} + {sym} mirrored pairs per object: encode {t['encode']:.2f} s, queries "
              f"{t['forward']:.2f} s, backward {t['backward']:.2f} s, step {total:.2f} s")


if __name__ == "__main__":
    main()
