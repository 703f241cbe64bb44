"""Bowls: a closed solid shell (outer wall, rounded rim, inner wall offset by the wall
thickness) on a foot ring.  The wall is a quarter superellipse (conical to round to
steep), optionally flared at the rim.  Axis +z, opening up."""

from __future__ import annotations

import numpy as np

from ddfho.shapes.procedural.lathe import Profile, revolve, smoothstep


def _wall(rng, r_base: float, radius: float, z_base: float, z_top: float, n: int = 32) -> np.ndarray:
    """(n, 2) outer wall from (r_base, z_base), starting horizontally, to (radius, z_top).

    A quarter superellipse with power >= 2 (round to boxy), so its curvature stays
    finite at both ends and the wall can be offset inwards."""
    power = rng.uniform(2.0, 2.8)
    phi = np.linspace(0.0, 0.5 * np.pi, n)
    e = 2.0 / power
    r = r_base + (radius - r_base) * np.sin(phi) ** e
    z = z_base + (z_top - z_base) * (1.0 - np.cos(phi) ** e)
    if rng.random() < 0.35:  # flared lip
        flare = rng.uniform(0.02, 0.06) * radius
        r = r + flare * smoothstep(0.7, 1.0, phi / (0.5 * np.pi))
    return np.column_stack([r, z])


def _min_radius(curve: np.ndarray) -> float:
    """Smallest radius of curvature (m) of a polyline (circumradius of point triples)."""
    a, b, c = curve[:-2], curve[1:-1], curve[2:]
    ab, bc, ca = (np.linalg.norm(x, axis=1) for x in (b - a, c - b, a - c))
    u, w = b - a, c - a
    cross = np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])
    return float(np.min(ab * bc * ca / np.maximum(2.0 * cross, 1e-18)))


def _normals(curve: np.ndarray) -> np.ndarray:
    """(n, 2) unit normals to the right of a polyline's direction (outward here)."""
    d = np.gradient(curve, axis=0)
    n = np.column_stack([d[:, 1], -d[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def build(rng: np.random.Generator, size: float):
    """A closed bowl about ``size`` metres across the rim (trimesh, axis +z)."""
    radius = 0.5 * size
    height = size * rng.uniform(0.28, 0.5)
    wall = float(np.clip(size * rng.uniform(0.015, 0.03), 0.0025, 0.006))
    foot_h = rng.uniform(0.003, 0.008)
    r_foot = radius * rng.uniform(0.35, 0.55)
    foot_w = rng.uniform(0.003, 0.007)

    outer = _wall(rng, r_foot, radius, foot_h, height - 0.5 * wall)
    wall = min(wall, 0.6 * _min_radius(outer))  # an inward offset must not fold
    normals = _normals(outer)
    normals[0] = (0.0, -1.0)
    inner = outer - wall * normals
    if np.any(np.diff(inner[:, 1]) <= 0) or inner[0, 0] <= 0:
        raise RuntimeError("internal error: bowl wall offset folded")

    # Underside: recessed centre inside the foot ring, the ring, then the wall.
    chamfer = min(0.35 * foot_w, 0.6 * foot_h)
    p = Profile(0.0, foot_h).to(r_foot - foot_w, foot_h, 0.01)
    p.to(r_foot - foot_w + chamfer, 0.0).to(r_foot - chamfer, 0.0).to(r_foot, chamfer)
    p.curve(outer[1:, 0], outer[1:, 1])
    # Rim: half circle from the outer to the inner wall.
    top_out, top_in = outer[-1], inner[-1]
    centre = 0.5 * (top_out + top_in)
    a0 = np.arctan2(*(top_out - centre)[::-1])
    p.arc(centre[0], centre[1], 0.5 * wall, a0, a0 + np.pi, 8)
    p.curve(inner[-2::-1, 0], inner[-2::-1, 1])
    p.to(0.0, inner[0, 1], 0.01)
    return revolve(p.array(), 96)
