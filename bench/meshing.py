"""Meshing methods side by side: the DDF's points, the Poisson meshing (the default), the
depth fusion and the earlier voxel closing (and the SDF baseline, given its checkpoint),
scored by `ddfho evaluate` on a documented subset of a split.

    # one evaluation per method and quality (run them beside each other, one thread each)
    nice -n 10 .venv/bin/python bench/meshing.py run --data data/synth4k --split test --every 8 \\
        --quality draft --meshing poisson --out runs/meshing/poisson-draft [--checkpoint CK] [--threads 1]
    # the tables (Markdown) from their reports
    .venv/bin/python bench/meshing.py table runs/meshing/fusion-draft runs/meshing/closing-draft ...

The table has, per report, the DDF points' and the mesh's F-5 / F-10 / CD x1e4 and the
mesh's mean normal angle to the true surface (smoothness, degrees, lower is better),
overall and per category (F-5).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _run(args) -> int:
    import torch

    from ddfho.default_model import resolve_checkpoint
    from ddfho.evaluate import evaluate

    torch.set_num_threads(args.threads)
    ck = resolve_checkpoint(args.checkpoint)
    result = evaluate(ck, args.data, args.out, split=args.split, quality=args.quality, meshing=args.meshing,
                      every=args.every, limit=args.limit, progress=not args.quiet)
    meta = {"quality": args.quality, "meshing": args.meshing, "every": args.every, "split": args.split,
            "checkpoint": str(ck), "samples": result["samples"]}
    (Path(args.out) / "meshing.json").write_text(json.dumps(meta, indent=1))
    print(json.dumps(meta))
    return 0


def _fmt(v, d=3):
    return "–" if v is None else f"{v:.{d}f}"


def _table(folders: list[str]) -> str:
    rows, cats = [], {}
    for folder in folders:
        folder = Path(folder)
        report = json.loads((folder / "report.json").read_text())
        meta = json.loads((folder / "meshing.json").read_text()) if (folder / "meshing.json").is_file() else {}
        label = f"{meta.get('meshing', folder.name)}, {meta.get('quality', '?')}"
        mesh = report["summary"]
        points = next(iter(report.get("methods", {}).values()), None)
        for what, summary in (("points", points), ("mesh", mesh)):
            if summary is None:
                continue
            o = summary["overall"]
            rows.append(f"| {label} | {what} | {_fmt(o.get('f@5mm'))} | {_fmt(o.get('f@10mm'))} | "
                        f"{_fmt(o.get('cd_x1e4'), 2)} | {_fmt(o.get('normal_deg'), 1) if what == 'mesh' else ''} | "
                        f"{o.get('count', '')} |")
            for c, v in summary["per_category"].items():
                cats.setdefault(c, {})[f"{label} {what}"] = v.get("f@5mm")
    out = ["| method, quality | from | F-5 ↑ | F-10 ↑ | CD x1e4 ↓ | normal angle (deg) ↓ | samples |",
           "|---|---|---:|---:|---:|---:|---:|", *rows, ""]
    cols = sorted({k for v in cats.values() for k in v})
    out += ["| F-5 per category | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for c in sorted(cats):
        out.append(f"| {c} | " + " | ".join(_fmt(cats[c].get(k)) for k in cols) + " |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    from ddfho.recon.reconstruct import MESHINGS

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="one evaluation")
    r.add_argument("--data", required=True)
    r.add_argument("--split", default="test")
    r.add_argument("--every", type=int, default=4, help="score every N-th sample (all categories)")
    r.add_argument("--limit", type=int)
    r.add_argument("--quality", default="draft")
    r.add_argument("--meshing", default="poisson", choices=MESHINGS)
    r.add_argument("--checkpoint", help="default: the shipped model")
    r.add_argument("--threads", type=int, default=1)
    r.add_argument("--out", required=True)
    r.add_argument("--quiet", action="store_true")
    t = sub.add_parser("table", help="Markdown tables from evaluation folders")
    t.add_argument("folders", nargs="+")
    args = p.parse_args(argv)
    if args.cmd == "run":
        return _run(args)
    print(_table(args.folders), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
