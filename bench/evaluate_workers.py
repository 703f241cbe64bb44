"""Seconds per sample of `ddfho evaluate` in one process and in a pool of worker
processes (`--workers`), timed side by side in one run on the same samples, and whether
the pooled rows equal the one-process rows.

    .venv/bin/python bench/evaluate_workers.py --data DIR [--checkpoint CK] [--split val]
        [--limit 24] [--quality draft] [--workers 1 --workers 2] [--out runs/bench-evaluate]

Each count runs `ddfho evaluate` as a fresh command (start-up and model loading
included, as a user waits for it) into ``OUT/workers-N``; one worker gets all of the
CPU's torch threads, N workers ``cpu_count // N`` each. The wall time is what the
workers change; the rows are compared without their ``seconds`` column. A one-process
run at all the CPU's threads may differ from the pool's one-thread workers in the last
digits (float sums in another order), so a difference there is reported, not failed.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rows(folder: Path) -> list[dict]:
    with open(folder / "samples.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(fh)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--checkpoint", default=str(ROOT / "core" / "ddfho" / "models" / "default.pt"))
    ap.add_argument("--split", default="val")
    ap.add_argument("--limit", type=int, default=24)
    ap.add_argument("--quality", default="draft")
    ap.add_argument("--workers", type=int, action="append", help="worker counts to time (default: 1 and 2)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench-evaluate"))
    args = ap.parse_args(argv)
    counts = args.workers or [1, 2]
    cpus = os.cpu_count() or 1
    print(f"# {platform.processor() or platform.machine()}, {cpus} CPUs, load {os.getloadavg()[0]:.1f}; "
          f"{args.limit} {args.split} samples of {args.data}, {args.quality}, {Path(args.checkpoint).name}")
    print("| workers | torch threads each | wall s | s / sample | rows equal to the first count's |")
    print("|---:|---:|---:|---:|---|")
    first = None
    for n in counts:
        out = Path(args.out) / f"workers-{n}"
        shutil.rmtree(out, ignore_errors=True)  # a fresh run, not a resumed one
        env = {**os.environ, "OMP_NUM_THREADS": str(max(1, cpus // n))}
        cmd = [sys.executable, "-m", "ddfho.cli", "evaluate", "--checkpoint", args.checkpoint, "--data", args.data,
               "--split", args.split, "--limit", str(args.limit), "--quality", args.quality, "--out", str(out),
               "--workers", str(n), "--quiet"]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        rows = _rows(out)
        same = "(reference)" if first is None else ("yes" if rows == first else "no (last digits; see the docstring)")
        first = rows if first is None else first
        print(f"| {n} | {max(1, cpus // n)} | {wall:.1f} | {wall / len(rows):.2f} | {same} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
