"""The render tests' independent reference: one Embree ray per pixel centre (trimesh)."""

import numpy as np
import trimesh


def pixel_rays(K, width, height):
    """One ray per pixel centre (OpenCV camera frame): pixel (u, v) = image[v, u],
    (0, 0) the centre of the top-left pixel, u = fx x/z + cx (docs/conventions.md)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.zeros_like(d), d


def raycast(meshes, K, width, height):
    """Label image (0 background, i+1 for meshes[i]) and z-depth of the first hit per pixel.

    ``meshes``: list of (vertices, faces) in the OpenCV camera frame (a None entry is skipped
    but keeps its label number).
    """
    parts, labels = [], []
    for i, m in enumerate(meshes):
        if m is None:
            continue
        v, f = m
        parts.append(trimesh.Trimesh(np.asarray(v, np.float64), np.asarray(f), process=False))
        labels.append(np.full(len(f), i + 1))
    mesh = trimesh.util.concatenate(parts)
    face_label = np.concatenate(labels)
    assert trimesh.ray.has_embree, "embreex is needed for the reference ray cast"
    ray = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh)
    o, d = pixel_rays(K, width, height)
    loc, idx_ray, idx_tri = ray.intersects_location(o, d, multiple_hits=False)
    segm = np.zeros(width * height, np.uint8)
    depth = np.zeros(width * height, np.float64)
    segm[idx_ray] = face_label[idx_tri]
    depth[idx_ray] = loc[:, 2]
    return segm.reshape(height, width), depth.reshape(height, width)


def iou(a, b):
    union = np.logical_or(a, b).sum()
    return np.logical_and(a, b).sum() / union if union else 1.0


def mesh_of(tm, translate=(0.0, 0.0, 0.0)):
    tm = tm.copy()
    tm.apply_translation(translate)
    return np.asarray(tm.vertices), np.asarray(tm.faces)
