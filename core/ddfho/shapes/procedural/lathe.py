"""Lathe solids: a (radius, height) profile revolved about +z, then reshaped.

A profile that starts and ends on the axis (radius 0) and runs counter-clockwise in
the (r, z) plane (outer surface going up, any inner surface coming back down)
revolves into a closed solid with outward normals (``trimesh.creation.revolve``).

Afterwards the solid may be reshaped without breaking it:

- :func:`warp_cross_section` scales the radius by a factor that depends on the angle
  (elliptic, rounded-square or polygonal cross-sections) blended by height; points
  at one height move by the same factor, so the profile never folds.
- :func:`radial_ridges` and :func:`lift_top` add small bumps (knurled caps, a pull
  tab) by displacing vertices along the radius or along +z.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class Profile:
    """Builder for a 2-D polyline of (r, z) points in metres."""

    def __init__(self, r: float, z: float):
        self.points: list[tuple[float, float]] = [(float(r), float(z))]

    @property
    def end(self) -> tuple[float, float]:
        return self.points[-1]

    def to(self, r: float, z: float, step: float | None = None) -> Profile:
        """Straight line to (r, z); split into pieces no longer than ``step`` metres."""
        r0, z0 = self.end
        n = 1 if not step else max(1, int(np.ceil(np.hypot(r - r0, z - z0) / step)))
        for t in np.linspace(0.0, 1.0, n + 1)[1:]:
            self.points.append((r0 + t * (r - r0), z0 + t * (z - z0)))
        return self

    def arc(self, cr: float, cz: float, radius: float, a0: float, a1: float, n: int = 6) -> Profile:
        """Circular arc about (cr, cz) from angle a0 to a1 (radians, from +r towards +z)."""
        for a in np.linspace(a0, a1, n + 1):
            self.points.append((cr + radius * np.cos(a), cz + radius * np.sin(a)))
        return self

    def curve(self, rs, zs) -> Profile:
        """Append sampled points (rs[i], zs[i])."""
        self.points.extend(zip(np.asarray(rs, float), np.asarray(zs, float)))
        return self

    def array(self, min_step: float = 2e-5) -> np.ndarray:
        """(N, 2) points, radii clipped at 0, dropping points closer than ``min_step``
        metres to the previous kept one (slivers would not survive revolving)."""
        p = np.array(self.points, dtype=np.float64)
        p[:, 0] = np.maximum(p[:, 0], 0.0)
        keep = [0]
        for i in range(1, len(p)):
            if np.hypot(*(p[i] - p[keep[-1]])) >= min_step:
                keep.append(i)
        if keep[-1] != len(p) - 1:  # the last point (on the axis) always stays
            keep[-1] = len(p) - 1
        return p[keep]


def revolve(profile: np.ndarray, sections: int):
    """Revolve an (N, 2) axis-to-axis (r, z) profile about +z into a closed trimesh."""
    import trimesh

    profile = np.asarray(profile, dtype=np.float64)
    profile[[0, -1], 0] = 0.0
    mesh = trimesh.creation.revolve(profile, sections=int(sections))  # merges the poles
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def cylindrical(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r, theta, z) of (V, 3) points."""
    return np.hypot(vertices[:, 0], vertices[:, 1]), np.arctan2(vertices[:, 1], vertices[:, 0]), vertices[:, 2]


def section_factor(theta: np.ndarray, aspect: float = 1.0, power: float = 2.0, sides: int = 0, polygon: float = 0.0):
    """Radius factor (V,) of a cross-section relative to a circle, as a function of angle.

    ``aspect`` < 1 squeezes y (ellipse), ``power`` > 2 squares it (superellipse
    |x|^p + |y/aspect|^p = 1), ``sides`` >= 3 with ``polygon`` in (0, 1] blends in a
    regular polygon with that many sides (1 = sharp polygon).
    """
    c, s = np.abs(np.cos(theta)), np.abs(np.sin(theta)) / aspect
    factor = (c**power + s**power) ** (-1.0 / power)
    if sides >= 3 and polygon > 0:
        sector = 2.0 * np.pi / sides
        local = np.mod(theta, sector) - 0.5 * sector
        factor = factor * ((1.0 - polygon) + polygon * np.cos(0.5 * sector) / np.cos(local))
    return factor


def warp_cross_section(mesh, factor: np.ndarray, weight: Callable[[np.ndarray], np.ndarray]):
    """Scale each vertex's radius by ``1 + weight(z) * (factor - 1)`` in place.

    Args:
        mesh: trimesh revolved about +z.
        factor: (V,) radius factor per vertex (:func:`section_factor` of its angle).
        weight: maps heights (V,) to blend weights in [0, 1].
    """
    z = mesh.vertices[:, 2]
    scale = 1.0 + weight(z) * (factor - 1.0)
    v = mesh.vertices.copy()
    v[:, :2] *= scale[:, None]
    mesh.vertices = v
    return mesh


def radial_ridges(mesh, count: int, depth: float, weight: Callable[[np.ndarray], np.ndarray], phase: float = 0.0):
    """Vertical ridges (knurling): push vertices outward by ``depth * weight(z)`` on
    ``count`` crests around the axis, in place."""
    r, theta, z = cylindrical(mesh.vertices)
    bump = depth * weight(z) * np.clip(np.cos(count * (theta - phase)), 0.0, None) ** 0.5
    scale = np.where(r > 1e-9, (r + bump) / np.maximum(r, 1e-9), 1.0)
    v = mesh.vertices.copy()
    v[:, :2] *= scale[:, None]
    mesh.vertices = v
    return mesh


def lift_top(mesh, height: np.ndarray, select: np.ndarray):
    """Raise the selected (V,) vertices by ``height`` (V,) metres along +z, in place (a bump on
    an upward-facing flat region)."""
    v = mesh.vertices.copy()
    v[select, 2] += height[select]
    mesh.vertices = v
    return mesh


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """0 below e0, 1 above e1, C1 in between (e0 > e1 reverses it)."""
    t = np.clip((np.asarray(x, dtype=np.float64) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def band(z0: float, z1: float, ramp: float) -> Callable[[np.ndarray], np.ndarray]:
    """Weight that is 0 outside [z0, z1] and rises to 1 over ``ramp`` metres inside it."""
    ramp = max(min(ramp, 0.5 * (z1 - z0)), 1e-6)
    return lambda z: smoothstep(z0, z0 + ramp, z) * smoothstep(z1, z1 - ramp, z)
