"""The default model's whole recipe, resumable: render the dataset (8,005 samples), add the training ray
kinds, train DDF-HO and the SDF baseline on the same data with the same budget,
calibrate DDF-HO's visibility threshold on val, evaluate both (and DDF-HO under
hand-pose noise), train and evaluate the ablations (and the pose-noise A/B: a model of
the ablations' budget trained with noise on its input pose), compare, and export DDF-HO as the
shipped default model only when it beats the shipped one on val by ``--export-margin``.

    .venv/bin/python bench/default_model.py [--samples 224000] [--quality draft] [--only STAGE ...]
    .venv/bin/python bench/default_model.py --status     # where each stage stands; starts nothing

Every stage is a ddfho command that resumes when rerun, so running this again (in a
later session) goes on where the last run stopped; finished stages are skipped. The
commands are printed as they run and recorded in RUNS/recipe.json for
docs/BENCHMARKS.md. Stages: data, rays, train-ddf, cool-ddf, train-sdf,
calibrate-shipped, calibrate, eval-ddf, eval-sdf, eval-noise, ablations, compare, export,
examples. Trainings run two side by side, one torch thread each, and so do evaluations
(``--side-by-side 1`` runs the calibrations, ablations and evaluations one at a time,
beside a training still going). DDF-HO is calibrated, evaluated and exported with its
raw weights or its weight average (configs/cpu.yaml keeps one), whichever scores higher
on val (points F@5mm at the calibrated threshold); the SDF baseline is evaluated with its
own raw weights or weight average, whichever meshes to the higher F@5mm on the same val
samples, so neither method gets a choice the other lacks. The learning rate of
configs/cpu.yaml is constant, so a larger ``--samples`` resumes both trainings.

The cool-ddf stage branches a cool-down off DDF-HO's last checkpoint (the
warmup-stable-decay recipe): ``--cool-steps`` more steps on the same data with the
learning rate falling linearly to 0, in its own run ``RUNS/cool-ddf-stepS`` (S the long
run's step), so the long run itself stays at its constant rate and resumes as before.
The cooled weights are a third export candidate beside the raw weights and the average.

When ``runs/`` was lost but ``data/`` is re-rendered (bit-identical), the DDF-HO run
starts again from the shipped model's weights (``ddfho train --init``) if that model
was exported by this recipe from the same data command; RUNS/recipe.json says so.

With ``--rendered-so-far`` the recipe trains while the dataset is still being rendered
(``ddfho synth --out DATA ...`` run beside it by hand): the data stage freezes a view
``DATA-v`` of the samples finished so far (:mod:`ddfho.synth.view`) instead of rendering,
and every later stage works on the view.  Rerun it to take in what was rendered since.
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
STAGES = ("data", "rays", "train-ddf", "cool-ddf", "train-sdf", "calibrate-shipped", "calibrate", "eval-ddf",
          "eval-sdf", "eval-noise", "ablations", "compare", "export", "examples")
SHIPPED = ROOT / "core" / "ddfho" / "models" / "default.pt"
#: The models of the shorter budget, trained in this order: the full one, the pose-noise A/B's
#: other arm (first, since photos give noisy poses), and the paper's ablations (its Table 4 rows).
ABLATIONS = {"full": [], "train-noise0.1": ["data.pose_noise=0.1"], "no-rfa": ["model.rfa=false"],
             "no-ihf": ["model.ihf=false"], "no-sym": ["loss.symmetry=false"]}
#: The pose-noise A/B at the ablations' budget: the full model against the one trained with
#: noise on its input pose, both evaluated under each noise level (the paper's Table 5 sigmas).
NOISE_AB = ("full", "train-noise0.1")
NOISE_SIGMAS = ("0.1", "0.5")
#: The cool-down branch's learning rate: warmed up again, then linearly to 0.
COOL_SETS = ("train.lr_schedule=linear", "train.warmup_steps=20", "train.lr_final=0")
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
    failed, stopped = [], []
    for proc, text, stage, t0 in started:
        if proc.wait() in (128 + 2, 128 + 15):  # ddfho train stopped by SIGINT / SIGTERM, last.pt written
            stopped.append(stage)
        elif proc.returncode != 0:
            failed.append(stage)
        log.setdefault(stage, []).append({"command": text, "seconds": round(time.monotonic() - t0, 1),
                                          "threads": env.get("OMP_NUM_THREADS", "all"), "exit": proc.returncode})
    problems = ([f"stage {', '.join(failed)} failed"] if failed else []) + \
        ([f"stage {', '.join(stopped)} stopped: rerun to resume"] if stopped else [])
    if problems:
        raise SystemExit("; ".join(problems))


def _steps_done(run: Path) -> int:
    ck = run / "checkpoints" / "last.pt"
    if not ck.is_file():
        return 0
    from ddfho.checkpoint import read_checkpoint

    return int(read_checkpoint(ck)["step"])


def _eval_dir(run: Path, name: str = "eval-test") -> Path:
    """Report folder of an evaluation of the run's current last.pt: named by its step, so
    a run trained further (a larger --samples) is evaluated again, never reported stale."""
    return run / f"{name}-step{_steps_done(run)}"


def _calibrated(run: Path, limit: int, weights: str = "raw") -> Path:
    """The run's last.pt (``weights`` "raw") or its weight average ("ema") with its threshold
    calibrated on ``limit`` val samples (written by the calibrate stage)."""
    return run / "checkpoints" / f"calibrated-{weights}-step{_steps_done(run)}-val{limit}.pt"  # beside last.pt: export reads metrics.csv


def _shipped_calibrated(runs: Path, data: Path, limit: int) -> Path:
    """The shipped model calibrated on the first ``limit`` val samples of ``data``: named by the
    shipped file's content and by those samples, so it is calibrated once per model and view, and
    can be calibrated while a training runs (stage calibrate-shipped). An export, or a view refrozen
    with other samples first, needs a calibration of its own."""
    import hashlib

    from ddfho.data.sample_format import read_split

    model = hashlib.sha256(SHIPPED.read_bytes()).hexdigest()[:10]
    samples = hashlib.sha256(" ".join(map(str, read_split(data, "val")[:limit])).encode()).hexdigest()[:10]
    return runs / f"shipped-calibrated-{model}-{samples}-val{limit}.pt"


def _ema_checkpoint(run: Path) -> Path | None:
    """last.pt with the weight average as its model (None when the run keeps none)."""
    from ddfho.checkpoint import weight_average_checkpoint

    dst = run / "checkpoints" / f"ema-step{_steps_done(run)}.pt"
    return dst if dst.is_file() else weight_average_checkpoint(run / "checkpoints" / "last.pt", dst)


def _cool_run(run: Path) -> Path:
    """The cool-down branch of the run's current last.pt (named by its step)."""
    return run.parent / f"cool-{run.name.removeprefix('long-')}-step{_steps_done(run)}"


