"""The ``ddfho`` command line.

Each subcommand lives in a small ``_cmd_*`` function; user errors (:class:`DdfhoError`)
print one line and exit with status 2 instead of a traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ddfho import __version__
from ddfho.errors import DdfhoError


def _cmd_hand_export(args: argparse.Namespace) -> int:
    import torch

    from ddfho.hand import load_hand, preset_pose
    from ddfho.hand.mirror import left_to_right_pose, mirror_faces, mirror_points
    from ddfho.io_utils import write_mesh

    side = "right"
    params: dict = {}
    if args.pose_file:
        from ddfho.hand.pose_file import read_pose_file

        data = read_pose_file(args.pose_file)
        side = data["side"]
        params = {k: torch.as_tensor(data[k]) for k in ("global_orient", "pose", "transl")}
        if data["betas"] is not None:
            params["betas"] = torch.as_tensor(data["betas"])
    else:
        params["pose"] = torch.as_tensor(preset_pose(args.pose))
    if args.left:
        side = "left"
    hand = load_hand(args.mano, dtype=torch.float64)
    if side == "left":  # pose the mirrored right hand, then mirror the mesh back
        go, pose, tr = left_to_right_pose(params.get("global_orient", torch.zeros(3, dtype=torch.float64)),
                                          params["pose"], params.get("transl", torch.zeros(3, dtype=torch.float64)))
        params.update(global_orient=go, pose=pose, transl=tr)
    out = hand(**params)
    verts = out.vertices[0].numpy()
    faces = hand.faces.numpy()
    if side == "left":
        verts, faces = mirror_points(verts), mirror_faces(faces)
    path = write_mesh(args.output, verts, faces)
    ext = verts.max(0) - verts.min(0)
    print(f"wrote {path} ({side} hand, {len(verts)} vertices, {len(faces)} faces, "
          f"extent {ext[0]:.3f} x {ext[1]:.3f} x {ext[2]:.3f} m)")
    return 0


def _cmd_hand_detect(args: argparse.Namespace) -> int:
    from ddfho.handpose.detect import parse_hand_box  # mediapipe is imported only when detecting
    from ddfho.handpose.photo import detect_photo

    box = parse_hand_box(args.hand_box) if args.hand_box else None
    rec = detect_photo(args.image, args.camera, side=args.side, hand_box=box, focal=args.focal, output=args.output,
                       overlay=args.overlay)
    d = rec["detector"]
    print(f"wrote {args.output}: {rec['side']} hand, confidence {rec['confidence']:.2f} ({d['stage']}, "
          f"{d['landmarker_calls']} landmarker calls), fit {d['reprojection_px']:.1f} px from the landmarks; "
          f"K from {d['K_source']} (f = {rec['K'][0][0]:.1f} px)"
          + (f"; overlay {args.overlay}" if args.overlay else ""))
    return 0


def _cmd_hand_train_keypoints(args: argparse.Namespace) -> int:
    from ddfho.handpose.keypoint_train import export_weights, train

    if args.steps > 0:
        init = args.init or (None if args.no_init else "default")
        result = train(args.data, args.out, steps=args.steps, batch=args.batch, lr=args.lr, threads=args.threads,
                       init=init, val_every=args.val_every, progress=not args.quiet, minutes=args.minutes)
        if result["stopped_by"]:  # not finished: export nothing, and tell a script so
            print(f"keypoint net stopped by {result['stopped_by']} at step {result['steps']}; "
                  f"{result['checkpoint']} written: rerun the same command to go on")
            return _stopped_exit_code(result["stopped_by"])
        print(f"trained keypoint net: {result['checkpoint']} ({result['steps']} steps)")
    if args.export:
        path = export_weights(args.out, args.export, data_command=args.data_command or f"data: {args.data}")
        print(f"wrote {path}")
    return 0


def _resolution(text: str) -> tuple[int, int]:
    try:
        if "x" in text:
            w, h = (int(v) for v in text.lower().split("x"))
        else:
            w = h = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must be N or WxH (e.g. 256 or 320x240), got {text!r}") from None
    return w, h


def _cmd_synth(args: argparse.Namespace) -> int:
    if args.synth_command == "preview":
        from ddfho.synth.preview import make_contact_sheet

        path = make_contact_sheet(Path(args.dir), Path(args.output), num=args.num, columns=args.columns,
                                  split=args.split)
        print(f"wrote {path}")
        return 0
    if not args.out or args.num is None:
        raise DdfhoError("ddfho synth needs --out DIR and --num N (or `ddfho synth preview DIR -o sheet.png`)")
    from ddfho.synth.runner import parse_shard, run_synth
    from ddfho.synth.settings import SynthSettings

    for flag, folder in (("--objects", args.objects), ("--backgrounds", args.backgrounds)):
        if folder and not Path(folder).is_dir():
            raise DdfhoError(f"{flag} {folder}: no such folder")
    width, height = args.resolution
    categories = tuple(c.strip() for c in args.categories.split(",") if c.strip()) if args.categories else ()
    settings = SynthSettings(
        seed=args.seed, categories=categories,
        objects_dir=str(Path(args.objects).resolve()) if args.objects else None,
        backgrounds_dir=str(Path(args.backgrounds).resolve()) if args.backgrounds else None,
        width=width, height=height, focal=args.focal, samples=args.samples,
        grasps_per_object=args.grasps_per_object, rays=args.rays,
        hand_model=str(Path(args.mano).resolve()) if args.mano else "open",
        up=args.up, object_scale=args.scale,
    )
    report = run_synth(Path(args.out), settings, args.num, parse_shard(args.shard), args.workers, args.device,
                       progress=not args.quiet, split=args.render_split, first=args.first)
    print(f"ddfho synth: {len(report.made)} made, {report.already_done} already done, {len(report.failed)} failed "
          f"of {report.requested} in this shard; {report.seconds:.1f} s"
          + (f" ({report.seconds_per_sample:.2f} s/sample)" if report.made else ""))
    for line in report.object_lines():  # user meshes rebuilt / refused (once each), other failures
        print(line)
    if report.stopped_by:  # not finished: a script must not go on as if it were
        print(f"ddfho synth: stopped by {report.stopped_by}; {len(report.made) + report.already_done} of "
              f"{report.requested} samples are done: rerun the same command to resume")
        return _stopped_exit_code(report.stopped_by)
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from ddfho.config import load_config
    from ddfho.train import train

    cfg = load_config(args.config, args.set)
    if args.max_steps is not None:
        cfg.train.max_steps = args.max_steps
    hand = None
    if args.mano:
        from ddfho.hand import load_hand

        hand = load_hand(args.mano)
    result = train(cfg, Path(args.data), Path(args.out), resume=args.resume, device=args.device,
                   progress=not args.quiet, data_kind=args.data_kind, hand=hand, init=args.init)
    print(f"ddfho train: {result['steps']} steps in {result['seconds']:.1f} s; checkpoint {result['checkpoint']}"
          + (f"; stopped by {result['stopped_by']}: continue with the same command and --resume"
             if result.get("stopped_by") else ""))
    if result.get("stopped_by"):  # the run is not finished: a script must not go on as if it were
        return _stopped_exit_code(result["stopped_by"])
    return 0


def _stopped_exit_code(signal_name: str) -> int:
    """The shell's exit status for a process ended by ``signal_name`` (128 + its number)."""
    import signal

    return 128 + signal.Signals[signal_name].value


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from ddfho.evaluate import EvaluationStopped, evaluate

    hand = None
    if args.mano:
        from ddfho.hand import load_hand

        hand = load_hand(args.mano)
    out = Path(args.out) if args.out else Path(args.checkpoint).resolve().parent.parent / f"eval-{args.split}" \
        f"{'-noise' + str(args.pose_noise) if args.pose_noise else ''}{'-detected' if args.hand == 'detected' else ''}"
    try:
        result = evaluate(args.checkpoint, args.data, out, split=args.split, pose_noise=args.pose_noise,
                          limit=args.limit, quality=args.quality, device=args.device, progress=not args.quiet,
                          data_kind=args.data_kind, hand=hand, hand_source=args.hand, workers=args.workers)
    except EvaluationStopped as stopped:  # not finished: no report, and a script is told so
        print(f"ddfho evaluate: {stopped}")
        return _stopped_exit_code(stopped.signal)
    scores = []
    for source in ("points", "mesh"):
        o = result["summary"][source]["overall"]
        scores.append(f"{source} F@5mm {o.get('f@5mm', float('nan')):.3f}, F@10mm {o.get('f@10mm', float('nan')):.3f}, "
                      f"CD x1e4 {o.get('cd_x1e4', float('nan')):.3f}")
    normal = result["summary"]["mesh"]["overall"].get("normal_deg")
    det = result.get("hand_detection")
    if det:  # --hand detected
        kr = det["keypoints_rootrel_mm"]
        scores.append(f"hand found in {det['found']}/{det['samples']} (the others scored as empty predictions), "
                      f"root-relative keypoint error mean {kr['mean']:.1f} mm, median {kr['median']:.1f} mm")
    print(f"ddfho evaluate: {result['samples']} samples; {'; '.join(scores)}"
          + (f" (mesh normals {normal:.1f} deg off)" if normal is not None else "") + f"; report {result['paths']['md']}")
    return 0


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    from ddfho.io_utils import check_mesh_path
    from ddfho.recon.photo import reconstruct_photo

    check_mesh_path(args.output)  # a bad suffix is refused before the model runs

    if args.example:
        from ddfho.examples import example

        if args.image or args.hand or args.camera:
            raise DdfhoError("--example gives the image, hand and camera; drop --image, --hand and --camera")
        ex = example(args.example)
        args.image, args.hand, args.camera = ex.image, ex.hand, ex.camera
        print(f"example {ex.name}: {ex.info.get('category', '?')} (true object: {ex.ground_truth})")
    else:
        if not args.image:  # without --hand the hand is detected, without --camera K is guessed (docs/handpose.md)
            raise DdfhoError("missing --image: give an image (with --hand and --camera when you have them), "
                             "or --example NAME")
        if not Path(args.image).is_file():
            raise DdfhoError(f"image {args.image} is missing; check the path given to --image")
    path = reconstruct_photo(args.image, args.hand, args.camera, args.checkpoint, args.output, frame=args.frame,
                             quality=args.quality, device=args.device, mano=args.mano, progress=not args.quiet,
                             colour=not args.no_colour)
    print(f"wrote {path}")
    return 0


