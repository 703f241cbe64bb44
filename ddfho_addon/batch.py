"""Headless batch reconstruction over a manifest (one JSON object per line).

Run it with Blender or with the bpy module::

    blender -b [scene.blend] -P ddfho_addon/batch.py -- --manifest batch.jsonl --out DIR
    python -m ddfho_addon.batch --manifest batch.jsonl --out DIR [--scene scene.blend]

A manifest line names an image and gives the hand pose and the camera, each either
inline or as a JSON file (paths relative to the manifest)::

    {"name": "mug", "image": "mug.png", "hand": "mug_hand.json", "camera": {"K": [[...]]}}

or reads them from the open scene: ``"armature": "Hand"`` (pose from that armature)
and ``"camera_object": "Camera"`` (default: the scene camera).  A line without a hand
pose (no ``hand``, no ``armature``) has the hand detected in its image with the line's
camera, as ``ddfho hand detect`` does (optional ``"side"``, default ``"right"``, the
rig's hand, and ``"hand_box": [x0, y0, x1, y1]`` in pixels); the fitted pose is written
to ``DIR/<name>_hand.json``, and a line whose image shows no hand fails with the
one-line reason.  For every item the batch writes ``DIR/<name>.<format>`` (camera
frame, OpenCV, metres, as ``ddfho reconstruct``); at the end ``DIR/results.blend``
(every result with its camera and posed hand, one collection per item) and
``DIR/report.json``.  A line without a camera takes the K its hand pose file records,
else ``"focal"`` (pixels), else the photo's EXIF focal length, else a 65-degree field
of view across the longer side, as ``ddfho reconstruct`` does.  A failed item is reported and the others go on; the exit code is
1 if any item failed, 2 for bad arguments.  The scene file itself is never overwritten.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import sys
import time
from pathlib import Path

FORMATS = ("ply", "obj", "glb", "stl")


def build_parser() -> argparse.ArgumentParser:
    from ddfho.quality import DEFAULT_QUALITY, QUALITIES

    p = argparse.ArgumentParser(prog="ddfho batch", description=__doc__.split("\n\n")[0])
    p.add_argument("--manifest", required=True, help="JSON-lines file, one item per line")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--scene", metavar="BLEND", help="open this .blend first (the bpy module has no -b FILE)")
    p.add_argument("--python", default="", help="worker interpreter (default: the add-on's preference, else found)")
    p.add_argument("--checkpoint", default="", help="model checkpoint (default: the preference, else the default model)")
    p.add_argument("--quality", default=DEFAULT_QUALITY, choices=QUALITIES)
    p.add_argument("--device", default="", help="cpu, cuda or auto (default: the preference, else cpu)")
    p.add_argument("--format", default="ply", choices=FORMATS, help="mesh file format (default ply)")
    p.add_argument("--no-hand", action="store_true", help="do not add the posed hand to results.blend")
    return p


def read_manifest(path: Path) -> list[dict]:
    """The manifest's items; raises DdfhoError on a missing file or a broken line."""
    from ddfho.errors import DdfhoError

    if not path.is_file():
        raise DdfhoError(f"manifest {path} not found")
    items = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            item = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DdfhoError(f"manifest {path} line {number} is not valid JSON ({exc})") from None
        if not isinstance(item, dict):
            raise DdfhoError(f"manifest {path} line {number} must be a JSON object")
        item["_line"] = number
        items.append(item)
    if not items:
        raise DdfhoError(f"manifest {path} has no items")
    return items


def _unique_names(items: list[dict]) -> list[str]:
    seen: dict[str, int] = {}
    names = []
    for item in items:
        base = str(item.get("name") or Path(str(item.get("image", "item"))).stem or "item")
        base = "".join(c if c.isalnum() or c in "-_." else "_" for c in base)
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}_{seen[base]}")
    return names


def _json_value(value, root: Path, what: str, reader):
    """An inline JSON object or one read from a file (relative to ``root``)."""
    from ddfho.errors import DdfhoError
    from ddfho.hand.pose_file import read_json_object

    if isinstance(value, dict):
        return reader(value, f"the item's {what}")
    if isinstance(value, str):
        path = root / value
        return reader(read_json_object(path, what), f"{what} file {path}")
    raise DdfhoError(f"the item needs '{what}' as a JSON object or a file name")


