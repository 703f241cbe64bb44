"""The default model's whole recipe, resumable: render the dataset (8,005 samples), add the training ray
kinds, train DDF-HO and the SDF baseline on the same data with the same budget,
calibrate DDF-HO's visibility threshold on val, evaluate both (and DDF-HO under
hand-pose noise), train and evaluate the ablations (the full model of their budget also
under hand-pose noise; with ``--noise-ab`` also a model of that budget trained with noise on
its input pose), compare, and export DDF-HO as the
shipped default model only when it beats the shipped one on val by ``--export-margin``.

    .venv/bin/python bench/default_model.py [--samples 224000] [--quality draft] [--only STAGE ...]
    .venv/bin/python bench/default_model.py --status     # where each stage stands; starts nothing

Every stage is a ddfho command that resumes when rerun, so running this again (in a
later session) goes on where the last run stopped; finished stages are skipped. The
commands are printed as they run and recorded in RUNS/recipe.json for
docs/BENCHMARKS.md. Stages: data, rays, train-ddf, cool-ddf, train-sdf,
calibrate-shipped, calibrate, eval-ddf, eval-sdf, eval-noise, ablations, compare, export,
snapshot-sdf, examples. Trainings run two side by side, one torch thread each, and so do evaluations
(``--side-by-side 1`` runs the calibrations, ablations and evaluations one at a time,
beside a training still going). Each ablation is a chain (train, calibrate, evaluate), and
a slot that ends its chain takes the next at once. DDF-HO is calibrated, evaluated and exported with its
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
was exported by this recipe from the same data command; RUNS/recipe.json says so. The
SDF baseline does the same from ``core/ddfho/models/sdf_baseline.pt``, which the
snapshot-sdf stage writes from its run (its raw weights while it trains: run that stage
before a session ends and commit the file; its chosen weights once it reached its budget).
A method whose run folder is gone while its shipped model has seen the budget is
evaluated from the shipped file.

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
          "eval-sdf", "eval-noise", "ablations", "compare", "export", "snapshot-sdf", "examples")
SHIPPED = ROOT / "core" / "ddfho" / "models" / "default.pt"
#: The SDF baseline's shipped weights: its run's raw weights while it trains (what a lost
#: ``runs/long-sdf`` warm-starts from), the evaluated weights once it reached its budget.
SDF_SHIPPED = ROOT / "core" / "ddfho" / "models" / "sdf_baseline.pt"
SHIPPED_MODELS = {"ddf": SHIPPED, "sdf": SDF_SHIPPED}
#: The models of the shorter budget, trained in this order: the full one, the paper's ablations
#: (its Table 4 rows), and, with ``--noise-ab`` only, the pose-noise A/B's other arm (the paper's
#: Table 5 adds the noise at test time, which the full model's evaluations cover; the A/B of
#: training with noise is documented in docs/BENCHMARKS.md, "eighteenth sitting").
ABLATIONS = {"full": [], "no-rfa": ["model.rfa=false"], "no-ihf": ["model.ihf=false"],
             "no-sym": ["loss.symmetry=false"], "train-noise0.1": ["data.pose_noise=0.1"]}
#: The rows of the ablation table (the paper's Table 4), the first its baseline.
PAPER_ABLATIONS = ("full", "no-rfa", "no-ihf", "no-sym")
#: The pose-noise A/B at the ablations' budget: the full model against the one trained with
#: noise on its input pose, both evaluated under each noise level (the paper's Table 5 sigmas).
#: The full model is evaluated under noise whether or not the A/B's other arm is trained.
NOISE_AB = ("full", "train-noise0.1")
NOISE_SIGMAS = ("0.1", "0.5")
#: The cool-down branch's learning rate: warmed up again, then linearly to 0.
COOL_SETS = ("train.lr_schedule=linear", "train.warmup_steps=20", "train.lr_final=0")
#: One shipped example per category: the first test-split sample whose object is at
#: least 80 % visible (a rule, so the examples are not picked by how well they come out).
EXAMPLE_CATEGORIES = ("bottle", "can", "camera", "knife")


def _ablation_names(noise_ab: bool) -> list[str]:
    """The ablation models the recipe trains: the paper's, and the A/B's other arm with ``noise_ab``."""
    return [n for n in ABLATIONS if n in PAPER_ABLATIONS or noise_ab]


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


def _shown(path: Path) -> str:
    """``path`` relative to the repository when it lies in it (as records show paths)."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _compare_table(title: str, reports: dict[str, tuple[Path, str | None]], baseline: str, markdown: Path,
                   log: dict, stage: str, extra: list[str] = ()) -> None:
    """``bench/compare.py`` of ``reports`` (name -> (report folder, the method inside it or None
    for its mesh)) into ``markdown``, with paired differences against the report ``baseline``;
    when a report is missing, say which and make nothing (the table comes on a later run)."""
    waiting = sorted({str(folder) for folder, _ in reports.values() if not (folder / "report.json").is_file()})
    if waiting:
        print(f"[compare] {title} waits for {', '.join(waiting)}", flush=True)
        return
    args = [a for name, (folder, method) in reports.items()
            for a in ("--report", f"{name}={folder}" + (f"#{method}" if method else ""))]
    _run([sys.executable, str(ROOT / "bench" / "compare.py"), *args, "--baseline", baseline,
          "--markdown", str(markdown), *extra], log, stage)


