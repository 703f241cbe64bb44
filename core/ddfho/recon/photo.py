"""``ddfho reconstruct``: one photo + hand pose + camera -> a mesh file."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def reconstruct_photo(image, hand_json, camera_json, checkpoint, output, frame: str = "camera",
                      quality: str = "normal", device: str = "cpu", mano=None, progress: bool = True) -> Path:
    from ddfho.checkpoint import load_model
    from ddfho.data.transforms import load_rgb
    from ddfho.hand import load_hand
    from ddfho.hand.mirror import mirror_faces, mirror_points
    from ddfho.io_utils import write_mesh
    from ddfho.hand.pose_file import read_pose_file
    from ddfho.recon.inputs import inference_item, read_camera
    from ddfho.recon.reconstruct import Reconstructor

    img = load_rgb(image)
    K = read_camera(Path(camera_json), img.shape[1], img.shape[0])
    pose = read_pose_file(hand_json)
    model, cfg = load_model(checkpoint, map_location=device)
    hand = load_hand(mano) if mano else None
    item, ex = inference_item(img, K, pose, cfg, hand=hand)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=100, unit="%", desc="reconstruct", dynamic_ncols=True)

    def report(fraction: float) -> None:
        if bar is not None:
            bar.n = int(round(100 * fraction))
            bar.refresh()

    result = Reconstructor(model, cfg, quality=quality, device=device)(item, progress=report)
    if bar is not None:
        bar.close()
    verts = result.vertices_camera if frame == "camera" else result.vertices_hand
    faces = result.faces
    if ex["mirrored"]:  # the model saw the mirrored (right-hand) scene
        verts, faces = mirror_points(verts), mirror_faces(np.asarray(faces))
    return write_mesh(output, verts, faces)