def _file_camera(K, size):
    """A Blender camera at the world origin with intrinsics ``K`` (OpenCV extrinsics = identity)."""
    import bpy
    import numpy as np
    from ddfho.errors import DdfhoError
    from ddfho.geometry.blender_camera import blender_from_intrinsics, blender_matrix_world_from_opencv
    from mathutils import Matrix

    data = bpy.data.cameras.new("camera")
    try:
        for key, value in blender_from_intrinsics(K, *size).items():
            setattr(data, key, value)
    except DdfhoError as exc:  # fx != fy or skew: the result is still placed right, the view is approximate
        print(f"ddfho batch: warning: {exc}", file=sys.stderr)
    cam = bpy.data.objects.new("camera", data)
    cam.matrix_world = Matrix(blender_matrix_world_from_opencv(np.eye(3), np.zeros(3)).tolist())
    return cam


def detection_request(item: dict, image: str, K) -> dict:
    """The hand detection request (:mod:`ddfho.handpose.request`) of a line without a
    hand pose: its image, the camera's K, ``side`` (default right: the hand rig's) and
    an optional rough ``hand_box``."""
    import numpy as np
    from ddfho.errors import DdfhoError

    side = item.get("side", "right")
    if side not in ("right", "left"):
        raise DdfhoError(f"the item's 'side' must be 'right' or 'left', got {side!r}")
    box = item.get("hand_box")
    if box is not None:
        try:
            box = [float(v) for v in box]
        except (TypeError, ValueError):
            box = []
        if len(box) != 4 or not (box[2] > box[0] and box[3] > box[1]):
            raise DdfhoError("the item's 'hand_box' must be [x0, y0, x1, y1] in pixels with x1 > x0 and y1 > y0")
    return {"image": image, "K": np.asarray(K, dtype=float).tolist(), "side": side, "hand_box": box}


def implied_camera(item: dict, root: Path, image: str, size):
    """K (3, 3) of a line that gives no camera, as ``ddfho reconstruct`` finds it: the K its
    hand pose file records (``ddfho hand detect`` writes one), else the line's ``"focal"``
    (pixels), else the photo's EXIF focal length, else the default field of view
    (:mod:`ddfho.handpose.intrinsics`)."""
    from ddfho.errors import DdfhoError
    from ddfho.handpose.intrinsics import photo_intrinsics
    from ddfho.recon.inputs import camera_from_dict

    if "hand" in item:
        record = _json_value(item["hand"], root, "hand pose", lambda d, w: (d, w))
        if "K" in record[0]:
            return camera_from_dict({"K": record[0]["K"]}, *size, f"the K of {record[1]}")
    focal = item.get("focal")
    if focal is not None and (isinstance(focal, bool) or not isinstance(focal, (int, float)) or focal <= 0):
        raise DdfhoError(f"the item's 'focal' must be a focal length in pixels (a positive number), got {focal!r}")
    return photo_intrinsics(image, *size, focal=focal)[0]


