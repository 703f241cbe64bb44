"""Evaluation reports: per-sample metrics -> overall and per-category means, written as
``report.json``, ``report.md`` (Markdown tables with the paper's ObMan figures for
reference) and ``report.png`` (grouped bar chart of F@5mm / F@10mm per category).

Per-sample results are dicts with a ``category`` (any string; missing -> ``"unknown"``)
and metric values, e.g. the output of :func:`ddfho.metrics.evaluate_points`.  Every
numeric value is averaged, except counts (keys starting with ``n_``) and ``id``.

Chamfer distance is ``inf`` for an empty prediction.  Means of ``cd`` / ``cd_x1e4``
are taken over the samples with a finite value, and ``n_cd_inf`` counts the others
(their F-scores, 0, are part of the F means).  Non-finite numbers are written to
JSON as ``null``.  All files are written atomically, after all of them are rendered.
"""

from __future__ import annotations

import io
import json
import math
import numbers
import os
from pathlib import Path

from ddfho.errors import DdfhoError
from ddfho.io_utils import atomic_path

__all__ = ["PAPER_OBMAN", "PAPER_ABLATION_OBMAN", "PAPER_NOISE_OBMAN", "PAPER_TABLES", "summarise", "compare_methods",
           "write_report", "render_chart"]

#: ObMan test figures from the paper (F-5, F-10, CD x 1e4), for reference only.
PAPER_OBMAN = {
    "DDF-HO (paper)": {"f@5mm": 0.55, "f@10mm": 0.67, "cd_x1e4": 0.14},
    "IHOI (paper)": {"f@5mm": 0.42, "f@10mm": 0.63, "cd_x1e4": 1.02},
}
#: The paper's ablation table on ObMan (its Table 4), cumulative: each row adds one part.
#: Our ablations leave one part out of the full model instead; "no SYM" is its third row.
PAPER_ABLATION_OBMAN = {
    "SDF baseline (IHOI, paper)": {"f@5mm": 0.42, "f@10mm": 0.63, "cd_x1e4": 1.02},
    "DDF, no RFA, no IHF, no SYM (paper)": {"f@5mm": 0.45, "f@10mm": 0.60, "cd_x1e4": 0.22},
    "+ RFA (paper)": {"f@5mm": 0.50, "f@10mm": 0.64, "cd_x1e4": 0.17},
    "+ RFA + IHF, i.e. no SYM (paper)": {"f@5mm": 0.55, "f@10mm": 0.67, "cd_x1e4": 0.14},
    "+ RFA + IHF + SYM, the full model (paper)": {"f@5mm": 0.57, "f@10mm": 0.68, "cd_x1e4": 0.13},
}
#: The paper's hand-pose noise table on ObMan (its Table 5), the rows from the true pose.
PAPER_NOISE_OBMAN = {
    "true pose (paper)": {"f@5mm": 0.59, "f@10mm": 0.70, "cd_x1e4": 0.10},
    "true pose + sigma 0.1 (paper)": {"f@5mm": 0.58, "f@10mm": 0.69, "cd_x1e4": 0.11},
    "true pose + sigma 0.5 (paper)": {"f@5mm": 0.51, "f@10mm": 0.63, "cd_x1e4": 0.16},
}
#: The paper's reference rows by table name (``bench/compare.py --paper``).
PAPER_TABLES = {"main": PAPER_OBMAN, "ablation": PAPER_ABLATION_OBMAN, "noise": PAPER_NOISE_OBMAN}

_SKIP = {"category", "id", "sample_id", "name"}
_COLUMNS = (("f@5mm", "F-5"), ("f@10mm", "F-10"), ("cd_x1e4", "CD x1e4"))


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _mean(values: list[float], key: str) -> tuple[float, int]:
    """Mean and number of non-finite values dropped (CD only; others keep inf/nan)."""
    if key in ("cd", "cd_x1e4"):
        finite = [v for v in values if math.isfinite(v)]
        dropped = len(values) - len(finite)
        return (sum(finite) / len(finite) if finite else math.nan), dropped
    return (sum(values) / len(values) if values else math.nan), 0


def _aggregate(rows: list[dict], keys: list[str]) -> dict:
    out: dict = {"count": len(rows)}
    for k in keys:
        vals = [float(r[k]) for r in rows if k in r and r[k] is not None]
        if vals:
            out[k], _ = _mean(vals, k)
    if any(k in keys for k in ("cd", "cd_x1e4")):
        out["n_cd_inf"] = sum(
            1 for r in rows if any(r.get(k) is not None and not math.isfinite(float(r[k])) for k in ("cd", "cd_x1e4"))
        )
    return out


