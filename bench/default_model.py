"""The default model's whole recipe, resumable: render the dataset, train DDF-HO and
the SDF baseline on the same data with the same budget, evaluate both (and DDF-HO
under hand-pose noise), compare, and export DDF-HO as the shipped default model.

    .venv/bin/python bench/default_model.py [--steps 6000] [--quality draft] [--only STAGE ...]

Every stage is a ddfho command that resumes when rerun, so running this again (in a
later session) goes on where the last run stopped; finished stages are skipped.  The
commands are printed as they run and recorded in RUNS/recipe.json for
docs/BENCHMARKS.md.  Stages: data, train-ddf, train-sdf, eval-ddf, eval-sdf,
eval-noise, compare, export.
"""

from __future__ import annotations

import argparse
import json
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
    text = " ".join(shlex.quote(c) for c in cmd)
    print(f"\n[{stage}] {text}", flush=True)
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, cwd=ROOT)
    log.setdefault(stage, []).append({"command": text, "seconds": round(time.monotonic() - t0, 1)})


def _steps_done(run: Path) -> int:
    ck = run / "checkpoints" / "last.pt"
    if not ck.is_file():
        return 0
    from ddfho.checkpoint import read_checkpoint

    return int(read_checkpoint(ck)["step"])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data/synth4k")
    p.add_argument("--num", type=int, default=4400, help="samples (10 %% land in the test split)")
    p.add_argument("--runs", default="runs")
    p.add_argument("--steps", type=int, default=6000, help="training steps of each method (the same budget)")
    p.add_argument("--quality", default="draft", help="evaluation quality")
    p.add_argument("--only", nargs="+", choices=STAGES, help="run only these stages")
    args = p.parse_args(argv)
    data, runs = ROOT / args.data, ROOT / args.runs
    runs.mkdir(parents=True, exist_ok=True)
    record = runs / "recipe.json"
    log = json.loads(record.read_text()) if record.is_file() else {}
    stages = args.only or STAGES
    cfg = str(ROOT / "configs" / "cpu.yaml")
    methods = {"ddf": [], "sdf": ["--set", "model.kind=sdf"]}
    try:
        if "data" in stages:
            _run([*DDFHO, "synth", "--out", str(data), "--num", str(args.num), "--seed", "0", "--workers", "2",
                  "--quiet"], log, "data")
        for kind, extra in methods.items():
            run = runs / f"cpu-{kind}"
            if f"train-{kind}" in stages and _steps_done(run) < args.steps:
                _run([*DDFHO, "train", "--config", cfg, *extra, "--data", str(data), "--out", str(run),
                      "--max-steps", str(args.steps), "--quiet", *(["--resume"] if _steps_done(run) else [])],
                     log, f"train-{kind}")
            if f"eval-{kind}" in stages and not (run / "eval-test" / "report.json").is_file():
                _run([*DDFHO, "evaluate", "--checkpoint", str(run / "checkpoints" / "last.pt"), "--data", str(data),
                      "--split", "test", "--quality", args.quality, "--out", str(run / "eval-test"), "--quiet"],
                     log, f"eval-{kind}")
        ddf = runs / "cpu-ddf"
        if "eval-noise" in stages:
            for sigma in ("0.1", "0.5"):
                out = ddf / f"eval-test-noise{sigma}"
                if not (out / "report.json").is_file():
                    _run([*DDFHO, "evaluate", "--checkpoint", str(ddf / "checkpoints" / "last.pt"), "--data",
                          str(data), "--split", "test", "--quality", args.quality, "--pose-noise", sigma, "--out",
                          str(out), "--quiet"], log, "eval-noise")
        if "compare" in stages:
            _run([sys.executable, str(ROOT / "bench" / "compare.py"), "--report", f"DDF-HO={ddf / 'eval-test'}",
                  "--report", f"SDF baseline={runs / 'cpu-sdf' / 'eval-test'}", "-o",
                  str(ROOT / "docs" / "images" / "ddf_vs_sdf.png")], log, "compare")
        if "export" in stages:
            train_cmd = log.get("train-ddf", [{}])[0].get("command", "")
            _run([*DDFHO, "model", "export", "--checkpoint", str(ddf / "checkpoints" / "last.pt"), "-o",
                  str(ROOT / "core" / "ddfho" / "models" / "default.pt"), "--info", f"command={train_cmd}",
                  "--info", f"data=ddfho synth --num {args.num} --seed 0"], log, "export")
        if "examples" in stages:
            log.setdefault("examples", []).extend(export_examples(data))
    finally:
        record.write_text(json.dumps(log, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