def _run_together(jobs: list[tuple[list[str], str]], log: dict) -> None:
    """Run the ``(command, stage)`` jobs side by side and wait: each is a chain of one job (see
    ``_run_chains``), one torch thread each when there are several (two single-threaded jobs use
    2 cores better than one job on two threads)."""
    _run_chains([iter([job]) for job in jobs], len(jobs), log)


def _run_chains(chains: list, k: int, log: dict) -> None:
    """Run the chains ``k`` at a time, each chain's jobs one after another, and wait.

    A chain is an iterator of ``(command, stage)`` jobs, asked for its next job only when
    the last one ended (an ablation's calibration is named by the step its training left).
    A slot that ends a chain takes the next one, so a model trained early is calibrated and
    evaluated while its partner still trains, and the next training starts at once. One
    torch thread each when more than one chain runs. A job that fails ends its own chain
    only; the others run on. A job stopped by SIGINT or SIGTERM (Ctrl-C, the group's stop)
    starts no further job anywhere. Then SystemExit names the stages.
    """
    import threading

    env = dict(os.environ, **({"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"} if min(k, len(chains)) > 1 else {}))
    todo, lock, failed, stopped = list(chains), threading.Lock(), [], []

    def slot() -> None:
        while True:
            with lock:
                if not todo or stopped:
                    return
                chain = todo.pop(0)
            for cmd, stage in chain:
                with lock:
                    if stopped:
                        return
                text = " ".join(shlex.quote(c) for c in cmd)
                print(f"\n[{stage}] {text}", flush=True)
                t0 = time.monotonic()
                code = subprocess.Popen(cmd, cwd=ROOT, env=env).wait()
                with lock:
                    log.setdefault(stage, []).append({"command": text, "seconds": round(time.monotonic() - t0, 1),
                                                      "threads": env.get("OMP_NUM_THREADS", "all"), "exit": code})
                    if code:
                        (stopped if code in (128 + 2, 128 + 15) else failed).append(stage)
                if code:
                    break

    threads = [threading.Thread(target=slot) for _ in range(max(1, min(k, len(chains))))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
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
    f5 = _sdf_val_f5(run, limit, found)
    print(f"[eval-sdf] val mesh F@5mm on {limit} samples: " + ", ".join(f"{w} {v:.3f}" for w, v in f5.items()), flush=True)
    return found[max(f5, key=f5.get)]


def _sdf_val_f5(run: Path, limit: int, weights=("raw", "ema")) -> dict[str, float] | None:
    """Val mesh F@5mm of the SDF run's candidate ``weights`` (None while an evaluation is missing)."""
    outs = {w: _eval_dir(run, f"eval-val{limit}-{w}") / "report.json" for w in weights}
    if not all(o.is_file() for o in outs.values()):
        return None
    return {w: json.loads(o.read_text())["summary"]["overall"]["f@5mm"] for w, o in outs.items()}


def _snapshot_sdf(run: Path, data: Path, data_arg: str, data_command: str, samples: int, machine: str,
                  limit: int, log: dict) -> None:
    """Export the SDF baseline to ``SDF_SHIPPED`` (float16) when its run has seen more samples than
    the file has: the raw weights while it trains, so that a lost ``runs/`` warm-starts from them
    (the optimiser state is lost, the weight average starts again); once the run reached its budget
    and its two val evaluations exist, the weights the eval-sdf stage chooses, marked final. The
    record sums the training time of the runs the file's weights went through."""
    from ddfho.checkpoint import read_checkpoint, samples_seen
    from ddfho.data.sample_format import read_split
    from ddfho.train import training_time

    last = run / "checkpoints" / "last.pt"
    if not last.is_file():
        print(f"[snapshot-sdf] nothing to export: {run} has no checkpoint", flush=True)
        return
    ck = read_checkpoint(last)
    seen, init_seen = samples_seen(ck), int(ck["extra"].get("init_samples_seen", 0))
    src, weights, final = last, "raw", False
    f5 = _sdf_val_f5(run, limit) if seen >= samples else None
    if f5 is not None:
        final = True
        if f5["ema"] > f5["raw"]:
            src, weights = _ema_checkpoint(run), "ema"
    elif seen >= samples:
        print(f"[snapshot-sdf] {run} reached its budget; the final export waits for the eval-sdf stage", flush=True)
    old = read_checkpoint(SDF_SHIPPED) if SDF_SHIPPED.is_file() else None
    old_info = (old or {}).get("extra", {}).get("exported", {})
    if old is not None and (samples_seen(old), old_info.get("final") == "yes") >= (seen, final):
        print(f"[snapshot-sdf] {SDF_SHIPPED.relative_to(ROOT)} is up to date ({samples_seen(old):,} samples seen)", flush=True)
        return
    # the time of the runs before this one: the old file's total when this run started from it,
    # its own "before" when it is an earlier snapshot of this same run
    before_s, before_n = 0.0, 0
    if old is not None and init_seen and samples_seen(old) == init_seen:
        before_s, before_n = float(old_info.get("train_seconds", 0)), int(old_info.get("train_sittings", 0))
    elif old is not None and int(old["extra"].get("init_samples_seen", 0)) == init_seen:
        before_s, before_n = float(old_info.get("earlier_train_seconds", 0)), int(old_info.get("earlier_train_sittings", 0))
    run_s, run_n = training_time(run / "metrics.csv", until_step=int(ck["step"])) if (run / "metrics.csv").is_file() else (0.0, 0)
    rendered = {s: len(read_split(data, s)) for s in ("train", "val", "test")}
    _run([*DDFHO, "model", "export", "--checkpoint", str(src), "-o", str(SDF_SHIPPED),
          "--info", f"command=ddfho train --config configs/cpu.yaml --data {data_arg} --out runs/long-sdf "
                    f"--set model.kind=sdf --max-steps {int(ck['step'])}"
                    + (f" --init {_shown(Path(ck['extra']['init']))}" if ck["extra"].get("init") else ""),
          "--info", f"data={data_command}", "--info", f"samples_seen={seen}",
          "--info", "rendered=" + ", ".join(f"{n} {s}" for s, n in rendered.items()),
          "--info", f"recipe=bench/default_model.py --samples {samples}",
          "--info", f"weights={weights}", "--info", f"final={'yes' if final else 'no'}",
          "--info", f"train_seconds={before_s + run_s:.1f}", "--info", f"train_sittings={before_n + run_n}",
          "--info", f"earlier_train_seconds={before_s:.1f}", "--info", f"earlier_train_sittings={before_n}",
          "--info", f"machine={machine}"], log, "snapshot-sdf")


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
                  pose_noise: str | None = None, split: str = "test", workers: int = 1) -> list[str]:
    """``ddfho evaluate`` of ``ckpt`` on the ``split`` of ``data`` into ``out`` (the first
    ``limit`` samples, the true hand pose perturbed by ``pose_noise`` radians when given),
    in ``workers`` processes."""
    return [*DDFHO, "evaluate", "--checkpoint", str(ckpt), "--data", str(data), "--split", split, "--quality",
            quality, *(["--limit", str(limit)] if limit else []), *(["--pose-noise", pose_noise] if pose_noise else []),
            *(["--workers", str(workers)] if workers > 1 else []), "--out", str(out), "--quiet"]


