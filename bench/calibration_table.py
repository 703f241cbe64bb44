"""Points scores of calibrated models on a scoring split, each read at its own val threshold.

    .venv/bin/python bench/calibration_table.py NAME:VAL_CK:TEST_CK [NAME:VAL_CK:TEST_CK ...]

VAL_CK is a checkpoint ``ddfho calibrate --split val`` wrote (its draft threshold is the
one the model ships with); TEST_CK is the same model scored by ``ddfho calibrate --split
test`` (only its tables are read: the threshold it would pick on test is ignored).
Prints a markdown row per model (val threshold, F@5mm, F@10mm, precision@5mm, false-to-
true hits within 1 cm, and F@5mm / false-to-true at 0.8) and a per-category table
(F@5mm / precision@5mm / false-to-true), as in docs/BENCHMARKS.md (issue 17).
"""

from __future__ import annotations

import sys

from ddfho.checkpoint import read_checkpoint


def _row(table: dict, threshold: float) -> dict:
    return next(v for k, v in table.items() if abs(float(k) - float(threshold)) < 1e-9)


def main(specs: list[str]) -> int:
    if not specs:
        print(__doc__)
        return 2
    scored = {}
    print("| model | val thr | F@5 | F@10 | P@5 | false/true 1 cm | F@5 at 0.8 | false/true at 0.8 |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for spec in specs:
        name, val_ck, test_ck = spec.split(":")
        t = read_checkpoint(val_ck)["extra"]["calibration"]["visibility_threshold"]["draft"]
        table = read_checkpoint(test_ck)["extra"]["calibration"]["tables"]["draft"]
        r, r8 = _row(table, t), _row(table, 0.8)
        scored[name] = r
        print(f"| {name} | {t:g} | {r['f@5mm']:.3f} | {r['f@10mm']:.3f} | {r['precision@5mm']:.3f} | "
              f"{r['false_per_true_1cm']:.2f} | {r8['f@5mm']:.3f} | {r8['false_per_true_1cm']:.2f} |")
    first = next(iter(scored.values()))["categories"]
    print("\n| category (samples) | " + " | ".join(f"{n} F@5 / P@5 / false:true" for n in scored) + " |")
    print("|---|" + "---|" * len(scored))
    for cat in sorted(first):
        cells = [f"{r['categories'][cat]['f@5mm']:.3f} / {r['categories'][cat]['precision@5mm']:.3f} / "
                 f"{r['categories'][cat]['false_per_true_1cm']:.2f}" for r in scored.values()]
        print(f"| {cat} ({first[cat]['samples']}) | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