def _cmd_rays(args: argparse.Namespace) -> int:
    from ddfho.ddf.dataset_rays import DEFAULT_ADD, parse_additions, update_dataset_rays

    counts = parse_additions(args.add) if args.add else dict(DEFAULT_ADD)
    report = update_dataset_rays(Path(args.dir), counts, splits=args.split or None, redo=args.redo, limit=args.limit,
                                 progress=not args.quiet)
    rates = ", ".join(f"{k} {v:.1%}" for k, v in report.hit_rate.items())
    print(f"ddfho rays: {len(report.updated)} samples updated, {report.already_done} already had "
          f"{', '.join(f'{k}={n}' for k, n in counts.items())}; {report.seconds:.1f} s"
          + (f"; hit rates {rates}" if rates else ""))
    return 0


def _run_record(checkpoint: Path) -> dict:
    """What a run folder (RUN/checkpoints/X.pt) says about its training up to that
    checkpoint: wall seconds summed over its sittings (resumes)."""
    from ddfho.checkpoint import read_checkpoint
    from ddfho.train import training_time

    metrics = checkpoint.resolve().parent.parent / "metrics.csv"
    if not metrics.is_file():
        return {}
    seconds, sittings = training_time(metrics, until_step=int(read_checkpoint(checkpoint)["step"]))
    return {"train_seconds": round(seconds, 1), "train_sittings": sittings} if sittings else {}


