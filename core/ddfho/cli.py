"""The ``ddfho`` command line.

Each subcommand lives in a small ``_cmd_*`` function; user errors (:class:`DdfhoError`)
print one line and exit with status 2 instead of a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ddfho import __version__
from ddfho.errors import DdfhoError


def _read_pose_file(path: Path) -> dict:
    if not path.is_file():
        raise DdfhoError(f"pose file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DdfhoError(f"pose file {path} is not valid JSON ({exc}); see docs/conventions.md for the format") from None
    if not isinstance(data, dict) or "pose" not in data:
        raise DdfhoError(f"pose file {path} needs a 'pose' entry (45 numbers) and optional 'global_orient', "
                         "'transl' (3 numbers each), 'betas' and 'side' ('right' or 'left')")
    unknown = set(data) - {"pose", "global_orient", "transl", "betas", "side"}
    if unknown:
        raise DdfhoError(f"pose file {path} has unknown entries {sorted(unknown)}; allowed: pose, global_orient, "
                         "transl, betas, side")
    return data


def _cmd_hand_export(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from ddfho.hand import load_hand, preset_pose
    from ddfho.hand.mirror import left_to_right_pose, mirror_faces, mirror_points
    from ddfho.io_utils import write_mesh

    side = "right"
    params: dict = {}
    if args.pose_file:
        data = _read_pose_file(Path(args.pose_file))
        side = data.get("side", "right")
        if side not in ("right", "left"):
            raise DdfhoError(f"pose file side must be 'right' or 'left', got {side!r}")
        params = {k: data[k] for k in ("global_orient", "pose", "transl", "betas") if k in data}
        try:
            params = {k: torch.as_tensor(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
        except (TypeError, ValueError) as exc:
            raise DdfhoError(f"pose file {args.pose_file}: entries must be lists of numbers ({exc})") from None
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


def build_parser() -> argparse.ArgumentParser:
    from ddfho.hand.presets import PRESETS

    parser = argparse.ArgumentParser(
        prog="ddfho",
        description="Reconstruct hand-held objects from one RGB image and a posed hand (DDF-HO).",
    )
    parser.add_argument("--version", action="version", version=f"ddfho {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    hand = sub.add_parser("hand", help="the hand model: export posed hand meshes")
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
