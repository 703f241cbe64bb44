"""A tiny hand + box scene in the OpenCV camera frame, and its object mask (for fixtures)."""

import numpy as np
import torch
import trimesh

from ddfho.data.official import rigid
from ddfho.geometry.frames import hand_to_world


def make_scene(hand, W=96, H=96, f=150.0, seed=0, K=None):
    """Hand + box in front of a camera ``K`` (default: focal ``f``, centred); OpenCV frame."""
    rng = np.random.default_rng(seed)
    pose = rng.normal(0, 0.15, 45)
    pose[2::3] = np.abs(pose[2::3]) + 0.3  # curl a little
    axis = np.array([1, 0.3, 0.2]) / np.linalg.norm([1, 0.3, 0.2])
    go = (2.2 + 0.2 * seed) * axis  # axis-angle, radians
    dt = hand.v_template.dtype
    with torch.no_grad():
        out = hand(pose=torch.as_tensor(pose, dtype=dt), vertices=False)
        j0 = hand.rest_joints()[0, 0].double()
    ext = out.extended_joints[0].double().numpy()
    c_h = ext[1] + np.array([0.0, -0.08, 0.0])
    transl = np.array([0.0, 0.0, 0.5]) - ext[0]  # wrist near the optical axis
    h2c = hand_to_world(torch.as_tensor(go), torch.as_tensor(transl), j0).numpy()
    # aim the wrist-to-centre point at z = 0.5 on the axis
    cc = h2c[:3, :3] @ c_h + h2c[:3, 3]
    transl = transl + np.array([0.0, 0.0, 0.5]) - cc
    h2c = hand_to_world(torch.as_tensor(go), torch.as_tensor(transl), j0).numpy()
    with torch.no_grad():
        kp = hand(global_orient=torch.as_tensor(go, dtype=dt), pose=torch.as_tensor(pose, dtype=dt),
                  transl=torch.as_tensor(transl, dtype=dt), vertices=False).keypoints[0].double().numpy()
    mesh = trimesh.creation.box(extents=(0.06, 0.08, 0.1))
    R = trimesh.transformations.rotation_matrix(0.4 + seed, [0.2, 1, 0.1])[:3, :3]
    o2c = rigid(R, np.array([0.01, -0.01, 0.5]))
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]]) if K is None else np.asarray(K, float)
    mask = render_mask(mesh, o2c, K, W, H)
    image = np.zeros((H, W, 3), np.uint8)
    image[..., 0] = 40
    image[mask] = (200, 120, 30)
    return dict(pose=pose, global_orient=go, transl=transl, j0=j0.numpy(), keypoints=kp, mesh=mesh,
                object_to_camera=o2c, K=K, mask=mask, image=image, W=W, H=H)


def render_mask(mesh, o2c, K, W, H):
    vc = mesh.vertices @ o2c[:3, :3].T + o2c[:3, 3]
    m = trimesh.Trimesh(vc, mesh.faces, process=False)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], -1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hit = m.ray.intersects_any(np.zeros_like(d), d)
    return hit.reshape(H, W)