def _cooled(run: Path, limit: int) -> Path:
    """The cool-down branch's last.pt with its threshold calibrated on ``limit`` val samples (in
    the branch's own checkpoints folder, so the export records the branch's training time from
    its metrics.csv)."""
    return _cool_run(run) / "checkpoints" / f"calibrated-cool-val{limit}.pt"


def _cooldown_info(run: Path, chosen: Path, limit: int) -> list[str]:
    """``model export --info`` arguments recording a cool-down branch (none for the run's own weights):
    what it did, and the training time of the long run up to the branch point plus the branch's."""
    if chosen != _cooled(run, limit):
        return []
    from ddfho.train import training_time

    step, cool = _steps_done(run), _cool_run(run)
    main_s, main_n = training_time(run / "metrics.csv", until_step=step)
    cool_s, cool_n = training_time(cool / "metrics.csv")
    return ["--info", f"cooldown={_steps_done(cool)} steps from {run.relative_to(ROOT)} step {step} (--init), "
                      f"{' '.join(COOL_SETS)} ({cool.relative_to(ROOT)})",
            "--info", f"train_seconds={main_s + cool_s:.1f}", "--info", f"train_sittings={main_n + cool_n}"]


def _chosen(run: Path, limit: int) -> Path:
    """The run's calibrated raw, weight-average or cooled-down checkpoint, whichever scores higher on val."""
    found = [c for c in (_calibrated(run, limit, "raw"), _calibrated(run, limit, "ema"), _cooled(run, limit))
             if c.is_file()]
    if not found:
        raise SystemExit(f"{run} has no checkpoint calibrated on {limit} val samples; run the calibrate stage first")
    return max(found, key=_val_f5)


