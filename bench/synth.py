"""Seconds per finished synthetic sample (`ddfho synth`), with the time per stage.

    .venv/bin/python bench/synth.py [--num 8] [--resolution 256] [--samples 16] [--workers 1]

Renders into a fresh temporary folder and prints the wall time per sample plus the
median of each stage recorded in the samples' metadata.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from ddfho.synth.runner import run_synth
from ddfho.synth.settings import SynthSettings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=8)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        settings = SynthSettings(seed=args.seed, width=args.resolution, height=args.resolution, samples=args.samples)
        start = time.perf_counter()
        report = run_synth(Path(tmp), settings, args.num, workers=args.workers, progress=False)
        wall = time.perf_counter() - start
        stages: dict[str, list[float]] = {}
        for meta in Path(tmp).glob("samples/*/meta.json"):
            for k, v in json.loads(meta.read_text())["timings"].items():
                stages.setdefault(k, []).append(v)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"{len(report.made)} samples at {args.resolution}x{args.resolution}, {args.samples} Cycles samples, "
          f"{args.workers} worker(s); {len(report.failed)} failed")
    print(f"wall time {wall:.1f} s including start-up: {wall / max(1, len(report.made)):.2f} s per finished sample")
    print("median seconds per stage: " + ", ".join(f"{k} {statistics.median(v):.2f}" for k, v in sorted(stages.items())))


if __name__ == "__main__":
    main()