def _without_num(data_command: str) -> list[str]:
    """A ``ddfho synth`` command without its ``--num``: sample k is the same whatever the count,
    so commands that differ only there render the same samples (the larger one more of them)."""
    words = shlex.split(data_command)
    return [w for i, w in enumerate(words) if w != "--num" and (i == 0 or words[i - 1] != "--num")]


def _warm_start_source(data_command: str, model: Path = SHIPPED) -> Path | None:
    """The shipped ``model``, if this recipe exported it from the same data (up to the sample count)."""
    if not model.is_file():
        return None
    from ddfho.checkpoint import read_checkpoint

    info = (read_checkpoint(model).get("extra") or {}).get("exported") or {}
    same_data = _without_num(info.get("data", "")) == _without_num(data_command)
    return model if same_data and "default_model.py" in info.get("recipe", "") else None


def _shipped_at_budget(kind: str, run: Path, data_command: str, samples: int) -> Path | None:
    """The method's shipped model when its run folder is gone and that model, exported by this
    recipe from the same data, has already seen the budget: it is then evaluated itself (DDF-HO's
    export is calibrated; the SDF baseline's final export holds its chosen weights)."""
    src = None if _steps_done(run) else _warm_start_source(data_command, SHIPPED_MODELS[kind])
    if src is None:
        return None
    from ddfho.checkpoint import read_checkpoint, samples_seen

    data = read_checkpoint(src)
    done = samples_seen(data) >= samples and (kind == "ddf" or data["extra"]["exported"].get("final") == "yes")
    return src if done else None