def _cmd_model_export(args: argparse.Namespace) -> int:
    from ddfho.checkpoint import export_model

    info = _run_record(Path(args.checkpoint))
    for item in args.info:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise DdfhoError(f"--info '{item}' must look like key=value")
        info[key] = value
    path = export_model(args.checkpoint, args.output, half=not args.fp32, info=info)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def _cmd_model_info(args: argparse.Namespace) -> int:
    from ddfho.checkpoint import read_checkpoint, samples_seen
    from ddfho.default_model import resolve_checkpoint

    path = resolve_checkpoint(args.checkpoint)
    data = read_checkpoint(path)
    cfg = data["config"]
    n_params = sum(v.numel() for v in data["model"].values())
    print(f"{path} ({path.stat().st_size / 1e6:.1f} MB)")
    print(f"  model: {cfg['model']['kind']}, {cfg['model']['encoder']}, {n_params / 1e6:.2f}M parameters, "
          f"{cfg['data']['image_size']}x{cfg['data']['image_size']} crops (config '{cfg.get('name', '?')}')")
    exported = data.get("extra", {}).get("exported", {})
    init = data.get("extra", {}).get("init_samples_seen")
    how = "" if "samples_seen" in exported else (" (steps x batch size, one process" +
                                                   (f", plus {int(init):,} before its warm start)" if init else ")"))
    print(f"  trained: step {data['step']}, epoch {data['epoch']}, {samples_seen(data):,} samples seen{how}")
    for key, value in exported.items():
        print(f"  {key}: {value}")
    if cfg["model"]["kind"] == "ddf":
        print(f"  visibility threshold: {_threshold_line(data.get('extra'))}")
    return 0


