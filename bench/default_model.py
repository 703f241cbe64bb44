"""The default model's whole recipe, resumable: render the dataset, train DDF-HO and
the SDF baseline on the same data with the same budget, evaluate both (and DDF-HO
under hand-pose noise), compare, and export DDF-HO as the shipped default model.

    .venv/bin/python bench/default_model.py [--steps 1400] [--quality draft] [--only STAGE ...]

Every stage is a ddfho command that resumes when rerun, so running this again (in a
later session) goes on where the last run stopped; finished stages are skipped.  The
commands are printed as they run and recorded in RUNS/recipe.json for
docs/BENCHMARKS.md.  Stages: data, train-ddf, train-sdf, eval-ddf, eval-sdf,
eval-noise, compare, export, examples.  The two trainings run side by side, one torch
thread each, and so do the two evaluations; a longer --steps resumes both trainings
(the learning rate is constant).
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
DDFHO = [str(Path(sys.executable).parent / "ddfho")]
STAGES = ("data", "train-ddf", "train-sdf", "eval-ddf", "eval-sdf", "eval-noise", "compare", "export", "examples")
#: One shipped example per category: the first test-split sample whose object is at
#: least 80 % visible (a rule, so the examples are not picked by how well they come out).
EXAMPLE_CATEGORIES = ("bottle", "can", "camera", "knife")


def export_examples(data: Path) -> list[str]:
    from ddfho.data.sample_format import read_json, read_split, sample_name
    from ddfho.examples import EXAMPLES_DIR, export_example, list_examples

    made = []
    for category in EXAMPLE_CATEGORIES:
        if category in list_examples():
            continue
        for index in read_split(data, "test"):
            meta = read_json(data / "samples" / sample_name(index) / "meta.json")
            if meta["object"]["category"] == category and meta["visible_object_ratio"] >= 0.8:
                export_example(data, index, category, EXAMPLES_DIR)
                made.append(f"{category}: sample {index}")
                break
    return made


def _run(cmd: list[str], log: dict, stage: str) -> None:
    _run_together([(cmd, stage)], log)


def _run_together(jobs: list[tuple[list[str], str]], log: dict) -> None:
    """Run the commands side by side, one torch thread each when there are several (two
    single-threaded jobs use 2 cores better than one job on two threads), and wait."""
    env = dict(os.environ, **({"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"} if len(jobs) > 1 else {}))
    started = []
    for cmd, stage in jobs:
        text = " ".join(shlex.quote(c) for c in cmd)
        print(f"\n[{stage}] {text}", flush=True)
        started.append((subprocess.Popen(cmd, cwd=ROOT, env=env), text, stage, time.monotonic()))
    failed = []
    for proc, text, stage, t0 in started:
        if proc.wait() != 0:
            failed.append(stage)
        log.setdefault(stage, []).append({"command": text, "seconds": round(time.monotonic() - t0, 1),
                                          "threads": env.get("OMP_NUM_THREADS", "all"), "exit": proc.returncode})
    if failed:
        raise SystemExit(f"stage {', '.join(failed)} failed")


def _steps_done(run: Path) -> int:
    ck = run / "checkpoints" / "last.pt"
    if not ck.is_file():
        return 0
    from ddfho.checkpoint import read_checkpoint

    return int(read_checkpoint(ck)["step"])


def _eval_dir(run: Path, name: str = "eval-test") -> Path:
    """Report folder of an evaluation of the run's current last.pt: named by its step, so
    a run trained further (a larger --steps) is evaluated again, never reported stale."""
    return run / f"{name}-step{_steps_done(run)}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data/synth4k")
    p.add_argument("--num", type=int, default=4400, help="samples (10 %% land in the test split)")
    p.add_argument("--runs", default="runs")
    p.add_argument("--machine", default="2-core CPU VM, no GPU", help="recorded in the exported model")
    p.add_argument("--steps", type=int, default=1400, help="training steps of each method (the same budget)")
    p.add_argument("--quality", default="draft", help="evaluation quality")
    p.add_argument("--noise-limit", type=int, default=100, help="test samples of each pose-noise evaluation")
    p.add_argument("--only", nargs="+", choices=STAGES, help="run only these stages")
    args = p.parse_args(argv)
    data, runs = ROOT / args.data, ROOT / args.runs
    runs.mkdir(parents=True, exist_ok=True)
    record = runs / "recipe.json"
    log: dict = {}  # this run's entries, merged into the record at the end (another stage may run beside it)
    stages = args.only or STAGES
    cfg = str(ROOT / "configs" / "cpu.yaml")
    methods = {"ddf": [], "sdf": ["--set", "model.kind=sdf"]}
    try:
        if "data" in stages:
            _run([*DDFHO, "synth", "--out", str(data), "--num", str(args.num), "--seed", "0", "--workers", "2",
                  "--quiet"], log, "data")
        trains = []
        for kind, extra in methods.items():
            run, done = runs / f"cpu-{kind}", _steps_done(runs / f"cpu-{kind}")
            if f"train-{kind}" in stages and done < args.steps:
                trains.append(([*DDFHO, "train", "--config", cfg, *extra, "--data", str(data), "--out", str(run),
                                "--max-steps", str(args.steps), "--quiet", *(["--resume"] if done else [])],
                               f"train-{kind}"))
        if trains:
            _run_together(trains, log)
        evals = []  # named after the checkpoints the trainings just left
        for kind in methods:
            run = runs / f"cpu-{kind}"
            out = _eval_dir(run)
            if f"eval-{kind}" in stages and not (out / "report.json").is_file():
                evals.append(([*DDFHO, "evaluate", "--checkpoint", str(run / "checkpoints" / "last.pt"), "--data",
                               str(data), "--split", "test", "--quality", args.quality, "--out", str(out), "--quiet"],
                              f"eval-{kind}"))
        if evals:
            _run_together(evals, log)
        ddf = runs / "cpu-ddf"
        if "eval-noise" in stages:
            noisy = []
            for sigma in ("0.1", "0.5"):
                out = _eval_dir(ddf, f"eval-test-noise{sigma}")
                if not (out / "report.json").is_file():
                    noisy.append(([*DDFHO, "evaluate", "--checkpoint", str(ddf / "checkpoints" / "last.pt"), "--data",
                                   str(data), "--split", "test", "--quality", args.quality, "--pose-noise", sigma,
                                   "--limit", str(args.noise_limit), "--out", str(out), "--quiet"], "eval-noise"))
            if noisy:
                _run_together(noisy, log)
        if "compare" in stages:
            ddf_eval = _eval_dir(ddf)
            _run([sys.executable, str(ROOT / "bench" / "compare.py"),
                  "--report", f"DDF-HO points={ddf_eval}#DDF-HO (DDF points)", "--report", f"DDF-HO mesh={ddf_eval}",
                  "--report", f"SDF baseline={_eval_dir(runs / 'cpu-sdf')}", "--markdown", str(runs / "compare.md"),
                  "-o", str(ROOT / "docs" / "images" / "ddf_vs_sdf.png")], log, "compare")
        if "export" in stages:
            steps = _steps_done(ddf)
            _run([*DDFHO, "model", "export", "--checkpoint", str(ddf / "checkpoints" / "last.pt"), "-o",
                  str(ROOT / "core" / "ddfho" / "models" / "default.pt"),
                  "--info", f"command=ddfho train --config configs/cpu.yaml --data {args.data} --out runs/cpu-ddf "
                            f"--max-steps {steps}",
                  "--info", f"data=ddfho synth --out {args.data} --num {args.num} --seed 0",
                  "--info", f"recipe=bench/default_model.py --steps {steps}",
                  "--info", f"machine={args.machine}"], log, "export")
        if "examples" in stages:
            log.setdefault("examples", []).extend(export_examples(data))
    finally:
        merged = json.loads(record.read_text()) if record.is_file() else {}
        for stage, entries in log.items():
            merged.setdefault(stage, []).extend(entries)
        from ddfho.io_utils import atomic_path

        with atomic_path(record) as tmp:
            tmp.write_text(json.dumps(merged, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
