"""Shared pieces of the add-on tests: a scene snapshot, a fixed-shape checkpoint and
a reference photo with its camera and hand, made with the real library."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.fixed_models import fixed_checkpoint

ROOT = Path(__file__).resolve().parents[2]


def snapshot():
    """Everything a failed run must leave alone: every data-block collection's names,
    each object's transform and collections, and each collection's objects."""
    import bpy

    state = {}
    for attr in dir(bpy.data):
        coll = getattr(bpy.data, attr, None)
        if isinstance(coll, bpy.types.bpy_prop_collection) and attr not in ("window_managers", "screens",
                                                                               "workspaces"):
            state[attr] = sorted(x.name for x in coll)
    state["object_state"] = {o.name: (tuple(tuple(r) for r in o.matrix_world), tuple(sorted(c.name for c in o.users_collection)))
                             for o in bpy.data.objects}
    state["collection_objects"] = {c.name: sorted(o.name for o in c.objects) for c in bpy.data.collections}
    state["scene_children"] = {s.name: sorted(c.name for c in s.collection.children) for s in bpy.data.scenes}
    return state


def fixed_shape_checkpoint(path: Path) -> Path:
    """Every query ray a sure hit at depth 0.5: a closed blob inside the hand's domain."""
    return fixed_checkpoint(path, depth=0.5)


def write_photo(path: Path, width: int = 160, height: int = 120) -> Path:
    """A plain RGB photo (gradient) that any reader opens."""
    from PIL import Image

    x = np.linspace(0, 255, width, dtype=np.float64)
    y = np.linspace(0, 255, height, dtype=np.float64)
    rgb = np.stack(np.broadcast_arrays(x[None, :], y[:, None], np.full((height, width), 90.0)), -1)
    Image.fromarray(rgb.astype(np.uint8)).save(path)
    return path


def domain_ball_camera(hand: dict) -> tuple[np.ndarray, float]:
    """Centre (3,) of the hand's reconstruction domain in the OpenCV camera frame and its
    radius, metres, computed independently of the add-on (the library's inputs)."""
    from ddfho.config import load_config
    from ddfho.data import batch as keys
    from ddfho.recon.inputs import inference_item

    cfg = load_config(ROOT / "configs" / "test.yaml")
    K = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])  # the domain does not depend on K
    item, _ = inference_item(np.zeros((120, 160, 3), np.uint8), K, dict(hand, side="right"), cfg)
    n2c = item[keys.NORM_TO_CAM].double().numpy()
    return n2c[:3, 3], float(np.linalg.norm(n2c[:3, 0]))


def domain_centre_world(hand: dict, camera_world: np.ndarray) -> tuple[np.ndarray, float]:
    """World position (3,) of the centre of the hand's reconstruction domain and its
    radius in metres (see :func:`domain_ball_camera`)."""
    from ddfho.geometry.blender_camera import opencv_from_blender_matrix_world

    centre, radius = domain_ball_camera(hand)
    R, t = opencv_from_blender_matrix_world(camera_world)
    return (centre - t) @ R, radius