def item_inputs(item: dict, name: str, root: Path, scene, quality: str, detect=None):
    """(JobInputs, camera object to keep or None, detected pose record or None) for one
    manifest item; makes only an unlinked camera data-block for file cameras.

    ``detect(request) -> pose record`` finds the hand of a line without a hand pose
    (request: :func:`detection_request`; raises DdfhoError with the one-line reason)."""
    import numpy as np
    from ddfho.errors import DdfhoError
    from ddfho.hand.pose_file import pose_from_dict
    from ddfho.recon.inputs import camera_from_dict

    job = importlib.import_module(f"{__package__}.job")
    scene_camera = importlib.import_module(f"{__package__}.scene_camera")
    hand_rig = importlib.import_module(f"{__package__}.armature")

    if "image" not in item:
        raise DdfhoError("the item has no 'image'")
    image = str(root / str(item["image"]))
    size = job.read_image_size(image)
    cam = None
    if "armature" in item or "camera_object" in item:  # the camera (and maybe the hand) from the scene
        objects = scene.objects
        cam = scene_camera.find_camera(scene, objects.get(item["camera_object"]) if "camera_object" in item else None)
        K = scene_camera.camera_intrinsics(scene, cam, size)
    elif "camera" in item:
        K = _json_value(item["camera"], root, "camera", lambda d, w: camera_from_dict(d, *size, w))
    else:
        K = implied_camera(item, root, image, size)
    detected = None
    if "armature" in item:
        arm = scene.objects.get(str(item["armature"]))
        if arm is None or arm.type != "ARMATURE":
            raise DdfhoError(f"the scene has no armature named '{item['armature']}'")
        hand = hand_rig.read_pose(arm, cam)  # checks the bones
    elif "hand" in item:
        hand = _json_value(item["hand"], root, "hand pose", pose_from_dict)
    else:  # no hand pose: detect it in the image (before any data-block is made)
        if detect is None:
            raise DdfhoError("the item needs 'hand' (inline JSON or a file) or 'armature' from the scene")
        try:
            detected = detect(detection_request(item, image, K))
        except DdfhoError as exc:
            raise DdfhoError(f"hand detection: {exc} (or give the item a 'hand' pose, or a 'hand_box')") from None
        hand = pose_from_dict(detected, "the detected hand")
    new_camera = None
    if cam is None:
        new_camera = cam = _file_camera(K, size)
    inputs = job.JobInputs(name=name, image_path=image, image_size=size, K=np.asarray(K), hand=hand,
                           camera_world=scene_camera.camera_matrix_world(cam), quality=quality)
    return inputs, new_camera, detected


def _detector(settings):
    """``detect(request) -> pose record``: one detection in the worker's interpreter
    (Blender has neither torch nor mediapipe), as the panel's Detect Hand does."""
    from ddfho.handpose.request import detect_in_subprocess

    launch = importlib.import_module(f"{__package__}.worker_launch")

    def detect(request: dict) -> dict:
        return detect_in_subprocess(launch.resolve_python(settings.python), request)

    return detect


def _settings(args, context):
    prefs = importlib.import_module(f"{__package__}.preferences")
    s = prefs.worker_settings(context)
    s.python = args.python or s.python
    s.checkpoint = args.checkpoint or s.checkpoint
    s.device = args.device or s.device
    return s


def run_item(context, item, name, root, args, settings, out_dir: Path, pool=None) -> dict:
    """Reconstruct one item (on ``pool``'s worker) and add it to the scene; returns its
    report entry."""
    import bpy

    job_mod = importlib.import_module(f"{__package__}.job")
    hand_rig = importlib.import_module(f"{__package__}.armature")
    t0 = time.monotonic()
    camera = None
    entry = {"name": name, "line": item["_line"], "image": item.get("image")}
    try:
        inputs, camera, detected = item_inputs(item, name, root, context.scene, args.quality, _detector(settings))
        if detected is not None:  # keep the detected pose beside the mesh (a pose file for ddfho reconstruct)
            from ddfho.handpose.photo import write_json

            entry.update(hand="detected", hand_file=str(write_json(out_dir / f"{name}_hand.json", detected)),
                         hand_confidence=detected.get("confidence"),
                         hand_stage=detected.get("detector", {}).get("stage"))
        export = out_dir / f"{name}.{args.format}"
        job = job_mod.ReconstructionJob(inputs, settings, export_path=str(export), pool=pool)
        try:
            job.start()
            job.wait(on_event=job_mod.print_progress(f"  [{name}] "))
            entry["worker_pid"] = job.worker_pid
            if job.error or job.cancelled:
                raise RuntimeError(job.error or "cancelled")
            vertices, faces = job.mesh()
            entry.update(worker_seconds=job.result.get("seconds"), model_loaded=job.result.get("model_loaded"))
        finally:
            job.close()
        coll = bpy.data.collections.new(f"DDF-HO {name}")
        context.scene.collection.children.link(coll)
        obj = job_mod.insert_result(context, name, vertices, faces, collection=coll)
        if camera is not None:  # the item's own camera (from K) goes with its result
            coll.objects.link(camera)
            camera.name = camera.data.name = f"{name} camera"
            if not args.no_hand:
                arm, _ = hand_rig.create_hand_rig(coll, name=f"{name} hand")
                hand_rig.write_pose(arm, camera, inputs.hand)
            camera = None
        elif detected is not None and not args.no_hand:  # the scene's camera: the detected hand goes beside it
            scene_camera = importlib.import_module(f"{__package__}.scene_camera")
            named = context.scene.objects.get(item["camera_object"]) if "camera_object" in item else None
            arm, _ = hand_rig.create_hand_rig(coll, name=f"{name} hand")
            hand_rig.write_pose(arm, scene_camera.find_camera(context.scene, named), inputs.hand)
        entry.update(status="ok", mesh=str(export), vertices=len(obj.data.vertices), faces=len(obj.data.polygons))
    except Exception as exc:  # one bad item must not stop the batch
        from ddfho.errors import DdfhoError

        message = str(exc) if isinstance(exc, (DdfhoError, RuntimeError)) else f"{type(exc).__name__}: {exc}"
        entry.update(status="failed", error=message)
        if camera is not None:
            bpy.data.objects.remove(camera)
    entry["seconds"] = round(time.monotonic() - t0, 2)
    return entry