def _sdf_chosen(run: Path, data: Path, limit: int, quality: str, log: dict, k: int) -> Path:
    """The SDF run's last.pt or its weight average, whichever meshes to the higher F@5mm on the
    first ``limit`` val samples (DDF-HO's candidates are chosen on the same samples); the
    candidates are evaluated on val first where that is not done yet, ``k`` at a time."""
    found = {w: c for w, c in (("raw", run / "checkpoints" / "last.pt"), ("ema", _ema_checkpoint(run)))
             if c is not None}
    outs = {w: _eval_dir(run, f"eval-val{limit}-{w}") for w in found}
    jobs = [(_evaluate_cmd(c, data, outs[w], quality, limit, split="val"), f"eval-sdf-val-{w}")
            for w, c in found.items() if not (outs[w] / "report.json").is_file()]
    for i in range(0, len(jobs), k):
        _run_together(jobs[i:i + k], log)
    f5 = {w: json.loads((outs[w] / "report.json").read_text())["summary"]["overall"]["f@5mm"] for w in found}
    print(f"[eval-sdf] val mesh F@5mm on {limit} samples: " + ", ".join(f"{w} {v:.3f}" for w, v in f5.items()), flush=True)
    return found[max(f5, key=f5.get)]


def _calibrated_indices(checkpoint: Path) -> list[int] | None:
    """The val samples a calibrated checkpoint was scored on (None for calibrations older than the record)."""
    from ddfho.checkpoint import read_checkpoint

    return read_checkpoint(checkpoint)["extra"]["calibration"].get("indices")


def _at_threshold(by_threshold: dict, threshold: float) -> dict:
    """The entry of a table keyed by visibility threshold (keys are JSON strings) at ``threshold``."""
    return next(v for k, v in by_threshold.items() if abs(float(k) - float(threshold)) < 1e-9)


def _val_f5(checkpoint: Path) -> float:
    """Mean points F@5mm on val at the checkpoint's calibrated draft threshold."""
    from ddfho.checkpoint import read_checkpoint

    cal = read_checkpoint(checkpoint)["extra"]["calibration"]
    return float(_at_threshold(cal["tables"]["draft"], cal["visibility_threshold"]["draft"])["f@5mm"])


def _val_rows(checkpoint: Path) -> list[dict]:
    """Per-sample val scores of a calibrated checkpoint at its calibrated draft threshold, from
    its calibration's work folder (rows as :func:`ddfho.metrics.paired.paired_differences` takes)."""
    from ddfho.checkpoint import read_checkpoint

    cal = read_checkpoint(checkpoint)["extra"]["calibration"]
    t = float(cal["visibility_threshold"]["draft"])
    lines = (checkpoint.parent / f"work-{checkpoint.stem}" / "rows.partial.jsonl").read_text().splitlines()
    rows = [json.loads(x) for x in lines[1:1 + int(cal["samples"])]]  # the first line is the signature
    out = []
    for r in rows:
        scores = _at_threshold(r["draft"], t)
        out.append({"index": r["index"], "category": r["category"], "f@5mm": scores["f@5mm"],
                    "f@10mm": scores["f@10mm"]})
    return out