def _threshold_line(extra: dict | None) -> str:
    from ddfho.calibration import DEFAULT_THRESHOLD, thresholds_of

    found = thresholds_of(extra)
    if not found:
        return f"{DEFAULT_THRESHOLD:g} (the default; not calibrated, see `ddfho calibrate`)"
    cal = extra["calibration"]
    samples = cal.get("samples", "?")
    if isinstance(samples, dict):  # levels calibrated on different numbers of samples
        levels = ", ".join(f"{level} {t:g} ({samples.get(level, '?')} samples)" for level, t in found.items())
    else:
        levels = ", ".join(f"{level} {t:g}" for level, t in found.items()) + f" ({samples} samples)"
    return (f"{levels}, the point cloud's (calibrated on the {cal.get('split', '?')} split of {cal.get('data', '?')}: "
            f"{cal.get('criterion', '?')})")


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from ddfho.calibration import DEFAULT_THRESHOLD, calibrate, store_calibration

    hand = None
    if args.mano:
        from ddfho.hand import load_hand

        hand = load_hand(args.mano)
    record = calibrate(args.checkpoint, args.data, split=args.split, levels=args.quality or ("draft",),
                       limit=args.limit, device=args.device, work=Path(args.work) if args.work else None,
                       progress=not args.quiet, data_kind=args.data_kind, hand=hand)
    for level, t in record["visibility_threshold"].items():
        table = record["tables"][level]
        best, base = table[f"{t:g}"], table[f"{DEFAULT_THRESHOLD:g}"]
        print(f"{level}: threshold {t:g}: points F@5mm {best['f@5mm']:.3f} (at {DEFAULT_THRESHOLD:g}: "
              f"{base['f@5mm']:.3f}), precision@5mm {best['precision@5mm']:.3f} ({base['precision@5mm']:.3f}), "
              f"false/true hits within 1 cm {best['false_per_true_1cm']:.2f} ({base['false_per_true_1cm']:.2f})")
    path = store_calibration(args.checkpoint, record, args.output)
    print(f"wrote {path} (visibility threshold in extra['calibration'], {record['samples']} {args.split} samples, "
          f"{record['seconds']:.0f} s)")
    return 0


def _addon_folder() -> Path:
    """The add-on's code, for ``ddfho batch``: ``$DDFHO_ADDON``, the checkout's
    ``ddfho_addon/`` beside this library (an editable install, ``make setup``), or the
    DDF-HO extension installed in Blender's user folders."""
    import os

    import ddfho

    candidates = [Path(os.environ["DDFHO_ADDON"])] if os.environ.get("DDFHO_ADDON") else []
    candidates.append(Path(ddfho.__file__).resolve().parents[2] / "ddfho_addon")
    roots = [Path(os.environ["BLENDER_USER_RESOURCES"])] if os.environ.get("BLENDER_USER_RESOURCES") else []
    roots += sorted((Path.home() / ".config" / "blender").glob("*"), reverse=True)  # newest version first
    candidates += [ext for root in roots for ext in sorted((root / "extensions").glob("*/ddfho"))]
    for folder in candidates:
        if (folder / "batch.py").is_file() and (folder / "__init__.py").is_file():
            return folder
    raise DdfhoError("ddfho batch cannot find the DDF-HO Blender add-on: install the extension in Blender "
                     "(make extension, then Install from Disk) or set DDFHO_ADDON to the checkout's ddfho_addon folder")


