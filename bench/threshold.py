"""Scores of a DDF model's point cloud at each visibility threshold on a dataset split.

    python bench/threshold.py --checkpoint core/ddfho/models/default.pt --data data/synth4k \
        --split test --limit 64 --quality draft --work runs/threshold-test [--show 0.8,0.9]

Runs :func:`ddfho.calibration.calibrate` (the rays reconstruction asks, the true object cast
on them, points F@5/10mm, precision@5mm and the false-to-true hit ratio within 1 cm at each
candidate threshold; resumable through --work) and prints, as Markdown, the overall row of
each threshold and, for the thresholds in --show (default: 0.8 and the best one), the
per-category rows. Nothing is stored in the checkpoint (``ddfho calibrate`` does that). With
--split test it measures a threshold chosen elsewhere; it is not for choosing one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    from ddfho.calibration import DEFAULT_THRESHOLD, calibrate
    from ddfho.io_utils import atomic_path
    from ddfho.quality import QUALITIES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int)
    ap.add_argument("--quality", default="draft", choices=QUALITIES)
    ap.add_argument("--work", required=True, help="folder for resumable rows and the result (result.json)")
    ap.add_argument("--show", default="", help="comma-separated thresholds to break down per category")
    args = ap.parse_args()

    record = calibrate(args.checkpoint, args.data, split=args.split, levels=(args.quality,), limit=args.limit,
                       work=Path(args.work), progress=True)
    with atomic_path(Path(args.work) / "result.json") as tmp:
        tmp.write_text(json.dumps(record, indent=1))
    table = record["tables"][args.quality]
    best = record["visibility_threshold"][args.quality]
    print(f"{record['samples']} {args.split} samples of {record['data']}, {args.quality}, {record['seconds']:.0f} s; "
          f"best mean points F@5mm at {best:g}")
    print("\n| threshold | points F@5mm | F@10mm | precision@5mm | false/true hits within 1 cm |")
    print("|---|---|---|---|---|")
    for t, row in table.items():
        print(f"| {t} | {row['f@5mm']:.3f} | {row['f@10mm']:.3f} | {row['precision@5mm']:.3f} | "
              f"{row['false_per_true_1cm']:.2f} |")
    show = [float(x) for x in args.show.split(",") if x.strip()] or [DEFAULT_THRESHOLD, best]
    for t in show:
        cats = table[f"{t:g}"]["categories"]
        print(f"\nthreshold {t:g}:\n\n| category | samples | points F@5mm | precision@5mm | false/true within 1 cm |")
        print("|---|---|---|---|---|")
        for cat, c in cats.items():
            print(f"| {cat} | {c['samples']} | {c['f@5mm']:.3f} | {c['precision@5mm']:.3f} | "
                  f"{c['false_per_true_1cm']:.2f} |")


if __name__ == "__main__":
    main()