def _test_eval(kind: str, run: Path, data_command: str, samples: int) -> tuple[Path | None, Path]:
    """(the shipped model to evaluate or None for the run's own chosen weights, the report folder)
    of a method's test evaluation; a shipped model's folder is named by its content."""
    shipped = _shipped_at_budget(kind, run, data_command, samples)
    if shipped is None:
        return None, _eval_dir(run)
    import hashlib

    return shipped, run / f"eval-test-shipped-{hashlib.sha256(shipped.read_bytes()).hexdigest()[:10]}"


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
                       for name, split in (("val loss", "val"), ("weight average's", "val_ema")) if split in val)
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


def _status(runs: Path, batch: int, samples: int, ablation_steps: int, data_command: str,
            noise_ab: bool = False) -> None:
    """Print where every stage of the recipe stands (reads runs/ only; starts nothing)."""
    from ddfho.checkpoint import read_checkpoint, samples_seen

    for kind in ("ddf", "sdf"):
        run = runs / f"long-{kind}"
        init = _warm_start_source(data_command, SHIPPED_MODELS[kind]) if not _steps_done(run) else None
        if init is not None:
            print(f"{run.name}: would warm-start from {init.relative_to(ROOT)} "
                  f"({samples_seen(read_checkpoint(init)):,} samples seen)")
        steps = _budget_steps(run, samples, batch, init)
        print(_progress(run, steps) if steps or _steps_done(run) else f"{run.name}: nothing to train (the budget is met)")
        shipped, out = _test_eval(kind, run, data_command, samples)
        what = f"of {shipped.relative_to(ROOT)}" if shipped else f"of step {_steps_done(run)}"
        print(f"  test evaluation {what}: {'done' if (out / 'report.json').is_file() else 'not yet'}")
    for n in ABLATIONS:
        run = runs / f"abl-{n}"
        if n not in _ablation_names(noise_ab) and not run.is_dir():
            print(f"{run.name}: trained only with --noise-ab")
            continue
        print(_progress(run, ablation_steps))
        done = [d.name for d in sorted(run.glob("eval-test*-step*")) if (d / "report.json").is_file()]
        cals = [c.name for c in sorted((run / "checkpoints").glob("calibrated-*.pt"))] if run.is_dir() else []
        print(f"  calibrated: {', '.join(cals) or 'not yet'}; evaluations: {', '.join(done) or 'none yet'}")
    tables = [t.name for t in (runs / "compare.md", runs / "ablations.md", runs / "ablations-mesh.md",
                               runs / "pose-noise.md",
                               *sorted(runs.glob("pose-noise-ab-sigma*.md"))) if t.is_file()]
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
    p.add_argument("--noise-ab", action="store_true",
                   help="also train the pose-noise A/B's other arm (a full model trained with noise on its input pose)")
    p.add_argument("--export-margin", type=float, default=0.01,
                   help="val points F@5mm gain over the shipped model needed to export (smaller gains are noise)")
    p.add_argument("--only", nargs="+", choices=STAGES, help="run only these stages")
    p.add_argument("--side-by-side", type=int, default=2, metavar="K",
                   help="calibrations, ablation trainings and evaluations run K at a time, one torch thread each "
                        "(1 when another training holds one of the 2 cores)")
    p.add_argument("--eval-workers", type=int, default=1, metavar="N",
                   help="processes of each whole-test-split evaluation (eval-ddf, eval-sdf; `ddfho evaluate "
                        "--workers`): 2 when nothing else runs")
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

        _status(runs, int(load_config(cfg).train.batch_size), args.samples, args.ablation_steps, data_command,
                args.noise_ab)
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
            init = _warm_start_source(data_command, SHIPPED_MODELS[kind]) if not _steps_done(run) else None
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
            shipped, out = _test_eval(kind, runs / f"long-{kind}", data_command, args.samples)
            if f"eval-{kind}" in stages and not (out / "report.json").is_file():
                # each method's raw weights or weight average, whichever scores higher on val
                ckpt = shipped or (_chosen(ddf, lim) if kind == "ddf" else _sdf_chosen(sdf, data, lim, args.quality, log, k))
                evals.append((_evaluate_cmd(ckpt, data, out, args.quality, workers=args.eval_workers),
                              f"eval-{kind}"))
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
            names, alim = _ablation_names(args.noise_ab), lim // 2

            def chain(n: str):
                """One ablation's jobs: train to the budget, calibrate on val, evaluate on test."""
                run = runs / f"abl-{n}"
                if _steps_done(run) < args.ablation_steps:
                    yield _train_cmd(cfg, data, run, args.ablation_steps, ABLATIONS[n]), f"ablation-{n}"
                if not _calibrated(run, alim).is_file():
                    yield _calibrate_cmd(run / "checkpoints" / "last.pt", data, _calibrated(run, alim), alim), \
                        f"ablation-calibrate-{n}"
                for sigma in (None, *(NOISE_SIGMAS if n in NOISE_AB else ())):
                    out = _eval_dir(run, f"eval-test-noise{sigma}" if sigma else "eval-test")
                    if not (out / "report.json").is_file():
                        yield (_evaluate_cmd(_calibrated(run, alim), data, out, args.quality, args.ablation_limit, sigma),
                               f"ablation-eval-{n}" + (f"-noise{sigma}" if sigma else ""))

            # the models already trained first (their evaluations are short), then the trainings
            trained = [n for n in names if _steps_done(runs / f"abl-{n}") >= args.ablation_steps]
            _run_chains([chain(n) for n in trained + [n for n in names if n not in trained]], k, log)
        if "compare" in stages:
            # each table is made once all its reports exist, so the early ones (the pose-noise
            # A/B) do not wait for the SDF baseline's last step
            ddf_eval = _test_eval("ddf", ddf, data_command, args.samples)[1]
            sdf_eval = _test_eval("sdf", sdf, data_command, args.samples)[1]
            _compare_table("DDF-HO against the SDF baseline", {
                "DDF-HO points": (ddf_eval, "DDF-HO (DDF points)"), "DDF-HO mesh": (ddf_eval, None),
                "SDF baseline": (sdf_eval, None)}, "SDF baseline", runs / "compare.md", log, "compare",
                ["-o", str(ROOT / "docs" / "images" / "ddf_vs_sdf.png")])
            _compare_table("the ablation table", {f"{n} points": (_eval_dir(runs / f"abl-{n}"), "DDF-HO (DDF points)")
                                                  for n in PAPER_ABLATIONS}, "full points", runs / "ablations.md", log,
                           "compare-ablations", ["--paper", "ablation"])
            # the same models' meshes (what `ddfho reconstruct` gives; the paper scores its points only)
            _compare_table("the ablation table's meshes", {f"{n} mesh": (_eval_dir(runs / f"abl-{n}"), None)
                                                           for n in PAPER_ABLATIONS}, "full mesh",
                           runs / "ablations-mesh.md", log, "compare-ablations-mesh")
            full = runs / "abl-full"
            _compare_table("the full model under hand-pose noise", {
                f"sigma {sigma} {what}": (_eval_dir(full, "eval-test" if sigma == "0" else f"eval-test-noise{sigma}"),
                                          method)
                for sigma in ("0", *NOISE_SIGMAS) for what, method in (("points", "DDF-HO (DDF points)"), ("mesh", None))},
                "sigma 0 points", runs / "pose-noise.md", log, "compare-pose-noise", ["--paper", "noise"])
            for sigma in ("0", *NOISE_SIGMAS) if args.noise_ab else ():
                name = "eval-test" if sigma == "0" else f"eval-test-noise{sigma}"
                reports = {}
                for n in NOISE_AB:
                    out = _eval_dir(runs / f"abl-{n}", name)
                    reports.update({f"{n} points": (out, "DDF-HO (DDF points)"), f"{n} mesh": (out, None)})
                _compare_table(f"the pose-noise A/B at sigma {sigma}", reports, f"{NOISE_AB[0]} points",
                               runs / f"pose-noise-ab-sigma{sigma}.md", log, f"compare-pose-noise-sigma{sigma}")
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
        if "snapshot-sdf" in stages:
            _snapshot_sdf(sdf, data, data_arg, data_command, args.samples, args.machine, lim, log)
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