def _calibrate_cmd(ckpt: Path, data: Path, out: Path, limit: int) -> list[str]:
    return [*DDFHO, "calibrate", "--checkpoint", str(ckpt), "--data", str(data), "--split", "val", "--limit",
            str(limit), "--quality", "draft", "-o", str(out), "--work", str(out.parent / f"work-{out.stem}"), "--quiet"]


def _evaluate_cmd(ckpt: Path, data: Path, out: Path, quality: str, limit: int | None = None,
                  pose_noise: str | None = None, split: str = "test") -> list[str]:
    """``ddfho evaluate`` of ``ckpt`` on the ``split`` of ``data`` into ``out`` (the first
    ``limit`` samples, the true hand pose perturbed by ``pose_noise`` radians when given)."""
    return [*DDFHO, "evaluate", "--checkpoint", str(ckpt), "--data", str(data), "--split", split, "--quality",
            quality, *(["--limit", str(limit)] if limit else []), *(["--pose-noise", pose_noise] if pose_noise else []),
            "--out", str(out), "--quiet"]


def _without_num(data_command: str) -> list[str]:
    """A ``ddfho synth`` command without its ``--num``: sample k is the same whatever the count,
    so commands that differ only there render the same samples (the larger one more of them)."""
    words = shlex.split(data_command)
    return [w for i, w in enumerate(words) if w != "--num" and (i == 0 or words[i - 1] != "--num")]


def _warm_start_source(data_command: str) -> Path | None:
    """The shipped model, if this recipe exported it from the same data (up to the sample count)."""
    if not SHIPPED.is_file():
        return None
    from ddfho.checkpoint import read_checkpoint

    info = (read_checkpoint(SHIPPED).get("extra") or {}).get("exported") or {}
    same_data = _without_num(info.get("data", "")) == _without_num(data_command)
    return SHIPPED if same_data and "default_model.py" in info.get("recipe", "") else None


