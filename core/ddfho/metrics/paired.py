"""Paired differences between two methods scored on the same samples, with percentile
bootstrap intervals (issue 15's "DDF-HO ahead of the SDF baseline, with paired bootstrap
intervals").

Each method's per-sample rows are dicts with an ``index`` (the sample), a ``category``
and metric values (the ``samples.csv`` that ``ddfho evaluate --out DIR`` writes, one
column prefix per source: ``mesh_`` or ``points_``).  Samples are paired by index; the
difference is ``method - baseline`` per sample, so for F-scores a positive difference
favours the method and for Chamfer distance a negative one does.  The interval resamples
the paired samples with replacement (``draws`` times, seeded, so a rerun prints the same
figures) and takes the percentiles of the mean difference.  A sample whose Chamfer
distance is infinite for either method (no prediction) is left out of that metric's
pairs and counted; its F-scores (0) stay in.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError

#: Metrics compared, with the direction that is better.
METRICS = (("f@5mm", "F-5", +1), ("f@10mm", "F-10", +1), ("cd_x1e4", "CD x1e4", -1))
DRAWS = 10_000
LEVEL = 0.95


def read_sample_rows(report_dir, source: str = "mesh") -> list[dict]:
    """Per-sample rows of ``report_dir/samples.csv`` for one source ("mesh" or "points"):
    ``[{"index": int, "category": str, "f@5mm": float, ...}]`` (the prefix stripped)."""
    path = Path(report_dir)
    path = path / "samples.csv" if path.is_dir() else path
    if not path.is_file():
        raise DdfhoError(f"no per-sample table at {path}; run `ddfho evaluate ... --out DIR` first")
    prefix = source + "_"
    rows = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            if "index" not in r:
                raise DdfhoError(f"{path} has no 'index' column; it was not written by `ddfho evaluate`")
            row = {"index": int(r["index"]), "category": r.get("category") or "unknown"}
            for k, v in r.items():
                if k.startswith(prefix) and v not in ("", None):
                    row[k[len(prefix):]] = float(v)
            rows.append(row)
    if not rows or not any(len(r) > 2 for r in rows):
        raise DdfhoError(f"{path} has no '{prefix}*' columns (source '{source}')")
    return rows


def _bootstrap_interval(diffs: np.ndarray, rng: np.random.Generator, draws: int, level: float) -> tuple[float, float]:
    means = np.empty(draws)
    for start in range(0, draws, 1000):  # chunks keep the index array small for large sample counts
        stop = min(draws, start + 1000)
        means[start:stop] = diffs[rng.integers(0, len(diffs), (stop - start, len(diffs)))].mean(1)
    lo, hi = np.percentile(means, [100 * (1 - level) / 2, 100 * (1 + level) / 2])
    return float(lo), float(hi)


def _compare(a: dict, b: dict, indices: list[int], seed: int, draws: int, level: float) -> dict:
    out: dict = {"count": len(indices)}
    for key, _, better in METRICS:
        pairs = [(a[i][key], b[i][key]) for i in indices if key in a[i] and key in b[i]]
        finite = [(x, y) for x, y in pairs if math.isfinite(x) and math.isfinite(y)]
        if not finite:
            continue
        d = np.array([x - y for x, y in finite])
        rng = np.random.default_rng(seed)
        lo, hi = _bootstrap_interval(d, rng, draws, level)
        out[key] = {
            "method": float(np.mean([x for x, _ in finite])), "baseline": float(np.mean([y for _, y in finite])),
            "difference": float(d.mean()), "low": lo, "high": hi, "pairs": len(finite),
            "dropped": len(pairs) - len(finite),
            "method_better_share": float(np.mean(better * d > 0)),
            "method_ahead": bool(lo > 0 if better > 0 else hi < 0),
        }
    return out


def paired_differences(method_rows: list[dict], baseline_rows: list[dict], seed: int = 0, draws: int = DRAWS,
                       level: float = LEVEL) -> dict:
    """``{"overall": {...}, "per_category": {category: {...}}}``, each with ``count`` (paired
    samples) and per metric of :data:`METRICS`: the two means, ``difference`` (method -
    baseline), its ``low`` / ``high`` bootstrap bounds at ``level``, ``pairs``, ``dropped``
    (infinite CD), ``method_better_share`` and ``method_ahead`` (the whole interval on the
    method's side of 0).  Also ``only_method`` / ``only_baseline``: unpaired sample counts.
    """
    if not 0 < level < 1 or draws < 100:
        raise DdfhoError(f"need 0 < level < 1 and at least 100 draws, got level {level}, draws {draws}")
    a = {int(r["index"]): r for r in method_rows}
    b = {int(r["index"]): r for r in baseline_rows}
    common = sorted(set(a) & set(b))
    if not common:
        raise DdfhoError("the two evaluations share no sample: evaluate both on the same split and --limit")
    cats: dict[str, list[int]] = {}
    for i in common:
        cats.setdefault(str(a[i].get("category") or "unknown"), []).append(i)
    return {
        "overall": _compare(a, b, common, seed, draws, level),
        "per_category": {c: _compare(a, b, cats[c], seed, draws, level) for c in sorted(cats)},
        "only_method": len(set(a) - set(b)), "only_baseline": len(set(b) - set(a)), "level": level, "draws": draws,
    }


def paired_markdown(name: str, baseline: str, result: dict) -> str:
    """A Markdown table of :func:`paired_differences`: overall, then per category."""
    pct = round(100 * result["level"])
    head = ["", "pairs"] + [f"{lab} {name} − {baseline} [{pct} % interval]" for _, lab, _ in METRICS]
    lines = [f"Paired differences, {name} − {baseline} (per-sample bootstrap, {result['draws']:,} draws; "
             "F: positive favours the first, CD: negative does; * = the whole interval favours it):", "",
             "| " + " | ".join(head) + " |", "|---" + "|---:" * (len(head) - 1) + "|"]
    for label, st in [("overall", result["overall"]), *result["per_category"].items()]:
        cells = [label, str(st["count"])]
        for key, _, _ in METRICS:
            m = st.get(key)
            cells.append("–" if m is None else
                         f"{m['difference']:+.3f} [{m['low']:+.3f}, {m['high']:+.3f}]{' *' if m['method_ahead'] else ''}")
        lines.append("| " + " | ".join(cells) + " |")
    if result["only_method"] or result["only_baseline"]:
        lines.append(f"\nUnpaired samples left out: {result['only_method']} of {name}, "
                     f"{result['only_baseline']} of {baseline}.")
    return "\n".join(lines) + "\n"