def summarise(results) -> dict:
    """Overall and per-category means (and counts) of per-sample metric dicts.

    Returns ``{"count", "metrics", "overall": {metric: mean, "count", "n_cd_inf"},
    "per_category": {category: {...}}}``, categories sorted by name.
    """
    results = list(results)
    if not results:
        raise DdfhoError("no per-sample results to summarise; evaluate at least one sample")
    keys: list[str] = []
    for i, r in enumerate(results):
        if not isinstance(r, dict):
            raise DdfhoError(f"result {i} is a {type(r).__name__}, not a dict of metric values")
        for k, v in r.items():
            if k in _SKIP or k.startswith("n_") or k in keys:
                continue
            if _is_number(v):
                keys.append(k)
    by_cat: dict[str, list[dict]] = {}
    for r in results:
        by_cat.setdefault(str(r.get("category") or "unknown"), []).append(r)
    return {
        "count": len(results),
        "metrics": keys,
        "overall": _aggregate(results, keys),
        "per_category": {c: _aggregate(by_cat[c], keys) for c in sorted(by_cat)},
    }


def _fmt(v, digits: int = 3) -> str:
    if v is None:
        return "–"
    v = float(v)
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}"


def _row(label: str, stats: dict, with_count: bool = True) -> str:
    cells = [label] + [_fmt(stats.get(k)) for k, _ in _COLUMNS]
    if with_count:
        cells.append(str(stats.get("count", "")))
    return "| " + " | ".join(cells) + " |"


def compare_methods(summaries: dict) -> str:
    """Markdown: one table of overall figures (a row per method) and one per-category
    table of F-5 / F-10 / CD x1e4 for every method side by side."""
    if not summaries:
        raise DdfhoError("compare_methods needs at least one {name: summary}")
    lines = ["| Method | F-5 ↑ | F-10 ↑ | CD x1e4 ↓ | Count |", "|---|---:|---:|---:|---:|"]
    for name, s in summaries.items():
        lines.append(_row(name, s["overall"]))
    cats = sorted({c for s in summaries.values() for c in s.get("per_category", {})})
    if cats:
        names = list(summaries)
        head = ["Category"] + [f"{n} {lab}" for n in names for _, lab in _COLUMNS]
        lines += ["", "| " + " | ".join(head) + " |", "|---" + "|---:" * (len(head) - 1) + "|"]
        for c in cats:
            cells = [c]
            for n in names:
                st = summaries[n].get("per_category", {}).get(c, {})
                cells += [_fmt(st.get(k)) for k, _ in _COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _markdown(summary: dict, title: str, name: str, methods: dict, extra_md: str | None = None) -> str:
    ov = summary["overall"]
    out = [f"# {title}", "", f"{summary['count']} samples. CD is the IHOI Chamfer distance "
           "(mean squared nearest-neighbour distance both ways, metres², hand frame) × 1e4, "
           "i.e. cm² (the paper labels it mm); F-5 / F-10 are F-scores at 5 mm / 10 mm.", ""]
    if ov.get("n_cd_inf"):
        out += [f"{ov['n_cd_inf']} sample(s) had an empty prediction: F = 0 is included, "
                "CD (infinite) is left out of the CD means.", ""]
    out += ["## Overall and per category", "", "| Split | F-5 ↑ | F-10 ↑ | CD x1e4 ↓ | Count |",
            "|---|---:|---:|---:|---:|", _row("**overall**", ov)]
    out += [_row(c, st) for c, st in summary["per_category"].items()]
    if extra_md:
        out += ["", extra_md.rstrip("\n")]
    out += ["", "## Methods", "", compare_methods({name: summary, **methods}).rstrip("\n"), ""]
    out += ["## Paper (ObMan test set, for reference)", "", "| Method | F-5 ↑ | F-10 ↑ | CD x1e4 ↓ |",
            "|---|---:|---:|---:|"]
    out += [_row(n, v, with_count=False) for n, v in PAPER_OBMAN.items()]
    return "\n".join(out) + "\n"


_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]


def _lighter(c, t=0.45):
    return tuple(int(v + (255 - v) * t) for v in c)


