"""Put a grasped object in front of the camera (OpenCV camera frame = world, as ObMan).

The hand-object pair is rotated uniformly at random and its object centre placed at
a random pixel near the image centre, far enough for the object to fit the view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass
class Placement:
    """Object->camera rigid transform and the hand's pose in the camera frame."""

    object_to_camera: np.ndarray  # (4, 4)
    global_orient: np.ndarray  # (3,)
    transl: np.ndarray  # (3,)


def place_pair(object_vertices: np.ndarray, grasp_orient: np.ndarray, grasp_transl: np.ndarray,
               wrist_rest: np.ndarray, K: np.ndarray, width: int, height: int,
               rng: np.random.Generator, depth_jitter: float = 0.15) -> Placement:
    """Random placement of an object (its frame) and the hand holding it.

    Args:
        object_vertices: (V, 3) object frame, metres.
        grasp_orient, grasp_transl: (3,) the hand's pose in the object frame.
        wrist_rest: (3,) the hand model's rest wrist joint (centre of its rotation).
        K: (3, 3); width, height: image size.
    """
    Q = Rotation.random(random_state=rng).as_matrix()
    center = 0.5 * (object_vertices.min(0) + object_vertices.max(0))
    radius = np.linalg.norm(object_vertices - center, axis=1).max()
    half_fov = min(width, height) / (2 * K[0, 0])  # tan of the half field of view
    z = radius / (0.85 * half_fov) + rng.uniform(0.0, depth_jitter)
    z = max(z, 0.3)
    u = rng.uniform(0.35, 0.65) * width - 0.5
    v = rng.uniform(0.35, 0.65) * height - 0.5
    target = z * np.linalg.solve(K, np.array([u, v, 1.0]))
    T = np.eye(4)
    T[:3, :3] = Q
    T[:3, 3] = target - Q @ center
    # hand: x_obj = R (x_h - j0) + j0 + t  ->  x_cam = Q R (x_h - j0) + j0 + [Q (j0 + t) + p - j0]
    R = Rotation.from_rotvec(grasp_orient).as_matrix()
    orient = Rotation.from_matrix(Q @ R).as_rotvec()
    transl = Q @ (wrist_rest + grasp_transl) + T[:3, 3] - wrist_rest
    return Placement(T, orient, transl)


def visible_ratio_estimate(hand_mesh, object_mesh, K: np.ndarray, width: int, height: int, step: int = 4) -> float:
    """Share of the object's silhouette the hand leaves visible, by Embree ray casting
    on every ``step``-th pixel centre (a cheap check before rendering)."""

    us, vs = np.meshgrid(np.arange(0, width, step), np.arange(0, height, step))
    pix = np.stack([us.ravel(), vs.ravel(), np.ones(us.size)], 1)
    dirs = pix @ np.linalg.inv(K).T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = np.zeros_like(dirs)

    def first_hit(mesh):
        loc, ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
        d = np.full(len(dirs), np.inf)
        d[ray] = np.linalg.norm(loc, axis=1)
        return d

    d_obj = first_hit(object_mesh)
    d_hand = first_hit(hand_mesh)
    seen = np.isfinite(d_obj)
    if not seen.any():
        return 0.0
    return float(np.mean(d_obj[seen] < d_hand[seen]))


#: Hand in frame: the share of the image side kept free at each border.
FRAME_MARGIN = 0.03


def push_into_frame(points: np.ndarray, K: np.ndarray, width: int, height: int, margin: float = FRAME_MARGIN,
                    max_push: float = 0.6, steps: int = 13) -> np.ndarray | None:
    """The smallest shift (3,) away from the camera, along the ray through the points'
    centre, that brings all ``points`` (N, 3, camera frame, metres) into the image with
    ``margin`` of its side kept free at each border; None when no push up to ``max_push``
    metres does (the points leave the view sideways).  A detector needs the whole hand
    in the frame: this keeps it there without changing what the camera looks at."""
    c = points.mean(0)
    direction = c / np.linalg.norm(c)
    lo = np.array([margin * width - 0.5, margin * height - 0.5])
    hi = np.array([(1 - margin) * width - 0.5, (1 - margin) * height - 0.5])
    for d in np.linspace(0.0, max_push, steps):
        p = points + d * direction
        if (p[:, 2] <= 1e-3).any():
            continue
        uv = (p @ K.T)[:, :2] / p[:, 2:]
        if (uv >= lo).all() and (uv <= hi).all():
            return d * direction
    return None
