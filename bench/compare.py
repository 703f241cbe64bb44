"""Side-by-side figures of evaluated methods (e.g. DDF-HO against the SDF baseline,
ablations, pose noise), from the ``report.json`` files ``ddfho evaluate`` writes.

    .venv/bin/python bench/compare.py --report "DDF-HO=runs/ddf/eval" --report "SDF=runs/sdf/eval" \\
        [--report "DDF-HO points=runs/ddf/eval#DDF-HO (DDF points)"] [-o docs/images/ddf_vs_sdf.png]

Prints Markdown: overall F-5 / F-10 / CD x1e4 per method with the paper's ObMan rows
for reference, and the per-category table; writes the per-category chart.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def load_summaries(specs: list[str]) -> dict:
    """{name: summary} from "NAME=DIR_OR_report.json[#METHOD]" specs: the report's mesh
    summary, or with #METHOD one of its other methods (e.g. "DDF-HO (DDF points)")."""
    out = {}
    for spec in specs:
        name, sep, where = spec.partition("=")
        if not sep:
            raise SystemExit(f"--report '{spec}' must look like NAME=DIR")
        where, _, method = where.partition("#")
        path = Path(where)
        path = path / "report.json" if path.is_dir() else path
        if not path.is_file():
            raise SystemExit(f"no report at {path}; run `ddfho evaluate ... --out DIR` first")
        report = json.loads(path.read_text())
        others = report.get("methods", {})
        if method and method not in others:
            raise SystemExit(f"{path} has no method '{method}' (it has: {', '.join(others) or 'none'})")
        out[name] = report["methods"][method] if method else report["summary"]
    return out


def main(argv=None) -> int:
    from ddfho.reports import PAPER_OBMAN, compare_methods, render_chart
    from ddfho.io_utils import atomic_path

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--report", action="append", required=True, metavar="NAME=DIR")
    p.add_argument("-o", "--output", help="chart PNG")
    p.add_argument("--title", default="")
    p.add_argument("--markdown", help="also write the tables to this file")
    args = p.parse_args(argv)
    summaries = load_summaries(args.report)
    text = compare_methods(summaries)
    text += "\n| Paper, ObMan test (reference) | F-5 ↑ | F-10 ↑ | CD x1e4 ↓ |\n|---|---:|---:|---:|\n"
    for name, v in PAPER_OBMAN.items():
        text += f"| {name} | {v['f@5mm']:.2f} | {v['f@10mm']:.2f} | {v['cd_x1e4']:.2f} |\n"
    print(text, end="")
    if args.markdown:
        with atomic_path(Path(args.markdown)) as tmp:
            tmp.write_text(text)
    if args.output:
        with atomic_path(Path(args.output)) as tmp:
            tmp.write_bytes(render_chart(summaries, args.title))
        print(f"\nchart: {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
