"""One photo + hand pose + camera -> a mesh of the held object: the one implementation
behind ``ddfho reconstruct`` (mesh file) and ``ddfho worker`` (.npz for the add-on)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ddfho.errors import DdfhoError

#: Progress stages in order, with the fraction of the whole run at which each starts.
#: "querying rays" advances from its start to the start of "meshing".
STAGES = {"reading inputs": 0.0, "loading model": 0.02, "preparing inputs": 0.08, "encoding": 0.12,
          "querying rays": 0.15, "meshing": 0.85, "writing mesh": 0.97}

#: Rays per forward pass; small enough that progress (and cancellation) points come
#: every second or so on a CPU.
CHUNK = 8192

Report = Callable[[float, str], None]  # report(fraction in [0, 1], stage name)


def report_stage(report: Report | None, stage: str) -> None:
    if report is not None:
        report(STAGES[stage], stage)


def reconstruct_mesh(image: np.ndarray, K: np.ndarray, hand_pose: dict, checkpoint=None, quality: str = "normal",
                     device: str = "cpu", frame: str = "camera", mano=None,
                     report: Report | None = None, load_model=None, colour: bool = False):
    """The held object's mesh: (vertices (V, 3) float64 metres, faces (F, 3) int), and
    with ``colour`` its vertex colours from the photo, (V, 4) uint8 RGBA, third
    (:mod:`ddfho.recon.colour`).  The mesh is cut back where it enters the hand.

    image: (H, W, 3) uint8 RGB; K: (3, 3) pixels, OpenCV; hand_pose: as
    :func:`ddfho.hand.pose_file.read_pose_file` returns (OpenCV camera frame);
    checkpoint: path, or None for the default model; frame: "camera" (OpenCV camera
    frame) or "hand" (the hand's frame).  Left hands are reconstructed as the mirrored
    right hand and mirrored back.  ``report(fraction, stage)`` is called at each
    progress point (:data:`STAGES`); an exception it raises stops the run there.
    ``load_model(path, device) -> (model, cfg)`` replaces
    :func:`ddfho.checkpoint.load_model` (the worker keeps its model between requests).
    Raises DdfhoError when the model finds no surface.
    """
    if load_model is None:
        from ddfho.checkpoint import load_model
    from ddfho.default_model import resolve_checkpoint
    from ddfho.hand import load_hand
    from ddfho.hand.mirror import mirror_faces, mirror_points
    from ddfho.recon.inputs import hand_mesh_of, inference_item
    from ddfho.recon.reconstruct import Reconstructor

    report_stage(report, "loading model")
    model, cfg = load_model(resolve_checkpoint(checkpoint), device)
    report_stage(report, "preparing inputs")
    hand = load_hand(mano) if mano else None
    item, ex = inference_item(image, K, hand_pose, cfg, hand=hand)
    report_stage(report, "encoding")
    start, end = STAGES["querying rays"], STAGES["meshing"]

    def queried(fraction: float) -> None:
        # Reconstructor reports after each chunk of rays; after the last one it meshes.
        if fraction >= 1.0:
            report_stage(report, "meshing")
        elif report is not None:
            report(start + (end - start) * fraction, "querying rays")

    hand_n = hand_mesh_of(ex)
    result = Reconstructor(model, cfg, quality=quality, device=device, chunk=CHUNK)(item, progress=queried,
                                                                                    hand=hand_n)
    verts = result.vertices_camera if frame == "camera" else result.vertices_hand
    faces = np.asarray(result.faces)
    if len(verts) == 0 or len(faces) == 0:
        raise DdfhoError("the reconstruction is empty: the model found no object surface; check the hand pose "
                         "and the camera K, or use another checkpoint")
    colours = _photo_colours(result, item, ex, hand_n) if colour else None
    if ex["mirrored"]:  # the model saw the mirrored (right-hand) scene
        verts, faces = mirror_points(verts), mirror_faces(faces)
    return (verts, faces, colours) if colour else (verts, faces)


def _photo_colours(result, item, ex, hand_n) -> np.ndarray:
    """Vertex colours of ``result`` from the photo as the model saw it (mirrored for a
    left hand), the hand's mesh hiding what it covers."""
    from ddfho.data import batch as keys
    from ddfho.recon.colour import vertex_colours

    n2c = item[keys.NORM_TO_CAM].double().numpy()
    normals = result.normals_n @ n2c[:3, :3].T
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    hand_cam = hand_n[0] @ n2c[:3, :3].T + n2c[:3, 3]
    rec = ex["record"]
    return vertex_colours(result.vertices_camera, result.faces, normals, rec.image, rec.K,
                          occluders=[(hand_cam, hand_n[1])])


def reconstruct_photo(image, hand_json, camera_json, checkpoint, output, frame: str = "camera",
                      quality: str = "normal", device: str = "cpu", mano=None, progress: bool = True,
                      colour: bool = True) -> Path:
    """Read an image, a hand JSON and a camera JSON, write the mesh file ``output``
    (format from its suffix; ``colour``: with vertex colours from the photo, which
    .ply, .glb and .obj keep); ``checkpoint`` None = the default model."""
    from ddfho.data.transforms import load_rgb
    from ddfho.hand.pose_file import pose_from_dict, read_pose_file
    from ddfho.io_utils import check_mesh_path, write_mesh
    from ddfho.recon.inputs import read_camera

    check_mesh_path(output)  # before the model runs

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=100, unit="%", desc="reconstruct", dynamic_ncols=True)

    def report(fraction: float, stage: str) -> None:
        if bar is not None:
            bar.set_description(stage, refresh=False)
            bar.n = int(round(100 * fraction))
            bar.refresh()

    report_stage(report, "reading inputs")
    img = load_rgb(image)
    if hand_json is None or camera_json is None:  # detect the hand and/or find K (ddfho.handpose, docs/handpose.md)
        from ddfho.handpose.photo import photo_camera_or_pose_k, reconstruction_pose

        K = photo_camera_or_pose_k(image, img.shape[1], img.shape[0], camera_json, hand_json)
        pose = read_pose_file(hand_json) if hand_json else pose_from_dict(reconstruction_pose(img, K), "detected hand")
    else:
        K = read_camera(Path(camera_json), img.shape[1], img.shape[0])
        pose = read_pose_file(hand_json)
    verts, faces, *colours = reconstruct_mesh(img, K, pose, checkpoint, quality=quality, device=device, frame=frame,
                                              mano=mano, report=report, colour=colour)
    report_stage(report, "writing mesh")
    path = write_mesh(output, verts, faces, colours=colours[0] if colours else None)
    if bar is not None:
        bar.n = 100
        bar.close()
    return path
