"""Side-by-side figures of evaluated methods (e.g. DDF-HO against the SDF baseline,
ablations, pose noise), from the ``report.json`` files ``ddfho evaluate`` writes.

    .venv/bin/python bench/compare.py --report "DDF-HO=runs/ddf/eval" --report "SDF=runs/sdf/eval" \\
        [--report "DDF-HO points=runs/ddf/eval#DDF-HO (DDF points)"] [--baseline SDF] [-o docs/images/ddf_vs_sdf.png]

Prints Markdown: overall F-5 / F-10 / CD x1e4 per method with the paper's ObMan rows
for reference (``--paper``: its main table, its ablation table or its pose-noise table), and
the per-category table; writes the per-category chart.  With
``--baseline NAME``, also each other method's paired differences against that one,
sample by sample, with bootstrap intervals (:mod:`ddfho.metrics.paired`; the reports'
``samples.csv``, the mesh columns, or the points columns for "#... (DDF points)").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _parse(spec: str) -> tuple[str, Path, str]:
    """"NAME=DIR_OR_report.json[#METHOD]" -> (name, report.json path, method or "")."""
    name, sep, where = spec.partition("=")
    if not sep:
        raise SystemExit(f"--report '{spec}' must look like NAME=DIR")
    where, _, method = where.partition("#")
    path = Path(where)
    return name, (path / "report.json" if path.is_dir() else path), method


def load_summaries(specs: list[str]) -> dict:
    """{name: summary} from "NAME=DIR_OR_report.json[#METHOD]" specs: the report's mesh
    summary, or with #METHOD one of its other methods (e.g. "DDF-HO (DDF points)")."""
    out = {}
    for spec in specs:
        name, path, method = _parse(spec)
        if not path.is_file():
            raise SystemExit(f"no report at {path}; run `ddfho evaluate ... --out DIR` first")
        report = json.loads(path.read_text())
        others = report.get("methods", {})
        if method and method not in others:
            raise SystemExit(f"{path} has no method '{method}' (it has: {', '.join(others) or 'none'})")
        out[name] = report["methods"][method] if method else report["summary"]
    return out


def paired_tables(specs: list[str], baseline: str, seed: int = 0) -> str:
    """Markdown: every other report's paired differences against ``baseline``."""
    from ddfho.errors import DdfhoError
    from ddfho.metrics.paired import paired_differences, paired_markdown, read_sample_rows

    rows = {}
    for spec in specs:
        name, path, method = _parse(spec)
        source = "points" if method.endswith("(DDF points)") else "mesh"
        try:
            rows[name] = read_sample_rows(path.parent, source)
        except DdfhoError as e:
            raise SystemExit(f"--report '{spec}': {e}") from None
    if baseline not in rows:
        raise SystemExit(f"--baseline '{baseline}' is not one of the reports ({', '.join(rows)})")
    parts = []
    for name in rows:
        if name != baseline:
            try:
                parts.append(paired_markdown(name, baseline, paired_differences(rows[name], rows[baseline], seed=seed)))
            except DdfhoError as e:
                raise SystemExit(f"{name} against {baseline}: {e}") from None
    return "\n".join(parts)


def main(argv=None) -> int:
    from ddfho.reports import PAPER_TABLES, compare_methods, render_chart
    from ddfho.io_utils import atomic_path

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--report", action="append", required=True, metavar="NAME=DIR")
    p.add_argument("-o", "--output", help="chart PNG")
    p.add_argument("--title", default="")
    p.add_argument("--markdown", help="also write the tables to this file")
    p.add_argument("--baseline", metavar="NAME", help="also print the others' paired differences against this report")
    p.add_argument("--paper", choices=sorted(PAPER_TABLES), default="main",
                   help="which of the paper's ObMan tables to show for reference (default: its main table)")
    args = p.parse_args(argv)
    summaries = load_summaries(args.report)
    text = compare_methods(summaries)
    text += "\n| Paper, ObMan test (reference) | F-5 ↑ | F-10 ↑ | CD x1e4 ↓ |\n|---|---:|---:|---:|\n"
    for name, v in PAPER_TABLES[args.paper].items():
        text += f"| {name} | {v['f@5mm']:.2f} | {v['f@10mm']:.2f} | {v['cd_x1e4']:.2f} |\n"
    if args.baseline:
        text += "\n" + paired_tables(args.report, args.baseline)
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
