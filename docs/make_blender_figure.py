"""Make docs/images/blender_result.png: the add-on's result, rendered from the scene.

Runs the artist's workflow headless with the real add-on and a real worker: Set
Reference (a rendered test photo and its K), Add Hand, the photo's hand pose written
onto the armature, Reconstruct; then Cycles renders the scene from the photo's camera
(composited over the photo) and from a three-quarter view.

Which model: ``--checkpoint CK`` (e.g. the default model), or, without one, a DDF-HO
overfit on 8 samples (configs/overfit8.yaml; resumable) whose training samples it
then reconstructs — a demonstration of the workflow, not of generalisation.

    .venv/bin/python docs/make_blender_figure.py --work runs/figure -o docs/images/blender_result.png
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the add-on package ddfho_addon/ sits at the top of the checkout
DDFHO = [sys.executable, "-m", "ddfho.cli"]


def overfit_checkpoint(work: Path, steps: int) -> tuple[Path, Path]:
    """(dataset, checkpoint) of the 8-sample overfit, made or resumed in ``work``."""
    data, run = work / "ds", work / "run"
    subprocess.run([*DDFHO, "synth", "--out", str(data), "--num", "8", "--seed", "11", "--resolution", "128",
                    "--focal", "240", "--samples", "16", "--rays", "20000", "--grasps-per-object", "1", "--quiet"],
                   check=True)
    ck = run / "checkpoints" / "last.pt"
    if not ck.exists() or _step(ck) < steps:
        subprocess.run([*DDFHO, "train", "--config", str(ROOT / "configs" / "overfit8.yaml"), "--data", str(data),
                        "--out", str(run), "--max-steps", str(steps), "--quiet", *(["--resume"] if ck.exists() else [])],
                       check=True)
    return data, ck


def _step(ck: Path) -> int:
    from ddfho.checkpoint import read_checkpoint

    return int(read_checkpoint(ck)["step"])


def build_scene(photo: Path, meta: dict, checkpoint: Path, quality: str, work: Path):
    """The artist's steps through the add-on's operators; returns the result object."""
    import bpy  # before addon_utils, which lives in Blender's own modules

    import addon_utils
    from ddfho_addon import armature

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("ddfho_addon", default_set=True)
    prefs = bpy.context.preferences.addons["ddfho_addon"].preferences
    prefs.worker_python, prefs.checkpoint = sys.executable, str(checkpoint)
    cam_json = work / "camera.json"
    cam_json.write_text(json.dumps({"K": meta["camera"]["K"]}))
    bpy.ops.ddfho.set_reference(filepath=str(photo), camera_file=str(cam_json))
    bpy.ops.ddfho.add_hand(preset="relaxed")
    scene = bpy.context.scene
    hand = {k: meta["hand"][k] for k in ("global_orient", "pose", "transl")}
    armature.write_pose(scene.ddfho.armature, scene.camera, dict(hand, side="right"))
    scene.ddfho.quality = quality
    if bpy.ops.ddfho.reconstruct() != {"FINISHED"}:
        raise SystemExit("reconstruction failed")
    return next(o for o in bpy.data.collections["DDF-HO"].objects)


def _render(path: Path, camera, scale: int, transparent: bool) -> np.ndarray:
    import bpy

    scene = bpy.context.scene
    scene.camera = camera
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 32
    scene.cycles.device = "CPU"
    scene.render.resolution_percentage = 100 * scale
    scene.render.film_transparent = transparent
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGBA"), dtype=np.float64) / 255.0


def render_views(obj, photo: Path, work: Path, scale: int = 3) -> list[np.ndarray]:
    """[photo, photo with hand and object over it, three-quarter view] as RGB arrays."""
    import bpy
    from mathutils import Matrix
    from PIL import Image

    scene = bpy.context.scene
    world = bpy.data.worlds.new("figure")
    world.color = (0.8, 0.8, 0.82)
    scene.world = world
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
    scene.collection.objects.link(sun)
    photo_cam = scene.camera
    over = _render(work / "over.png", photo_cam, scale, transparent=True)
    w, h = over.shape[1], over.shape[0]
    base = np.asarray(Image.open(photo).convert("RGB").resize((w, h), Image.LANCZOS), dtype=np.float64) / 255.0
    composite = over[..., :3] * over[..., 3:] + base * (1 - over[..., 3:])
    # three-quarter view: orbit the photo camera 50 degrees about the object's centre
    centre = obj.matrix_world.translation
    offset = photo_cam.matrix_world.translation - centre
    side = bpy.data.objects.new("side view", photo_cam.data.copy())
    scene.collection.objects.link(side)
    side.location = centre + Matrix.Rotation(math.radians(50), 3, "Z") @ offset
    side.rotation_euler = (centre - side.location).to_track_quat("-Z", "Y").to_euler()
    side.data.shift_x = side.data.shift_y = 0.0
    view = _render(work / "side.png", side, scale, transparent=False)[..., :3]
    return [base, composite, view]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default="runs/figure", help="work folder (dataset, run, renders)")
    ap.add_argument("--checkpoint", help="model to use (default: train the 8-sample overfit)")
    ap.add_argument("--data", help="dataset with the photo (with --checkpoint)")
    ap.add_argument("--sample", type=int, default=0)
    ap.add_argument("--steps", type=int, default=700)
    ap.add_argument("--quality", default="normal")
    ap.add_argument("-o", "--output", default=str(ROOT / "docs" / "images" / "blender_result.png"))
    args = ap.parse_args(argv)
    work = Path(args.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    if args.checkpoint:
        data, ck = Path(args.data), Path(args.checkpoint)
    else:
        data, ck = overfit_checkpoint(work, args.steps)
    sample = data / "samples" / f"{args.sample:07d}"
    meta = json.loads((sample / "meta.json").read_text())
    obj = build_scene(sample / "rgb.png", meta, ck, args.quality, work)
    panels = render_views(obj, sample / "rgb.png", work)
    from PIL import Image

    strip = np.concatenate(panels, axis=1)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    # a 256-colour palette keeps the README's picture under 500 KB
    Image.fromarray((np.clip(strip, 0, 1) * 255).astype(np.uint8)).quantize(256).save(out, optimize=True)
    print(f"wrote {out} ({meta['object']['category']}, sample {args.sample}, checkpoint {ck})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