def _cmd_batch(args: argparse.Namespace) -> int:
    import importlib.util
    import runpy
    import shutil
    import subprocess

    script = _addon_folder() / "batch.py"
    if importlib.util.find_spec("bpy") is not None:  # the bpy module: run the batch script in this process
        sys.argv = [str(script), *args.batch_args]
        try:
            runpy.run_path(str(script), run_name="__main__")  # it loads its folder as ddfho_addon and exits
        except SystemExit as exc:
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        return 0
    blender = shutil.which("blender")
    if blender is None:
        raise DdfhoError("ddfho batch needs Blender: install the bpy module in this environment "
                         "(pip install 'ddfho[blender]', or make setup) or put the blender executable on PATH")
    return subprocess.call([blender, "-b", "--python-exit-code", "2", "-P", str(script), "--",
                            *args.batch_args])


def _cmd_worker(args: argparse.Namespace) -> int:
    from ddfho.worker.server import run

    return run(args)


def build_parser() -> argparse.ArgumentParser:
    from ddfho.hand.presets import PRESETS
    from ddfho.quality import DEFAULT_QUALITY, QUALITIES

    parser = argparse.ArgumentParser(
        prog="ddfho",
        description="Reconstruct hand-held objects from one RGB image and a posed hand (DDF-HO).",
    )
    parser.add_argument("--version", action="version", version=f"ddfho {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    mdl = sub.add_parser("model", help="trained models: export one for shipping, show how one was trained")
    mdl_sub = mdl.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    mex = mdl_sub.add_parser("export", help="the model alone (no optimiser state), float16 by default")
    mex.add_argument("--checkpoint", required=True)
    mex.add_argument("-o", "--output", required=True)
    mex.add_argument("--fp32", action="store_true", help="keep float32 weights")
    mex.add_argument("--info", action="append", default=[], metavar="KEY=VALUE",
                     help='how it was trained, e.g. --info command="ddfho train ..." (repeatable)')
    mex.set_defaults(func=_cmd_model_export)
    minfo = mdl_sub.add_parser("info", help="what a checkpoint holds and how it was trained")
    minfo.add_argument("checkpoint", nargs="?", help="default: the installed default model")
    minfo.set_defaults(func=_cmd_model_info)

    cal = sub.add_parser("calibrate", help="choose a DDF model's visibility threshold on a validation split and "
                                           "store it in its checkpoint (resumable)",
                         description="Query the model on the rays reconstruction asks, for each --quality, on the "
                                     "samples of --split; keep the threshold with the best mean points F@5mm and "
                                     "store it in the checkpoint (in place unless -o); reconstruction then uses it "
                                     "(docs/metrics.md).")
    cal.add_argument("--checkpoint", required=True)
    cal.add_argument("--data", required=True, metavar="DIR")
    cal.add_argument("--split", default="val", choices=("train", "val", "test"))
    cal.add_argument("--quality", action="append", choices=QUALITIES,
                     help="quality level to calibrate (repeatable; default draft; others use the nearest one's)")
    cal.add_argument("--limit", type=int, help="only the first N samples of the split")
    cal.add_argument("-o", "--output", help="write the calibrated checkpoint here (default: in place)")
    cal.add_argument("--work", metavar="DIR", help="folder for the rows of an unfinished run (default: "
                                                   "calibration/ beside the checkpoint)")
    cal.add_argument("--device", default="cpu")
    cal.add_argument("--data-kind", default="auto", choices=("auto", "synthetic", "obman", "ho3d", "mow"))
    cal.add_argument("--mano", metavar="PKL")
    cal.add_argument("--quiet", action="store_true")
    cal.set_defaults(func=_cmd_calibrate)

    hand = sub.add_parser("hand", help="the hand model: export posed hand meshes, detect a hand pose in a photo")
    hand_sub = hand.add_subparsers(dest="hand_command", metavar="ACTION", required=True)
    export = hand_sub.add_parser("export", help="write a posed hand mesh (obj, ply, stl, glb)")
    src = export.add_mutually_exclusive_group()
    src.add_argument("--pose", default="relaxed", choices=PRESETS, help="pose preset (default: relaxed)")
    src.add_argument("--pose-file", metavar="JSON",
                     help="JSON with pose (45), optional global_orient (3), transl (3), betas, side")
    export.add_argument("--left", action="store_true", help="export a left hand (mirrored right hand)")
    export.add_argument("--mano", metavar="PKL", help="use an official MANO_RIGHT.pkl instead of the open hand")
    export.add_argument("-o", "--output", required=True, help="output mesh file")
    export.set_defaults(func=_cmd_hand_export)
    detect = hand_sub.add_parser("detect", help="detect and fit the hand pose in a photo (MediaPipe; docs/handpose.md)")
    detect.add_argument("--image", required=True, help="the photo")
    detect.add_argument("--camera", metavar="C.json", help='{"K": 3x3} (default: --focal, the EXIF focal length, '
                                                          'or a 65 degree field of view)')
    detect.add_argument("--focal", type=float, metavar="F", help="focal length in pixels (instead of --camera)")
    detect.add_argument("--side", choices=("right", "left"), help="which hand (default: as the detector sees it)")
    detect.add_argument("--hand-box", metavar="X0,Y0,X1,Y1", help="rough box around the hand, pixels")
    detect.add_argument("-o", "--output", required=True, help="hand pose JSON (for ddfho reconstruct --hand)")
    detect.add_argument("--overlay", metavar="PNG", help="also draw the fitted hand over the photo")
    detect.set_defaults(func=_cmd_hand_detect)
    tk = hand_sub.add_parser("train-keypoints", help="train the hand keypoint network on renders (docs/handpose.md)")
    tk.add_argument("--data", required=True, help="dataset folder written by ddfho synth (its 'train' samples)")
    tk.add_argument("--out", required=True, help="run folder (last.pt, best.pt, log.jsonl); an existing run resumes")
    tk.add_argument("--steps", type=int, default=20000, help="total optimiser steps (0: only --export)")
    tk.add_argument("--minutes", type=float, help="also end after this much training wall time (the learning "
                                                   "rate schedule follows whichever limit comes first)")
    tk.add_argument("--batch", type=int, default=32)
    tk.add_argument("--lr", type=float, default=1e-3)
    tk.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    tk.add_argument("--val-every", type=int, default=1000, help="validate on the 'val' samples every N steps")
    tk.add_argument("--no-init", action="store_true", help="random trunk instead of the shipped DDF model's encoder")
    tk.add_argument("--init", metavar="PT", help="go on from these keypoint weights (e.g. "
                    "core/ddfho/models/hand_keypoints.pt) instead of the DDF model's encoder; a fresh schedule")
    tk.add_argument("--export", metavar="PT", help="then write the best weights (float16) here, e.g. "
                                                    "core/ddfho/models/hand_keypoints.pt")
    tk.add_argument("--data-command", help="the command that rendered --data (kept in the weights' record)")
    tk.add_argument("--quiet", action="store_true")
    tk.set_defaults(func=_cmd_hand_train_keypoints)

    synth = sub.add_parser("synth", help="render a synthetic ObMan-like dataset with Blender (resumable)",
                           description="Render samples 0..N-1 into --out; rerun the same command to resume. "
                                       "`ddfho synth preview DIR -o sheet.png` draws a contact sheet.")
    synth.add_argument("--out", metavar="DIR", help="dataset folder (created; resumed if it exists)")
    synth.add_argument("--num", type=int, help="number of samples in the dataset")
    synth.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    synth.add_argument("--shard", metavar="I/N", help="render only samples k with k %% N == I")
    synth.add_argument("--first", type=int, default=0, metavar="K",
                       help="render only samples K..N-1 (a later part first; rerun without it for the rest)")
    synth.add_argument("--split", dest="render_split", choices=("train", "val", "test"),
                       help="render only the samples of this split (the same samples the full dataset has)")
    synth.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    synth.add_argument("--categories", metavar="LIST", help="comma-separated object categories (default all 8)")
    synth.add_argument("--objects", metavar="DIR", help="folder of user meshes (obj/ply/stl/glb) to use instead")
    synth.add_argument("--up", default="z", choices=("x", "y", "z", "-x", "-y", "-z"),
                       help="up axis of the --objects files (y for glTF/GLB and ShapeNet; default z)")
    synth.add_argument("--scale", metavar="UNITS", default=None,
                       help="units of the --objects files: m, cm, mm, in, ft or metres per unit (e.g. 0.001); "
                            "default: metres if 0.02-0.6 m across, else sized by category (docs/shapes.md)")
    synth.add_argument("--backgrounds", metavar="DIR", help="folder of background images (default procedural)")
    synth.add_argument("--resolution", type=_resolution, default=(256, 256), metavar="N|WxH",
                       help="image size (default 256)")
    synth.add_argument("--focal", type=float, default=480.0, help="focal length in pixels (default 480, as ObMan)")
    synth.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel (default 16)")
    synth.add_argument("--grasps-per-object", type=int, default=2, help="samples sharing one object (default 2)")
    synth.add_argument("--rays", type=int, default=48000, help="ground-truth rays per sample (default 48000)")
    synth.add_argument("--mano", metavar="PKL", help="render an official MANO_RIGHT.pkl hand instead of the open hand")
    synth.add_argument("--device", default="auto", choices=("auto", "cpu", "gpu"), help="Cycles device")
    synth.add_argument("--quiet", action="store_true", help="no progress bar")
    synth_sub = synth.add_subparsers(dest="synth_command", metavar="ACTION")
    preview = synth_sub.add_parser("preview", help="contact sheet of a dataset's samples")
    preview.add_argument("dir", metavar="DIR")
    preview.add_argument("-o", "--output", required=True, help="output PNG")
    preview.add_argument("--num", type=int, default=24, help="samples on the sheet (default 24)")
    preview.add_argument("--columns", type=int, default=6)
    preview.add_argument("--split", choices=("train", "val", "test"), help="only samples of this split")
    synth.set_defaults(func=_cmd_synth)

    rays = sub.add_parser("rays", help="add ray kinds to a synthetic dataset's cached rays (no re-render; resumable)",
                          description="Draw and cast more ray kinds (near_miss, offset_aimed, test_like, ...) for "
                                      "the samples of a `ddfho synth` dataset from its stored objects, appending "
                                      "them to each samples/<id>/rays.npz (rewritten atomically); the stored rays "
                                      "stay as they are. Rerun the same command to resume. Train on them with "
                                      "data.ray_mix (docs/ddf-rays.md).")
    rays.add_argument("dir", metavar="DIR", help="dataset folder (ddfho synth --out DIR)")
    rays.add_argument("--add", action="append", default=[], metavar="KIND=N",
                      help="rays of a kind per sample (repeatable; default near_miss=12000, offset_aimed=12000, "
                           "test_like=12000)")
    rays.add_argument("--split", action="append", choices=("train", "val", "test"),
                      help="only samples of this split (repeatable; default all)")
    rays.add_argument("--redo", action="store_true", help="draw the kinds again even where they are stored")
    rays.add_argument("--limit", type=int, help="only the first N samples")
    rays.add_argument("--quiet", action="store_true", help="no progress bar")
    rays.set_defaults(func=_cmd_rays)

    tr = sub.add_parser("train", help="train DDF-HO or the SDF baseline (checkpoints, --resume, torchrun)")
    tr.add_argument("--config", required=True, help="YAML config (configs/test.yaml, cpu.yaml, paper.yaml)")
    tr.add_argument("--data", required=True, metavar="DIR", help="dataset folder (ddfho synth, ObMan, HO3D, MOW)")
    tr.add_argument("--out", required=True, metavar="RUN", help="run folder: checkpoints, metrics.csv, curves.png")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    tr.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:1 ...")
    tr.add_argument("--data-kind", default="auto", choices=("auto", "synthetic", "obman", "ho3d", "mow"))
    tr.add_argument("--max-steps", type=int, help="stop after this many steps (overrides the config)")
    tr.add_argument("--init", metavar="CHECKPOINT", help="warm start: begin from this checkpoint's weights "
                    "(same model config; e.g. core/ddfho/models/default.pt); optimiser and step start afresh")
    tr.add_argument("--set", action="append", default=[], metavar="SECTION.OPTION=VALUE",
                    help="override a config value, e.g. --set model.kind=sdf (the SDF baseline) or --set model.rfa=false")
    tr.add_argument("--mano", metavar="PKL", help="MANO_RIGHT.pkl for datasets with MANO poses")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=_cmd_train)

    ev = sub.add_parser("evaluate", help="F-score and Chamfer distance of a checkpoint on a dataset split")
    ev.add_argument("--checkpoint", required=True)
    ev.add_argument("--data", required=True, metavar="DIR")
    ev.add_argument("--split", default="test", choices=("train", "val", "test"))
    ev.add_argument("--pose-noise", type=float, default=0.0, metavar="SIGMA",
                    help="Gaussian noise (radians) added to the input hand pose")
    ev.add_argument("--hand", default="true", choices=("true", "detected"),
                    help="input hand pose: the sample's true one (default), or the one detected and fitted in its "
                         "photo as `ddfho hand detect` does (samples without a hand found count as empty predictions)")
    ev.add_argument("--out", metavar="DIR", help="report folder (default: next to the run)")
    ev.add_argument("--limit", type=int, help="evaluate only the first N samples")
    ev.add_argument("--workers", type=int, default=1, metavar="N",
                    help="processes that score samples side by side, each with its share of the CPU threads "
                         "(default 1)")
    ev.add_argument("--quality", default=DEFAULT_QUALITY, choices=QUALITIES)
    ev.add_argument("--device", default="cpu")
    ev.add_argument("--data-kind", default="auto", choices=("auto", "synthetic", "obman", "ho3d", "mow"))
    ev.add_argument("--mano", metavar="PKL")
    ev.add_argument("--quiet", action="store_true")
    ev.set_defaults(func=_cmd_evaluate)

    rc = sub.add_parser("reconstruct", help="reconstruct the held object from an image, a hand pose and a camera")
    rc.add_argument("--image")
    rc.add_argument("--hand", metavar="H.json", help="hand pose (docs/conventions.md); default: detect it in "
                                                     "the image (ddfho hand detect)")
    rc.add_argument("--camera", metavar="C.json", help='{"K": 3x3} or fx, fy, cx, cy')
    rc.add_argument("--example", metavar="NAME", help="a shipped sample input (or an example folder) instead of "
                                                      "--image/--hand/--camera")
    rc.add_argument("--checkpoint", metavar="CK", help="trained model (default: the installed default model)")
    rc.add_argument("-o", "--output", required=True, help="out.glb | .obj | .ply")
    rc.add_argument("--frame", default="camera", choices=("camera", "hand"), help="frame of the written mesh")
    rc.add_argument("--quality", default=DEFAULT_QUALITY, choices=QUALITIES)
    rc.add_argument("--device", default="cpu")
    rc.add_argument("--mano", metavar="PKL")
    rc.add_argument("--no-colour", action="store_true", help="a plain mesh, without vertex colours from the photo")
    rc.add_argument("--quiet", action="store_true")
    rc.set_defaults(func=_cmd_reconstruct)

    bt = sub.add_parser("batch", add_help=False, prefix_chars="\0",
                        help="reconstruct every item of a manifest with Blender (the add-on's headless batch; "
                             "`ddfho batch --help` for its options)")
    bt.add_argument("batch_args", nargs=argparse.REMAINDER)
    bt.set_defaults(func=_cmd_batch)

    from ddfho.worker.server import DESCRIPTION, add_arguments

    wk = sub.add_parser("worker", help="reconstruct in a separate process driven over pipes (the Blender add-on)",
                        description=DESCRIPTION)
    add_arguments(wk)
    wk.set_defaults(func=_cmd_worker)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except DdfhoError as exc:
        print(f"ddfho: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ddfho: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
