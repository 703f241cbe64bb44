"""How the Blender add-on feels: time for the operator's invoke work (checking the
scene's inputs and starting the worker), time to the first progress event, number
of progress events, and seconds until the mesh is in the scene (bpy module, real
worker process).

    .venv/bin/python bench/addon.py --checkpoint CK [--quality draft|normal] [--n 3]

The invoke work is what runs before Blender gets control back; everything after it
happens in the worker while Blender keeps handling events.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # ddfho_addon/ sits at the top of the checkout


def one_run(checkpoint: str, quality: str, photo: Path) -> dict:
    import bpy  # before addon_utils, which lives in Blender's own modules

    import addon_utils
    from ddfho_addon.operators_reconstruct import finish_job, prepare_job, update_status

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("ddfho_addon", default_set=True)
    prefs = bpy.context.preferences.addons["ddfho_addon"].preferences
    prefs.worker_python, prefs.checkpoint = sys.executable, checkpoint
    bpy.ops.ddfho.set_reference(filepath=str(photo), focal_px=240.0)
    bpy.ops.ddfho.add_hand(preset="wrap", distance=0.45)
    bpy.context.scene.ddfho.quality = quality
    t0 = time.monotonic()
    job = prepare_job(bpy.context)
    started = time.monotonic()
    while not update_status(bpy.context, job):  # what the modal timer does every 0.1 s
        time.sleep(0.1)
    result, _, message = finish_job(bpy.context, job)
    done = time.monotonic()
    progress = [e["arrived"] for e in job.events if e["type"] == "progress"]
    addon_utils.disable("ddfho_addon", default_set=True)
    return {"ok": result == {"FINISHED"}, "message": message, "invoke_ms": 1000 * (started - t0),
            "first_progress_s": progress[0] - started if progress else float("nan"),
            "events": len(progress), "total_s": done - t0}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--quality", default="draft")
    p.add_argument("--n", type=int, default=3)
    args = p.parse_args()
    from PIL import Image

    photo = Path(tempfile.mkdtemp()) / "photo.png"
    Image.fromarray(np.full((256, 256, 3), 128, np.uint8)).save(photo)
    runs = [one_run(str(Path(args.checkpoint).resolve()), args.quality, photo) for _ in range(args.n)]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"load {os.getloadavg()[0]:.1f}; quality {args.quality}")
    for r in runs:
        print(f"  {'ok ' if r['ok'] else 'FAIL'} invoke {r['invoke_ms']:.1f} ms, first progress "
              f"{r['first_progress_s']:.2f} s, {r['events']} progress events, mesh in scene after "
              f"{r['total_s']:.2f} s  {'' if r['ok'] else r['message']}")
    for key in ("invoke_ms", "first_progress_s", "total_s"):
        print(f"median {key}: {statistics.median(r[key] for r in runs):.3f}")


if __name__ == "__main__":
    main()
