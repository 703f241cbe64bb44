"""Hand detection and fitting on rendered samples: detection rate, share of each
detector stage, keypoint errors of the fitted hand against the true hand.

    .venv/bin/python bench/handpose.py data/hd24 [--limit N] [--split test] [--side right] [--no-net]
                                       [--json out.json]

Runs exactly what ``ddfho hand detect --image S/rgb.png --camera cam.json`` runs (the
camera K of the sample's metadata) on every finished sample.  Errors: mean over the 21
keypoints, root-relative (both hands' wrists at the origin) and absolute, millimetres;
2-D: detected landmarks against the true 2-D keypoints, pixels.  The same run also
reports "MediaPipe only": what the chain's MediaPipe stages found before the keypoint
net (``HandDetector.last_mediapipe``), fitted as the chain without the net fits it
(the same as ``--no-net``, without running MediaPipe twice).  ``--no-net`` leaves
the keypoint net out (MediaPipe's stages only, the chain before stage "keypoint net");
``--split`` keeps the samples of one split (meta.json "split"), in index order.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data")
    ap.add_argument("--limit", type=int)
    ap.add_argument("--side", choices=("right", "left"), help="tell the detector which hand (default: its own guess)")
    ap.add_argument("--json", help="write the per-sample rows here")
    ap.add_argument("--split", help="only samples of this split (meta.json 'split')")
    ap.add_argument("--no-net", action="store_true", help="MediaPipe's stages only (no keypoint net)")
    args = ap.parse_args(argv)

    from ddfho.data.transforms import load_rgb
    from ddfho.errors import DdfhoError
    from ddfho.handpose.detect import STAGES, HandDetector
    from ddfho.handpose.fit import fit_hand
    from ddfho.handpose.photo import pose_record

    samples = sorted(p for p in (Path(args.data) / "samples").iterdir()
                     if (p / "meta.json").is_file() and (p / "rays.npz").is_file())
    if args.split:
        samples = [p for p in samples if json.loads((p / "meta.json").read_text()).get("split") == args.split]
    samples = samples[: args.limit] if args.limit else samples
    detector = HandDetector(keypoint_net=False) if args.no_net else HandDetector()
    rows = []
    t0 = time.perf_counter()
    for s in samples:
        meta = json.loads((s / "meta.json").read_text())
        K = np.asarray(meta["camera"]["K"])
        true3, true2 = np.asarray(meta["hand"]["keypoints_3d"]), np.asarray(meta["hand"]["keypoints_2d"])
        row = {"sample": s.name, "found": False}
        t = time.perf_counter()
        try:
            rec = pose_record(load_rgb(s / "rgb.png"), K, side=args.side, detector=detector)
        except DdfhoError as exc:
            row["error"] = str(exc)
        else:
            k3 = np.asarray(rec["keypoints_3d"])
            det2 = np.asarray(rec["detector"]["detected_keypoints_2d"])
            row.update(found=True, stage=rec["detector"]["stage"], keypoints_from=rec["detector"]["keypoints_from"],
                       side=rec["side"], confidence=rec["confidence"],
                       rootrel_mm=1e3 * float(np.linalg.norm((k3 - k3[0]) - (true3 - true3[0]), axis=1).mean()),
                       abs_mm=1e3 * float(np.linalg.norm(k3 - true3, axis=1).mean()),
                       detected_2d_px=float(np.linalg.norm(det2 - true2, axis=1).mean()),
                       fit_reprojection_px=rec["detector"]["reprojection_px"])
        row["seconds"] = time.perf_counter() - t
        mp = detector.last_mediapipe
        row["mediapipe_found"] = mp is not None
        if mp is not None and row.get("keypoints_from") == "mediapipe":  # the chain's own fit of them
            row["mediapipe_rootrel_mm"] = row["rootrel_mm"]
        elif mp is not None and not args.no_net:
            k3 = fit_hand(mp.keypoints_2d, K, world=mp.world, side=mp.side).keypoints_3d
            row["mediapipe_rootrel_mm"] = 1e3 * float(np.linalg.norm((k3 - k3[0]) - (true3 - true3[0]), axis=1).mean())
        rows.append(row)
        print(json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in row.items()}), flush=True)
    found = [r for r in rows if r["found"]]
    n = len(rows)
    stages = {st: sum(r.get("stage") == st for r in found) for st in STAGES}
    net_kp = sum(r.get("keypoints_from") == "keypoint net" for r in found)
    med = lambda k: float(np.median([r[k] for r in found])) if found else float("nan")  # noqa: E731
    mean = lambda k: float(np.mean([r[k] for r in found])) if found else float("nan")  # noqa: E731
    print(f"\n{args.data}: {len(found)}/{n} samples with a hand found ({100 * len(found) / max(n, 1):.0f} %); "
          f"stages {stages}; keypoints from the keypoint net {net_kp}; "
          f"right-hand labels {sum(r['side'] == 'right' for r in found)}")
    within = sum(r["rootrel_mm"] <= 15.0 for r in found)
    print(f"root-relative keypoint error: mean {mean('rootrel_mm'):.1f} mm, median {med('rootrel_mm'):.1f} mm, "
          f"{within}/{n} samples found and within 15 mm; absolute: median {med('abs_mm'):.1f} mm; "
          f"detected 2-D: median {med('detected_2d_px'):.1f} px; {(time.perf_counter() - t0) / max(n, 1):.1f} s/sample")
    mp_rows = [r for r in rows if "mediapipe_rootrel_mm" in r]
    if mp_rows:
        e = np.array([r["mediapipe_rootrel_mm"] for r in mp_rows])
        print(f"MediaPipe only (its stages, no keypoint net): {len(mp_rows)}/{n} found, root-relative error mean "
              f"{e.mean():.1f} mm, median {np.median(e):.1f} mm, {int((e <= 15).sum())}/{n} within 15 mm")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
