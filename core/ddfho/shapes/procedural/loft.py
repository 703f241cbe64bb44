"""Lofted solids: closed cross-section rings stacked along +z, capped with points.

Each ring is a simple closed curve in a plane z = const; consecutive rings are
joined by quads and the two ends by triangle fans to an apex point (a rounded butt,
a sharp tip).  Heights strictly increase, so the surface cannot cross itself.
"""

from __future__ import annotations

import numpy as np


def superellipse(n: int, half_u, half_v, power, center_u=0.0) -> tuple[np.ndarray, np.ndarray]:
    """(S, n) ring coordinates of |u/a|^p + |v/b|^p = 1 for S sections at once.

    Args:
        n: points per ring (counter-clockwise seen from +z).
        half_u, half_v, power, center_u: (S,) or scalars; semi-axes in metres and the
            exponent (2 = ellipse, larger = boxier).
    Returns:
        u, v: (S, n) coordinates in metres.
    """
    t = 2.0 * np.pi * np.arange(n) / n
    c, s = np.cos(t), np.sin(t)
    half_u, half_v, power, center_u = (np.atleast_1d(np.asarray(a, dtype=np.float64))[:, None]
                                       for a in (half_u, half_v, power, center_u))
    e = 2.0 / power
    u = center_u + half_u * np.sign(c) * np.abs(c) ** e
    v = half_v * np.sign(s) * np.abs(s) ** e
    return u, v


def loft(rings: np.ndarray, start_apex: np.ndarray, end_apex: np.ndarray):
    """Closed trimesh through (S, N, 3) rings, capped by fans to the two apex points (3,).

    Rings must be ordered by increasing z, the apexes below the first and above the
    last ring.  Normals are made outward.
    """
    import trimesh

    rings = np.asarray(rings, dtype=np.float64)
    s, n = rings.shape[:2]
    verts = np.vstack([rings.reshape(-1, 3), start_apex, end_apex])
    i = np.arange(s - 1)[:, None] * n
    j = np.arange(n)[None, :]
    a, b = i + j, i + (j + 1) % n
    c, d = a + n, b + n
    quads = np.stack([np.stack([a, b, d], -1), np.stack([a, d, c], -1)], axis=2).reshape(-1, 3)
    first, last = s * n, s * n + 1
    ring0, ring1 = np.arange(n), (s - 1) * n + np.arange(n)
    cap0 = np.stack([np.full(n, first), np.roll(ring0, -1), ring0], -1)
    cap1 = np.stack([np.full(n, last), ring1, np.roll(ring1, -1)], -1)
    mesh = trimesh.Trimesh(verts, np.vstack([quads, cap0, cap1]), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh
