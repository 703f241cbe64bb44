"""Forward-kinematics throughput of the hand model on the CPU.

Prints poses/s for joints + keypoints only (batch 4096, the figure the docs quote)
and for full mesh skinning (smaller batch: skinning 6K vertices is memory bound).

    .venv/bin/python bench/hand_fk.py [--batch 4096] [--repeats 20] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

from ddfho.hand import open_hand


def _rate(fn, batch: int, repeats: int, trials: int = 5) -> float:
    """Median over ``trials`` of poses/s, each trial ``repeats`` calls, after warm-up."""
    for _ in range(3):
        fn()
    rates = []
    for _ in range(trials):
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        rates.append(batch * repeats / (time.perf_counter() - start))
    return sorted(rates)[len(rates) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=4096)
    parser.add_argument("--mesh-batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    hand = open_hand(torch.float32)
    g = torch.Generator().manual_seed(0)

    def inputs(b):
        return torch.randn(b, 3, generator=g), 0.5 * torch.randn(b, 45, generator=g), torch.randn(b, 3, generator=g)

    go, pose, tr = inputs(args.batch)
    with torch.no_grad():
        joints = _rate(lambda: hand(go, pose, tr, vertices=False), args.batch, args.repeats)
        mgo, mpose, mtr = inputs(args.mesh_batch)
        mesh = _rate(lambda: hand(mgo, mpose, mtr), args.mesh_batch, max(3, args.repeats // 4))
    go.requires_grad_(True)
    pose.requires_grad_(True)

    def fwd_bwd():
        out = hand(go, pose, tr, vertices=False)
        out.keypoints.sum().backward()

    grad = _rate(fwd_bwd, args.batch, args.repeats)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"forward kinematics (16 joints + 21 keypoints), batch {args.batch}: {joints:,.0f} poses/s")
    print(f"forward + backward (keypoints), batch {args.batch}: {grad:,.0f} poses/s")
    print(f"skinned mesh ({len(hand.v_template)} vertices), batch {args.mesh_batch}: {mesh:,.0f} poses/s")


if __name__ == "__main__":
    main()
