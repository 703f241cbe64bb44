"""Seconds per training step of a config on this machine, split into the image
encoder, the ray queries (forward and loss), the backward pass and the optimiser
step, for several ray budgets; optionally beside an older checkout of ddfho.

    .venv/bin/python bench/train_step.py --data DIR [--config configs/cpu.yaml] [--rays 4096:512 1024:256]
        [--reference OLD/core] [--threads N] [--set train.compile=true]

DIR is any ddfho dataset with at least --batch training samples. Each figure is the
median of --repeat steps after one warm-up step, on one fixed batch (the loss is
DDF-HO's, ``ddfho.model.losses.ddf_loss``). ``--reference OLD/core`` (the ``core``
folder of another checkout, e.g. ``git worktree add /tmp/old <commit>``) times that
code too, in its own process, one step of each in turn so that both see the same load
on a shared machine; both processes run the same measuring code below.
Also printed: seconds to build one training item (the data pipeline, per sample).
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

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads OpenMP; see docs/BENCHMARKS.md

ROOT = Path(__file__).resolve().parents[1]


def _worker(args) -> None:
    """One process: build the batch and the model, then time one step per "step" line on stdin."""
    import torch

    from ddfho.config import load_config
    from ddfho.data.factory import build_dataset
    from ddfho.model.factory import build_model
    from ddfho.model.losses import ddf_loss

    if args.threads:
        torch.set_num_threads(args.threads)
    rays, sym = args.spec.split(":")
    config, dropped = _known_options(args.config, args.set or [])
    cfg = load_config(config, [f"data.rays_per_object={rays}", f"data.sym_pairs_per_object={sym}"])
    cfg.train.batch_size = args.batch
    ds = build_dataset(args.data, "train", cfg, train=True)
    t0 = time.perf_counter()
    items = [ds[i % len(ds)] for i in range(args.batch)]
    item_s = (time.perf_counter() - t0) / args.batch
    batch = {k: torch.stack([it[k] for it in items]) for k in items[0] if isinstance(items[0][k], torch.Tensor)}
    torch.manual_seed(0)
    model = build_model(cfg.model)
    compiled = bool(getattr(cfg.train, "compile", False)) and hasattr(model, "compile_geometry")
    if compiled:
        model.compile_geometry()  # as ddfho train does with train.compile: compiled in the warm-up step
    opt = torch.optim.Adam(model.parameters(), 1e-4)

    def step() -> dict:
        t0 = time.perf_counter()
        model.encode_image(batch)
        t1 = time.perf_counter()
        pred, sym_pred = model.forward_train(batch)  # encodes again: queries = this minus the encoder
        loss, _ = ddf_loss(pred, batch, cfg.loss, sym_pred)
        t2 = time.perf_counter()
        opt.zero_grad()
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        return {"encode": t1 - t0, "queries": t2 - t1 - (t1 - t0), "backward": t3 - t2, "optimiser": t4 - t3,
                "loss": float(loss.detach())}

    t0 = time.perf_counter()
    step()
    print(json.dumps({"ready": True, "item_s": item_s, "threads": torch.get_num_threads(), "dropped": dropped,
                      "pairs": float((batch["sym_mask"] * batch["sym_hit"]).mean()), "compiled": compiled,
                      "first_s": time.perf_counter() - t0}), flush=True)
    for line in sys.stdin:
        if line.strip() != "step":
            break
        print(json.dumps(step()), flush=True)


def _known_options(path: str, sets: list[str] = ()) -> tuple[str, list[str]]:
    """The config at ``path`` with the ``section.option=value`` overrides ``sets``, less the options this
    process's ddfho does not know (an older checkout times the same config without them): (path of the
    config to load, the dropped section.option names)."""
    import dataclasses
    import tempfile

    import yaml

    from ddfho import config as C

    data = yaml.safe_load(Path(path).read_text()) or {}
    for item in sets:
        key, _, value = item.partition("=")
        section, _, option = key.partition(".")
        if not option or not _:
            raise SystemExit(f"--set {item!r}: expected section.option=value")
        data.setdefault(section, {})[option] = yaml.safe_load(value)
    sections = {"model": C.ModelConfig, "loss": C.LossConfig, "data": C.DataConfig, "train": C.TrainConfig}
    dropped = []
    for name, klass in sections.items():
        known = {f.name for f in dataclasses.fields(klass)}
        for key in list(data.get(name) or {}):
            if key not in known:
                dropped.append(f"{name}.{key}")
                del data[name][key]
    if not dropped and not sets:
        return path, []
    fh = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False)
    with fh:
        yaml.safe_dump(data, fh)
    return fh.name, dropped


def _start(core: Path, args, spec: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(core)}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--spec", spec, "--data", args.data,
           "--config", args.config, "--batch", str(args.batch), "--threads", str(args.threads or 0),
           *(f"--set={item}" for item in args.set or [])]
    return subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=os.getcwd())


def _read(proc: subprocess.Popen) -> dict:
    line = proc.stdout.readline()
    if not line:
        raise SystemExit(f"a timing process ended early (exit {proc.wait()}); run it alone to see its error")
    return json.loads(line)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--config", default="configs/cpu.yaml")
    p.add_argument("--rays", nargs="+", default=["4096:512", "1024:256"], metavar="RAYS:SYM_PAIRS")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's choice)")
    p.add_argument("--set", action="append", metavar="SECTION.OPTION=VALUE",
                   help="override an option of --config (dropped for a checkout that does not know it)")
    p.add_argument("--reference", type=Path, help="the core/ folder of another ddfho checkout to time beside this one")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--spec", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        _worker(args)
        return
    if args.reference is not None and not (args.reference / "ddfho" / "__init__.py").is_file():
        raise SystemExit(f"--reference {args.reference} has no ddfho package; pass the core/ folder of a checkout")
    print(f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}; "
          f"{args.config}, batch {args.batch}")
    versions = {"this": ROOT / "core"}
    if args.reference is not None:
        versions["reference"] = args.reference.resolve()
    for spec in args.rays:
        rays, sym = spec.split(":")
        procs = {name: _start(core, args, spec) for name, core in versions.items()}
        info = {name: _read(proc) for name, proc in procs.items()}
        times = {name: [] for name in procs}
        for _ in range(args.repeat):
            for name, proc in procs.items():  # one step each in turn: both see the same load
                proc.stdin.write("step\n")
                proc.stdin.flush()
                times[name].append(_read(proc))
        for proc in procs.values():
            proc.stdin.close()
            proc.wait()
        steps = {}
        for name, ts in times.items():
            t = {k: statistics.median(x[k] for x in ts) for k in ("encode", "queries", "backward", "optimiser")}
            steps[name] = statistics.median(sum(x[k] for k in t) for x in ts)
            print(f"[{name}] rays {rays} + {sym} mirrored pairs per object ({info[name]['threads']} threads, "
                  f"{100 * info[name]['pairs']:.0f} % of pairs weighed): encode {t['encode']:.2f} s, queries "
                  f"{t['queries']:.2f} s, backward {t['backward']:.2f} s, optimiser {t['optimiser']:.2f} s, "
                  f"step {steps[name]:.2f} s; loss {ts[0]['loss']:.6f}; data {info[name]['item_s']:.3f} s per item; "
                  f"first step {info[name].get('first_s', float('nan')):.1f} s"
                  + (", geometry compiled (train.compile)" if info[name].get("compiled") else "")
                  + (f"; without {', '.join(info[name]['dropped'])} (unknown to it)" if info[name]["dropped"] else ""))
        if "reference" in steps:
            print(f"rays {rays} + {sym}: step {steps['this']:.2f} s against {steps['reference']:.2f} s, "
                  f"{steps['reference'] / steps['this']:.2f}x faster")
    print(f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
