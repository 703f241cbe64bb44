"""Seconds of the DDF query part of image-to-mesh: a checkpoint's encoder on one image,
then --rays rays from the domain sphere inward in chunks of --chunk (as reconstruction
queries them); optionally beside an older checkout, one pass of each in turn.

    .venv/bin/python bench/ddf_query.py --data DIR [--checkpoint core/ddfho/models/default.pt]
        [--rays 262144] [--chunk 32768] [--reference OLD/core] [--threads N]

Each figure is the median of --repeat passes after a warm-up; the sum of the predicted
distances is printed so both codes can be seen to give the same answer.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads OpenMP (docs/BENCHMARKS.md)

ROOT = Path(__file__).resolve().parents[1]


def _worker(args) -> None:
    import torch

    from ddfho.checkpoint import config_of, load_model, read_checkpoint
    from ddfho.data.factory import build_dataset

    if args.threads:
        torch.set_num_threads(args.threads)
    model = load_model(args.checkpoint)[0].float().eval()
    cfg = config_of(read_checkpoint(args.checkpoint))
    item = build_dataset(args.data, "train", cfg, train=False)[0]
    batch = {k: v[None] for k, v in item.items()}
    gen = torch.Generator().manual_seed(0)
    o = torch.randn(args.rays, 3, generator=gen)
    o = o / o.norm(dim=-1, keepdim=True)
    d = -o + 0.3 * torch.randn(args.rays, 3, generator=gen)
    d = d / d.norm(dim=-1, keepdim=True)

    def one_pass() -> dict:
        with torch.no_grad():
            t0 = time.perf_counter()
            pyramid = model.encode_image(batch)
            dist = [model.query(pyramid, batch, o[None, s:s + args.chunk], d[None, s:s + args.chunk])["dist"]
                    for s in range(0, args.rays, args.chunk)]
            return {"s": time.perf_counter() - t0, "sum": float(torch.cat(dist, 1).double().sum())}

    one_pass()
    print(json.dumps({"ready": True, "threads": torch.get_num_threads()}), flush=True)
    for line in sys.stdin:
        if line.strip() != "go":
            break
        print(json.dumps(one_pass()), flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--checkpoint", default=str(ROOT / "core" / "ddfho" / "models" / "default.pt"))
    p.add_argument("--rays", type=int, default=262144)
    p.add_argument("--chunk", type=int, default=32768)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--reference", type=Path, help="the core/ folder of another ddfho checkout to time beside this one")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        _worker(args)
        return
    versions = {"this": ROOT / "core"}
    if args.reference is not None:
        versions["reference"] = args.reference.resolve()
    print(f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; {args.checkpoint}, {args.rays} rays "
          f"in chunks of {args.chunk}")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--data", str(Path(args.data).resolve()),
           "--checkpoint", str(Path(args.checkpoint).resolve()), "--rays", str(args.rays), "--chunk", str(args.chunk),
           "--threads", str(args.threads)]
    procs = {name: subprocess.Popen(cmd, env={**os.environ, "PYTHONPATH": str(core)}, stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, text=True) for name, core in versions.items()}
    info = {name: json.loads(proc.stdout.readline()) for name, proc in procs.items()}
    runs = {name: [] for name in procs}
    for _ in range(args.repeat):
        for name, proc in procs.items():
            proc.stdin.write("go\n")
            proc.stdin.flush()
            runs[name].append(json.loads(proc.stdout.readline()))
    for proc in procs.values():
        proc.stdin.close()
        proc.wait()
    med = {name: statistics.median(r["s"] for r in rs) for name, rs in runs.items()}
    for name, rs in runs.items():
        print(f"[{name}] {info[name]['threads']} threads: encoder + queries {med[name]:.2f} s; "
              f"sum of distances {rs[0]['sum']:.4f}")
    if "reference" in med:
        print(f"{med['reference'] / med['this']:.2f}x faster")
    print(f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