def _budget_steps(run: Path, samples: int, batch: int, init: Path | None = None) -> int:
    """The run's step at which its model has seen ``samples`` training samples, counting those
    its warm start had seen (recorded in the run's checkpoint, or read from ``init`` for a run
    about to start from it)."""
    from ddfho.checkpoint import read_checkpoint, samples_seen

    ck = run / "checkpoints" / "last.pt"
    if ck.is_file():
        before = int((read_checkpoint(ck).get("extra") or {}).get("init_samples_seen", 0))
    else:
        before = samples_seen(read_checkpoint(init)) if init is not None else 0
    return max(0, -(-(samples - before) // batch))


def _train_cmd(cfg: str, data: Path, run: Path, steps: int, sets: list[str], init: Path | None = None) -> list[str]:
    done = _steps_done(run)
    cmd = [*DDFHO, "train", "--config", cfg, "--data", str(data), "--out", str(run), "--max-steps", str(steps),
           "--set", "train.epochs=100000", "--quiet"]  # the steps, not epochs, are the budget
    for s in sets:
        cmd += ["--set", s]
    if done:
        cmd.append("--resume")
    elif init is not None:
        cmd += ["--init", str(init)]
    return cmd


def _progress(run: Path, target: int) -> str:
    """One line on a training run: its step of ``target``, its last validation losses, and
    the seconds a step of its latest sitting with the hours left at that rate."""
    import csv

    step = _steps_done(run)
    if not step:
        return f"{run.name}: not started (0 of {target} steps)"
    rows = list(csv.DictReader((run / "metrics.csv").open())) if (run / "metrics.csv").is_file() else []
    val = {r["split"]: r for r in rows if r["split"] in ("val", "val_ema")}
    losses = ", ".join(f"{name} {float(val[split]['loss']):.4f} at {val[split]['step']}"
                       for name, split in (("val", "val"), ("weight average", "val_ema")) if split in val)
    # a sitting's seconds count up from its start: the rate is taken within the last one
    train = [(int(r["step"]), float(r["seconds"])) for r in rows if r["split"] == "train" and r["seconds"]]
    recent = train[-1:]
    for row in reversed(train[:-1]):
        if row[1] >= recent[0][1] or len(recent) > 200:
            break
        recent.insert(0, row)
    rate = (recent[-1][1] - recent[0][1]) / (recent[-1][0] - recent[0][0]) if len(recent) > 1 else None
    left = max(0, target - step)
    pace = f", {rate:.2f} s a step lately: {left * rate / 3600:.1f} h left" if rate and left else ""
    return f"{run.name}: step {step} of {target}" + (f" ({losses})" if losses else "") + pace


def _status(runs: Path, batch: int, samples: int, ablation_steps: int, data_command: str) -> None:
    """Print where every stage of the recipe stands (reads runs/ only; starts nothing)."""
    ddf = runs / "long-ddf"
    init = _warm_start_source(data_command) if not _steps_done(ddf) else None
    for kind in ("ddf", "sdf"):
        run = runs / f"long-{kind}"
        print(_progress(run, _budget_steps(run, samples, batch, init if kind == "ddf" else None)))
        out = _eval_dir(run)
        print(f"  test evaluation of step {_steps_done(run)}: {'done' if (out / 'report.json').is_file() else 'not yet'}")
    for n in ABLATIONS:
        run = runs / f"abl-{n}"
        print(_progress(run, ablation_steps))
        done = [d.name for d in sorted(run.glob("eval-test*-step*")) if (d / "report.json").is_file()]
        cals = [c.name for c in sorted((run / "checkpoints").glob("calibrated-*.pt"))] if run.is_dir() else []
        print(f"  calibrated: {', '.join(cals) or 'not yet'}; evaluations: {', '.join(done) or 'none yet'}")
    tables = [t.name for t in (runs / "compare.md", runs / "ablations.md", *sorted(runs.glob("pose-noise-ab-sigma*.md")))
              if t.is_file()]
    print(f"comparison tables: {', '.join(tables) or 'none yet'}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data/synth8k")
    p.add_argument("--num", type=int, default=8016,
                   help="samples tried (10 %% land in the test split, 10 %% in val); about 0.14 %% fail the grasp or "
                        "visibility checks, so 8,016 tries give at least 8,000 samples")
    p.add_argument("--runs", default="runs")
    p.add_argument("--machine", default="2-core CPU VM, no GPU", help="recorded in the exported model")
    p.add_argument("--samples", type=int, default=224000,
                   help="training budget of DDF-HO and of the SDF baseline, the same for both: samples seen, counting "
                        "those of a warm start (224K = 28,000 steps of batch 8 from scratch)")
    p.add_argument("--cool-steps", type=int, default=400,
                   help="steps of the cool-down branch (learning rate linearly to 0) off DDF-HO's last checkpoint")
    p.add_argument("--ablation-steps", type=int, default=7000, help="steps of each ablation (5x the old default's samples)")
    p.add_argument("--quality", default="draft", help="evaluation quality")
    p.add_argument("--val-limit", type=int, default=128,
                   help="val samples the thresholds are calibrated on and the export is gated on")
    p.add_argument("--noise-limit", type=int, default=100, help="test samples of each pose-noise evaluation")
    p.add_argument("--ablation-limit", type=int, default=200, help="test samples of each ablation's evaluation")
    p.add_argument("--export-margin", type=float, default=0.01,
                   help="val points F@5mm gain over the shipped model needed to export (smaller gains are noise)")
    p.add_argument("--only", nargs="+", choices=STAGES, help="run only these stages")
    p.add_argument("--side-by-side", type=int, default=2, metavar="K",
                   help="calibrations, ablation trainings and evaluations run K at a time, one torch thread each "
                        "(1 when another training holds one of the 2 cores)")
    p.add_argument("--rendered-so-far", action="store_true",
                   help="work on a frozen view DATA-v of the samples rendered so far (the render runs beside)")
    p.add_argument("--status", action="store_true",
                   help="print where every stage stands (steps, rates, hours left, evaluations, tables) and exit")
    args = p.parse_args(argv)
    data, runs = ROOT / args.data, ROOT / args.runs
    cfg = str(ROOT / "configs" / "cpu.yaml")
    data_command = f"ddfho synth --out {args.data} --num {args.num} --seed 0"
    if args.status:
        from ddfho.config import load_config

        _status(runs, int(load_config(cfg).train.batch_size), args.samples, args.ablation_steps, data_command)
        return 0
    data_arg = args.data  # the folder the trainings read, as the exported model records it
    runs.mkdir(parents=True, exist_ok=True)
    record = runs / "recipe.json"
    log: dict = {}  # this run's entries, merged into the record at the end (another stage may run beside it)
    stages = args.only or STAGES
    if args.side_by_side < 1:
        raise SystemExit(f"--side-by-side must be at least 1, got {args.side_by_side}")
    k = args.side_by_side
    methods = {"ddf": [], "sdf": ["model.kind=sdf"]}
    ddf, sdf = runs / "long-ddf", runs / "long-sdf"
    try:
        if args.rendered_so_far:
            view, data_arg = data.with_name(data.name + "-v"), args.data.rstrip("/") + "-v"
            if "data" in stages or not view.is_dir():
                from ddfho.synth.view import freeze_view

                counts = freeze_view(data, view)
                print(f"[data] froze {view}: " + ", ".join(f"{n} {s}" for s, n in counts.items()), flush=True)
                log.setdefault("view", []).append({"view": str(view.relative_to(ROOT)), "counts": counts,
                                                   "at": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())})
            data = view
        elif "data" in stages:
            _run([*DDFHO, "synth", "--out", str(data), "--num", str(args.num), "--seed", "0", "--workers", "2",
                  "--quiet"], log, "data")
        if "rays" in stages:  # the near-miss and test-like kinds configs/cpu.yaml trains on
            _run([*DDFHO, "rays", str(data), "--split", "train", "--split", "val", "--quiet"], log, "rays")
        trains = []
        from ddfho.config import load_config

        batch = int(load_config(cfg).train.batch_size)
        for kind, sets in methods.items():
            run = runs / f"long-{kind}"
            init = _warm_start_source(data_command) if kind == "ddf" and not _steps_done(run) else None
            steps = _budget_steps(run, args.samples, batch, init)
            if f"train-{kind}" in stages and _steps_done(run) < steps:
                if init is not None:
                    log.setdefault("warm-start", []).append(
                        {"run": str(run), "from": str(init.relative_to(ROOT)),
                         "why": f"{run} had no checkpoint; the shipped model was exported by this recipe from the same data"})
                trains.append((_train_cmd(cfg, data, run, steps, sets, init), f"train-{kind}"))
        if trains:
            _run_together(trains, log)
        cool = _cool_run(ddf)
        if "cool-ddf" in stages and _steps_done(ddf) and _steps_done(cool) < args.cool_steps:
            _run(_train_cmd(cfg, data, cool, args.cool_steps, list(COOL_SETS), init=ddf / "checkpoints" / "last.pt"), log,
                 "cool-ddf")
        lim = args.val_limit
        if "calibrate" in stages or "calibrate-shipped" in stages:  # candidates and shipped on the same val samples
            todo = [(SHIPPED, _shipped_calibrated(runs, data, lim), "calibrate-shipped")]
            if "calibrate" in stages:
                todo += [(ddf / "checkpoints" / "last.pt", _calibrated(ddf, lim, "raw"), "calibrate"),
                         (_ema_checkpoint(ddf), _calibrated(ddf, lim, "ema"), "calibrate-ema")]
                if _steps_done(cool) >= args.cool_steps:
                    todo.append((cool / "checkpoints" / "last.pt", _cooled(ddf, lim), "calibrate-cool"))
            jobs = [(_calibrate_cmd(src, data, out, args.val_limit), stage) for src, out, stage in todo
                    if src is not None and not out.is_file()]
            for i in range(0, len(jobs), k):
                _run_together(jobs[i:i + k], log)
        evals = []  # named after the checkpoints the trainings just left
        for kind in ("ddf", "sdf"):
            out = _eval_dir(runs / f"long-{kind}")
            if f"eval-{kind}" in stages and not (out / "report.json").is_file():
                # each method's raw weights or weight average, whichever scores higher on val
                ckpt = _chosen(ddf, lim) if kind == "ddf" else _sdf_chosen(sdf, data, lim, args.quality, log, k)
                evals.append((_evaluate_cmd(ckpt, data, out, args.quality), f"eval-{kind}"))
        if evals:
            _run_together(evals, log)
        if "eval-noise" in stages:
            noisy = []
            for sigma in ("0.1", "0.5"):
                out = _eval_dir(ddf, f"eval-test-noise{sigma}")
                if not (out / "report.json").is_file():
                    noisy.append((_evaluate_cmd(_chosen(ddf, lim), data, out, args.quality, args.noise_limit, sigma),
                                  "eval-noise"))
            if noisy:
                _run_together(noisy, log)
        if "ablations" in stages:
            # each group is trained, calibrated and evaluated before the next trains, so the
            # first models' figures (the pose-noise A/B) do not wait for the last ones' training
            names, alim = list(ABLATIONS), lim // 2
            for i in range(0, len(names), k):
                group = names[i:i + k]
                pair = [(_train_cmd(cfg, data, runs / f"abl-{n}", args.ablation_steps, ABLATIONS[n]), f"ablation-{n}")
                        for n in group if _steps_done(runs / f"abl-{n}") < args.ablation_steps]
                if pair:
                    _run_together(pair, log)
                cals = [(_calibrate_cmd(runs / f"abl-{n}" / "checkpoints" / "last.pt", data,
                                        _calibrated(runs / f"abl-{n}", alim), alim), f"ablation-calibrate-{n}")
                        for n in group if not _calibrated(runs / f"abl-{n}", alim).is_file()]
                if cals:
                    _run_together(cals, log)
                ev = []
                for n in group:
                    for sigma in (None, *(NOISE_SIGMAS if n in NOISE_AB else ())):
                        out = _eval_dir(runs / f"abl-{n}", f"eval-test-noise{sigma}" if sigma else "eval-test")
                        if not (out / "report.json").is_file():
                            ev.append((_evaluate_cmd(_calibrated(runs / f"abl-{n}", alim), data, out, args.quality,
                                                     args.ablation_limit, sigma),
                                       f"ablation-eval-{n}" + (f"-noise{sigma}" if sigma else "")))
                for j in range(0, len(ev), k):
                    _run_together(ev[j:j + k], log)
        if "compare" in stages:
            # each table is made once all its reports exist, so the early ones (the pose-noise
            # A/B) do not wait for the SDF baseline's last step
            ddf_eval, sdf_eval = _eval_dir(ddf), _eval_dir(sdf)
            missing = [str(r) for r in (ddf_eval, sdf_eval) if not (r / "report.json").is_file()]
            if missing:
                print(f"[compare] DDF-HO against the SDF baseline waits for {', '.join(missing)}", flush=True)
            else:
                _run([sys.executable, str(ROOT / "bench" / "compare.py"),
                      "--report", f"DDF-HO points={ddf_eval}#DDF-HO (DDF points)", "--report", f"DDF-HO mesh={ddf_eval}",
                      "--report", f"SDF baseline={sdf_eval}", "--baseline", "SDF baseline",
                      "--markdown", str(runs / "compare.md"),
                      "-o", str(ROOT / "docs" / "images" / "ddf_vs_sdf.png")], log, "compare")
            if all((_eval_dir(runs / f"abl-{n}") / "report.json").is_file() for n in ABLATIONS):
                _run([sys.executable, str(ROOT / "bench" / "compare.py"),
                      *[a for n in ABLATIONS for a in ("--report", f"{n} points={_eval_dir(runs / f'abl-{n}')}#DDF-HO (DDF points)")],
                      "--baseline", "full points", "--markdown", str(runs / "ablations.md")], log, "compare-ablations")
            for sigma in ("0", *NOISE_SIGMAS):
                name = "eval-test" if sigma == "0" else f"eval-test-noise{sigma}"
                reports = {n: _eval_dir(runs / f"abl-{n}", name) for n in NOISE_AB}
                waiting = [str(r) for r in reports.values() if not (r / "report.json").is_file()]
                if waiting:
                    print(f"[compare] the pose-noise A/B at sigma {sigma} waits for {', '.join(waiting)}", flush=True)
                else:
                    _run([sys.executable, str(ROOT / "bench" / "compare.py"),
                          *[a for n, r in reports.items() for a in ("--report", f"{n} points={r}#DDF-HO (DDF points)",
                                                                    "--report", f"{n} mesh={r}")],
                          "--baseline", f"{NOISE_AB[0]} points", "--markdown", str(runs / f"pose-noise-ab-sigma{sigma}.md")],
                         log, f"compare-pose-noise-sigma{sigma}")
        if "export" in stages:
            steps = _steps_done(ddf)
            chosen, shipped_cal = _chosen(ddf, lim), _shipped_calibrated(runs, data, lim)
            if not shipped_cal.is_file():
                raise SystemExit(f"{shipped_cal} is missing; run the calibrate stage first")
            if _calibrated_indices(chosen) != _calibrated_indices(shipped_cal):
                raise SystemExit(f"{chosen} and {shipped_cal} were calibrated on different val samples; delete "
                                 f"both and run the calibrate stage again")
            new, old = _val_f5(chosen), _val_f5(shipped_cal)
            verdict = {"val_points_f5": {"new": round(new, 4), "shipped": round(old, 4)}, "steps": steps,
                       "val_samples": lim, "weights": chosen.name}
            try:  # for the record only: the rule is the margin, set before the figures are seen
                from ddfho.metrics.paired import paired_differences

                gain = paired_differences(_val_rows(chosen), _val_rows(shipped_cal))["overall"]["f@5mm"]
                verdict["val_paired_f5"] = {k: round(gain[k], 4) for k in ("difference", "low", "high")}
                print(f"[export] val points F@5mm, {chosen.name} - shipped, paired over {gain['pairs']} samples: "
                      f"{gain['difference']:+.3f} [{gain['low']:+.3f}, {gain['high']:+.3f}]", flush=True)
            except (OSError, KeyError, StopIteration) as e:
                print(f"[export] no paired val gain ({type(e).__name__}: {e}): a calibration's work rows are gone")
            if new < old + args.export_margin:
                verdict["exported"] = False
                print(f"[export] not exported: val points F@5mm {new:.3f} does not beat the shipped model's {old:.3f} "
                      f"by {args.export_margin}")
            else:
                from ddfho.checkpoint import read_checkpoint, samples_seen
                from ddfho.data.sample_format import read_split

                seen = samples_seen(read_checkpoint(chosen))  # counts the warm start's samples too
                rendered = {s: len(read_split(data, s)) for s in ("train", "val", "test")}
                _run([*DDFHO, "model", "export", "--checkpoint", str(chosen), "-o", str(SHIPPED),
                      "--info", f"command=ddfho train --config configs/cpu.yaml --data {data_arg} --out runs/long-ddf "
                                f"--max-steps {steps}",
                      "--info", f"data={data_command}",
                      "--info", f"samples_seen={seen}",
                      "--info", "rendered=" + ", ".join(f"{n} {s}" for s, n in rendered.items()),
                      "--info", f"recipe=bench/default_model.py --samples {args.samples}",
                      *_cooldown_info(ddf, chosen, lim),
                      "--info", f"machine={args.machine}"], log, "export")
                verdict["exported"] = True
            log.setdefault("export-decision", []).append(verdict)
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
