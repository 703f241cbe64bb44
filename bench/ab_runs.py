"""Short A/B trainings at an equal budget, scored on the val split (issues 12 and 17).

    .venv/bin/python bench/ab_runs.py --data DIR --steps 700 [--variants NAME ...] [--val 48]
    .venv/bin/python bench/ab_runs.py --snapshot SRC --below K --data DIR   # then: ddfho rays DIR

``--snapshot`` makes ``DIR`` a fixed view of the samples ``0..K-1`` a dataset ``SRC``
has finished (symbolic links to its sample folders and objects, its ``dataset.json``,
split files of those samples), so A/B runs can start while ``SRC`` is still being
rendered; ``ddfho rays DIR`` then writes the added ray kinds into ``SRC``'s samples.

Each variant is ``configs/cpu.yaml`` plus the overrides in :data:`VARIANTS`. They train
``--parallel`` at a time side by side (default 2), one torch thread each, for the same number of steps (so an
equal budget in samples seen; each run's wall time is recorded too), with a weight
average (EMA, decay 0.995) riding along in every run. Then the run's last raw weights
and its weight average are each calibrated (``ddfho calibrate``) on the first ``--val``
val samples at draft quality, which scores the DDF points at every candidate
visibility threshold. The table (``RUNS/table.md``, also printed) gives, at the best
threshold and at reconstruction's 0.8: points F@5mm, F@10mm, precision@5mm and the
false-to-true hit ratio within 1 cm of the surface.

Everything resumes: a run with its steps done is not trained again, a finished
calibration is not repeated (``ddfho train --resume`` and ``ddfho calibrate``'s work
folder). The data folder must not change between the runs of one table.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DDFHO = str(Path(sys.executable).parent / "ddfho")
NEAR_MISS = ("data.ray_mix={uniform: 0.05, aimed: 0.1, tangent: 0.15, sphere_aimed: 0.15, "
             "near_miss: 0.2, offset_aimed: 0.15, test_like: 0.2}")
COSINE = ["train.lr_schedule=cosine", "train.warmup_steps=100", "train.lr_final=0.05"]
#: name -> (what it tests, overrides of configs/cpu.yaml)
VARIANTS = {
    "shipped": ("the shipped default's recipe: original rays (kinds a-d), fixed RFA segment, constant lr",
                ["model.rfa_segment=fixed"]),
    "near-miss": ("+ the near-miss / test-like ray mix (NEAR_MISS_MIX)", ["model.rfa_segment=fixed", NEAR_MISS]),
    "near-miss-chord": ("+ RFA on the ray's chord, clipped to the crop", ["model.rfa_segment=chord", NEAR_MISS]),
    "cosine": ("+ warm-up 100 steps, cosine decay to 5 % of lr",
               ["model.rfa_segment=chord", NEAR_MISS, *COSINE]),
    "cosine-w50": ("+ warm-up 50 steps, cosine decay to 5 % of lr (for runs of about 1,000 steps)",
                   ["model.rfa_segment=chord", NEAR_MISS, "train.lr_schedule=cosine", "train.warmup_steps=50",
                    "train.lr_final=0.05"]),
    "chord-16x512": ("near-miss-chord with 16 objects x 512 rays (+128 pairs) per step instead of 8 x 1024 (+256)",
                     ["model.rfa_segment=chord", NEAR_MISS, "train.batch_size=16", "data.rays_per_object=512",
                      "data.sym_pairs_per_object=128"]),
    "cosine-16x512": ("+ 16 objects x 512 rays (+128 pairs) per step instead of 8 x 1024 (+256)",
                      ["model.rfa_segment=chord", NEAR_MISS, *COSINE, "train.batch_size=16",
                       "data.rays_per_object=512", "data.sym_pairs_per_object=128"]),
}
#: decay 0.995 (a window of about 200 steps): at 0.999 a 700-step run's average would still
#: hold half of the random initial weights (0.999 ** 700 = 0.50; 0.995 ** 700 = 0.03).
#: Validation every 400 steps (and at the end) whatever --steps is, so a constant-rate run can be
#: resumed to a larger --steps with the same config.
COMMON = ["train.ema_decay=0.995", "train.num_workers=0", "train.validate_every=400", "train.val_samples=16"]


def steps_done(run: Path) -> int:
    ck = run / "checkpoints" / "last.pt"
    if not ck.is_file():
        return 0
    from ddfho.checkpoint import read_checkpoint

    return int(read_checkpoint(ck)["step"])


def train_side_by_side(names: list[str], args, log: dict) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    jobs = []
    for name in names:
        run = args.out / name
        done = steps_done(run)
        if done >= args.steps:
            continue
        sets = [*VARIANTS[name][1], *COMMON]
        cmd = [DDFHO, "train", "--config", str(ROOT / "configs" / "cpu.yaml"), "--data", str(args.data),
               "--out", str(run), "--max-steps", str(args.steps), "--quiet", *(["--resume"] if done else [])]
        for s in sets:
            cmd += ["--set", s]
        print("[train]", " ".join(shlex.quote(c) for c in cmd), flush=True)
        jobs.append((name, subprocess.Popen(cmd, cwd=ROOT, env=env), time.monotonic(), done))
    for name, proc, t0, done in jobs:
        if proc.wait() != 0:
            raise SystemExit(f"training {name} failed")
        entry = log.setdefault(name, {})
        entry["train_seconds"] = entry.get("train_seconds", 0.0) + round(time.monotonic() - t0, 1)
        entry["steps_this_sitting"] = args.steps - done


def ema_checkpoint(run: Path) -> Path:
    """``last.pt`` with the weight average as its model (``ema.pt`` beside it)."""
    from ddfho.checkpoint import weight_average_checkpoint

    src, dst = run / "checkpoints" / "last.pt", run / "checkpoints" / "ema.pt"
    if dst.is_file() and dst.stat().st_mtime >= src.stat().st_mtime:
        return dst
    return weight_average_checkpoint(src, dst)


def calibrate_side_by_side(todo: list[tuple[str, Path, Path]], args) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    procs = []
    for label, ckpt, out in todo:
        if out.is_file():
            continue
        cmd = [DDFHO, "calibrate", "--checkpoint", str(ckpt), "--data", str(args.data), "--split", "val",
               "--limit", str(args.val), "--quality", "draft", "-o", str(out), "--work", str(out.parent / f"work-{out.stem}"),
               "--quiet"]
        print("[calibrate]", label, flush=True)
        procs.append((label, subprocess.Popen(cmd, cwd=ROOT, env=env)))
        if len(procs) == args.parallel:
            for lb, p in procs:
                if p.wait() != 0:
                    raise SystemExit(f"calibrating {lb} failed")
            procs = []
    for lb, p in procs:
        if p.wait() != 0:
            raise SystemExit(f"calibrating {lb} failed")


def scores(ckpt: Path) -> dict:
    from ddfho.checkpoint import read_checkpoint

    cal = read_checkpoint(ckpt)["extra"]["calibration"]
    table = cal["tables"]["draft"]
    best = str(cal["visibility_threshold"]["draft"])
    key = next(k for k in table if abs(float(k) - float(best)) < 1e-9)
    at08 = next(k for k in table if abs(float(k) - 0.8) < 1e-9)
    return {"threshold": float(best), "best": table[key], "at_0.8": table[at08], "samples": cal["samples"]}


def snapshot(src: Path, dst: Path, below: int) -> dict[str, int]:
    """``dst``: the finished samples ``< below`` of the synthetic dataset ``src`` (links)."""
    import shutil

    from ddfho.data.sample_format import finished_samples, sample_name, write_splits
    from ddfho.synth.runner import split_of_sample
    from ddfho.synth.settings import load_settings

    src, dst = src.resolve(), dst.resolve()
    if (dst / "samples").exists():
        raise SystemExit(f"{dst} exists; a snapshot is made once (delete it to make another)")
    split = split_of_sample(load_settings(src))
    ids = sorted(k for k in finished_samples(src) if k < below)
    (dst / "samples").mkdir(parents=True)
    shutil.copy2(src / "dataset.json", dst / "dataset.json")
    (dst / "objects").symlink_to(src / "objects", target_is_directory=True)
    for k in ids:
        (dst / "samples" / sample_name(k)).symlink_to(src / "samples" / sample_name(k), target_is_directory=True)
    split_of = {k: split(k) for k in ids}
    write_splits(dst, split_of)
    return {s: sum(1 for v in split_of.values() if v == s) for s in ("train", "val", "test")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "ab")
    p.add_argument("--steps", type=int, default=700)
    p.add_argument("--val", type=int, default=48, help="val samples scored")
    p.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    p.add_argument("--ema-for", nargs="+", choices=list(VARIANTS), help="score the weight average of these runs only")
    p.add_argument("--parallel", type=int, default=2, help="runs (and calibrations) side by side, one thread each")
    p.add_argument("--snapshot", type=Path, metavar="SRC", help="make --data a view of SRC's samples < --below")
    p.add_argument("--below", type=int)
    args = p.parse_args(argv)
    if args.snapshot:
        if args.below is None:
            raise SystemExit("--snapshot needs --below K")
        print(snapshot(args.snapshot, args.data, args.below))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    record_path = args.out / "record.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else {}
    names = list(args.variants)
    for i in range(0, len(names), args.parallel):
        train_side_by_side(names[i:i + args.parallel], args, record)
        record_path.write_text(json.dumps(record, indent=1))
    todo = []
    for name in names:
        run = args.out / name
        todo.append((f"{name}/raw", run / "checkpoints" / "last.pt", run / f"calibrated-raw-step{args.steps}.pt"))
        if args.ema_for is None or name in args.ema_for:
            todo.append((f"{name}/ema", ema_checkpoint(run), run / f"calibrated-ema-step{args.steps}.pt"))
    calibrate_side_by_side(todo, args)
    lines = [f"A/B at {args.steps} steps, `{args.data}`, val first {args.val} samples, draft; "
             "points F@5mm / F@10mm / precision@5mm / false-per-true within 1 cm", "",
             "| variant | weights | train s (sittings) | best thr | F@5 | F@10 | P@5 | false/true | F@5 at 0.8 | P@5 at 0.8 | false/true at 0.8 |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, _, out in todo:
        name, weights = label.split("/")
        s = scores(out)
        b, z = s["best"], s["at_0.8"]
        from ddfho.train import training_time

        wall, sittings = training_time(args.out / name / "metrics.csv", until_step=args.steps)
        lines.append(f"| {name} | {weights} | {wall:.0f} ({sittings}) | {s['threshold']:.2f} | "
                     f"{b['f@5mm']:.3f} | {b['f@10mm']:.3f} | {b['precision@5mm']:.3f} | {b['false_per_true_1cm']:.2f} | "
                     f"{z['f@5mm']:.3f} | {z['precision@5mm']:.3f} | {z['false_per_true_1cm']:.2f} |")
        record.setdefault(name, {})[weights] = s
    record_path.write_text(json.dumps(record, indent=1))
    text = "\n".join(lines) + "\n"
    (args.out / f"table-step{args.steps}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