def render_chart(summaries: dict, title: str = "") -> bytes:
    """PNG bytes: grouped bars of F@5mm (solid) and F@10mm (light) per category
    (``overall`` first), one colour per method."""
    from PIL import Image, ImageDraw, ImageFont

    names = list(summaries)
    groups = ["overall"] + sorted({c for s in summaries.values() for c in s.get("per_category", {})})
    bars_per_group = 2 * len(names)
    bar_w, gap = 14, 26
    left, right, top, bottom = 60, 20, 50, 90
    plot_h = 320
    group_w = bars_per_group * bar_w + gap
    width = max(480, left + right + len(groups) * group_w)
    legend_h = 20 * (len(names) + 1)
    height = top + plot_h + bottom + legend_h
    img = Image.new("RGB", (width, height), "white")
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default(13)
    small = ImageFont.load_default(11)
    d.text((left, 15), title or "F-score per category", fill="black", font=font)
    y0 = top + plot_h
    for i in range(6):  # 0.0 .. 1.0 gridlines
        v = i / 5
        y = y0 - v * plot_h
        d.line([(left, y), (width - right, y)], fill=(225, 225, 225))
        d.text((left - 30, y - 7), f"{v:.1f}", fill="black", font=small)
    d.line([(left, top), (left, y0)], fill="black")
    d.line([(left, y0), (width - right, y0)], fill="black")
    for gi, g in enumerate(groups):
        x = left + gap // 2 + gi * group_w
        for mi, n in enumerate(names):
            s = summaries[n]
            st = s["overall"] if g == "overall" else s.get("per_category", {}).get(g, {})
            for ki, key in enumerate(("f@5mm", "f@10mm")):
                v = st.get(key)
                col = _PALETTE[mi % len(_PALETTE)]
                col = col if ki == 0 else _lighter(col)
                bx = x + (2 * mi + ki) * bar_w
                if v is not None and math.isfinite(float(v)):
                    v = min(max(float(v), 0.0), 1.0)
                    d.rectangle([bx, y0 - v * plot_h, bx + bar_w - 2, y0], fill=col)
        label = g if len(g) <= 14 else g[:13] + "…"
        d.text((x, y0 + 8), label, fill="black", font=small)
    ly = y0 + bottom - 40
    for mi, n in enumerate(names):
        col = _PALETTE[mi % len(_PALETTE)]
        d.rectangle([left, ly, left + 12, ly + 12], fill=col)
        d.rectangle([left + 14, ly, left + 26, ly + 12], fill=_lighter(col))
        d.text((left + 34, ly - 1), f"{n}: F@5mm (dark), F@10mm (light)", fill="black", font=small)
        ly += 20
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) or type(x).__name__.startswith("float"):
        x = float(x)
        return x if math.isfinite(x) else None
    if type(x).__name__.startswith("int") and not isinstance(x, bool):
        return int(x)
    return x


def write_report(out_dir: str | os.PathLike, summary: dict, title: str = "Evaluation",
                 methods: dict | None = None, name: str = "ours", extra: dict | None = None,
                 extra_md: str | None = None) -> dict:
    """Write ``report.json``, ``report.md`` and ``report.png`` into ``out_dir``.

    ``summary`` is :func:`summarise` output for the method ``name``; ``methods``
    optionally maps other method names to their summaries (shown side by side).
    ``extra``: more top-level entries of ``report.json`` (e.g. ``hand_detection``);
    ``extra_md``: a Markdown section added to ``report.md`` after the overall table.
    Everything is rendered first, then each file is written atomically.  Returns
    ``{"json": Path, "md": Path, "png": Path}``.
    """
    methods = dict(methods or {})
    if name in methods:
        raise DdfhoError(f"method name '{name}' is used twice; give the main method another name")
    for n, s in {name: summary, **methods}.items():
        if not isinstance(s, dict) or "overall" not in s:
            raise DdfhoError(f"summary for '{n}' is not a summarise() result; call ddfho.reports.summarise first")
    payload = {"title": title, "name": name, "summary": summary, "methods": methods, "paper_obman": PAPER_OBMAN}
    for key, value in (extra or {}).items():
        if key in payload:
            raise DdfhoError(f"report entry '{key}' is already part of every report; give the extra entry another name")
        payload[key] = value
    js = json.dumps(_jsonable(payload), indent=2, allow_nan=False) + "\n"
    md = _markdown(summary, title, name, methods, extra_md)
    png = render_chart({name: summary, **methods}, title)
    out = Path(out_dir)
    paths = {"json": out / "report.json", "md": out / "report.md", "png": out / "report.png"}
    for key, data in (("json", js.encode()), ("md", md.encode()), ("png", png)):
        with atomic_path(paths[key]) as tmp:
            tmp.write_bytes(data)
    return paths
