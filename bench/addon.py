"""How the Blender add-on feels: for N reconstructions in a row in one Blender session
(an artist adjusting the hand and reconstructing again), the time for the operator's
invoke work (checking the scene's inputs and handing the request to the worker), to
the first progress event, and until the mesh is in the scene; which worker process
served each and whether it loaded the model; then the idle worker's memory (bpy
module, real worker process).

    .venv/bin/python bench/addon.py [--checkpoint CK] [--quality draft|normal] [--n 3]

The invoke work is what runs before Blender gets control back; everything after it
happens in the worker while Blender keeps handling events.  The first run starts the
worker (interpreter, torch, the model); later runs reuse it.  Without --checkpoint:
the default model.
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


def _rss_mb(pid: int | None) -> float:
    """Resident memory of a process in MB (Linux /proc), NaN when unknown."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except (OSError, TypeError, ValueError):
        pass
    return float("nan")


def session(checkpoint: str, quality: str, photo: Path, n: int) -> tuple[list[dict], float]:
    """N reconstructions in one add-on session; (runs, idle worker RSS in MB)."""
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
    runs, pid = [], None
    for _ in range(n):
        t0 = time.monotonic()
        job = prepare_job(bpy.context)
        started = time.monotonic()
        while not update_status(bpy.context, job):  # what the modal timer does every 0.1 s
            time.sleep(0.1)
        pid = getattr(job, "worker_pid", None)
        result = getattr(job, "result", None) or {}
        outcome, _, message = finish_job(bpy.context, job)
        done = time.monotonic()
        progress = [e["arrived"] for e in job.events if e["type"] == "progress"]
        runs.append({"ok": outcome == {"FINISHED"}, "message": message, "invoke_ms": 1000 * (started - t0),
                     "first_progress_s": progress[0] - started if progress else float("nan"),
                     "events": len(progress), "total_s": done - t0, "pid": pid,
                     "model_loaded": result.get("model_loaded")})
    time.sleep(1.0)
    rss = _rss_mb(pid)  # the warm worker, idle, its model loaded (a one-shot worker is gone: NaN)
    addon_utils.disable("ddfho_addon", default_set=True)
    return runs, rss


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", help="default: the installed default model")
    p.add_argument("--quality", default="draft")
    p.add_argument("--n", type=int, default=3)
    args = p.parse_args()
    from PIL import Image

    from ddfho.default_model import resolve_checkpoint

    checkpoint = str(resolve_checkpoint(args.checkpoint).resolve())
    photo = Path(tempfile.mkdtemp()) / "photo.png"
    Image.fromarray(np.full((256, 256, 3), 128, np.uint8)).save(photo)
    runs, rss = session(checkpoint, args.quality, photo, args.n)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"load {os.getloadavg()[0]:.1f}; quality {args.quality}; checkpoint {checkpoint}")
    for k, r in enumerate(runs, 1):
        print(f"  run {k}: {'ok ' if r['ok'] else 'FAIL'} invoke {r['invoke_ms']:.1f} ms, first progress "
              f"{r['first_progress_s']:.2f} s, {r['events']} progress events, mesh in scene after "
              f"{r['total_s']:.2f} s; worker {r['pid']}, model loaded: {r['model_loaded']}  "
              f"{'' if r['ok'] else r['message']}")
    later = [r["total_s"] for r in runs[1:]]
    if later:
        print(f"first {runs[0]['total_s']:.2f} s, later median {statistics.median(later):.2f} s "
              f"({statistics.median(later) / runs[0]['total_s']:.2f} of the first)")
    print(f"idle worker memory (RSS): {rss:.0f} MB")


if __name__ == "__main__":
    main()