def _run_and_say(context, item, name, root, args, settings, out_dir, pool) -> dict:
    entry = run_item(context, item, name, root, args, settings, out_dir, pool)
    if entry["status"] == "ok":
        print(f"ddfho batch: '{name}' done in {entry['seconds']} s: {entry['mesh']}", flush=True)
    else:
        print(f"ddfho batch: '{name}' FAILED (manifest line {entry['line']}): {entry['error']}", flush=True)
    return entry


def main(argv: list[str] | None = None) -> int:
    import bpy
    from ddfho.errors import DdfhoError
    from ddfho.io_utils import atomic_path
    from ddfho.worker.client import WorkerPool

    args = build_parser().parse_args(argv)
    out_dir = Path(args.out)
    try:
        if args.scene:
            if not Path(args.scene).is_file():
                raise DdfhoError(f"scene {args.scene} not found")
            bpy.ops.wm.open_mainfile(filepath=str(Path(args.scene).resolve()))
        manifest = Path(args.manifest).resolve()
        items = read_manifest(manifest)
        out_dir.mkdir(parents=True, exist_ok=True)
    except DdfhoError as exc:
        print(f"ddfho batch: error: {exc}", file=sys.stderr)
        return 2
    context = bpy.context
    settings = _settings(args, context)
    names = _unique_names(items)
    report = []
    pool = WorkerPool(idle_timeout_s=0)  # one worker (and one model load) for every item
    try:
        for k, (item, name) in enumerate(zip(items, names), 1):
            print(f"ddfho batch: item {k}/{len(items)} '{name}'", flush=True)
            report.append(_run_and_say(context, item, name, manifest.parent, args, settings, out_dir, pool))
    finally:
        pool.stop(wait=10)
    failed = [e for e in report if e["status"] != "ok"]
    blend = out_dir / "results.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend.resolve()), copy=True)
    with atomic_path(out_dir / "report.json") as tmp:
        tmp.write_text(json.dumps({"items": report, "ok": len(report) - len(failed), "failed": len(failed)},
                                  indent=2) + "\n")
    print(f"ddfho batch: {len(report) - len(failed)} of {len(report)} items ok; {blend}; report {out_dir / 'report.json'}")
    return 1 if failed else 0


def _script_argv() -> list[str]:
    """Arguments after ``--`` (Blender passes its own before it), else all of them."""
    argv = sys.argv
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def _load_as_package():
    """Import this folder as the package ``ddfho_addon`` when run as a plain script
    (``blender -P ddfho_addon/batch.py``), without touching sys.path."""
    folder = Path(__file__).resolve().parent
    name = "ddfho_addon"  # not the folder's name: an installed extension's folder is "ddfho", the library's name
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, folder / "__init__.py",
                                                      submodule_search_locations=[str(folder)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return importlib.import_module(f"{name}.batch")


if __name__ == "__main__":
    try:
        import ddfho  # noqa: F401
    except ImportError:
        print("ddfho batch: error: the ddfho library is not importable in this Python; install the DDF-HO "
              "extension in Blender (make extension) or run `python -m ddfho_addon.batch` from the .venv",
              file=sys.stderr)
        sys.exit(2)
    batch = _load_as_package() if not __package__ else sys.modules[__name__]
    sys.exit(batch.main(_script_argv()))
