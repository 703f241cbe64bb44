"""Cans: a drink can (domed bottom, necked top, rolled rim) or a food can (double
seams, beads), with a recessed lid and an optional pull tab raised on it.
Axis +z, lid up; the tab points along +x so the plane y = 0 stays a mirror plane."""

from __future__ import annotations

import numpy as np

from ddfho.shapes.procedural.implicit import round_rect
from ddfho.shapes.procedural.lathe import Profile, lift_top, revolve, smoothstep


def _drink_profile(rng, height: float) -> tuple[Profile, float, float]:
    radius = float(np.clip(height * rng.uniform(0.18, 0.28), 0.024, 0.035))
    p = Profile(0.0, rng.uniform(0.005, 0.01))
    r_ring = radius * rng.uniform(0.68, 0.8)
    rs = np.linspace(0.0, r_ring, 10)[1:]
    p.curve(rs, p.end[1] * (1.0 - (rs / r_ring) ** 2))
    h_base = rng.uniform(0.006, 0.012)
    phi = np.linspace(0.0, 0.5 * np.pi, 9)[1:]
    p.curve(r_ring + (radius - r_ring) * np.sin(phi), h_base * (1.0 - np.cos(phi)))
    neck_h, r_top = rng.uniform(0.008, 0.016), radius * rng.uniform(0.8, 0.9)
    rim_r = 0.0011
    z_neck = height - neck_h - 2.0 * rim_r
    p.to(radius, z_neck, height / 12.0)
    t = np.linspace(0.0, 1.0, 10)[1:]
    p.curve(radius - (radius - r_top) * t * t * (3 - 2 * t), z_neck + neck_h * t)
    p.arc(r_top - rim_r, height - rim_r, rim_r, 0.0, np.pi, 6)
    recess = rng.uniform(0.004, 0.007)
    r_lid = r_top - 2.0 * rim_r - 0.001
    p.to(r_lid + 0.001, height - recess + 0.001).to(r_lid, height - recess)
    return p, r_lid, height - recess


def _food_profile(rng, height: float, radius: float) -> tuple[Profile, float, float]:
    seam_h, seam_out = 0.0035, 0.0008
    rec_b, rec_t = rng.uniform(0.002, 0.004), rng.uniform(0.002, 0.004)
    p = Profile(0.0, rec_b).to(radius - 0.0025, rec_b).to(radius - 0.0015, 0.0005).to(radius - 0.001, 0.0)
    p.to(radius + 0.6 * seam_out, 0.0).to(radius + seam_out, 0.45 * seam_h).to(radius + 0.6 * seam_out, 0.85 * seam_h)
    p.to(radius, seam_h)
    z0, z1 = seam_h + 0.12 * height, height - seam_h - 0.12 * height
    beads = int(rng.integers(4, 10)) if rng.random() < 0.6 else 0
    if beads and z1 - z0 > 0.01:
        depth = rng.uniform(0.0005, 0.001)
        z = np.linspace(z0, z1, 6 * beads + 1)
        p.to(radius, z0, height / 12.0)
        p.curve(radius - depth * 0.5 * (1.0 - np.cos(2.0 * np.pi * beads * (z - z0) / (z1 - z0))), z)
    p.to(radius, height - seam_h, height / 12.0)
    p.to(radius + 0.6 * seam_out, height - 0.85 * seam_h).to(radius + seam_out, height - 0.45 * seam_h)
    p.to(radius + 0.6 * seam_out, height).to(radius - 0.001, height).to(radius - 0.0015, height - 0.0005)
    r_lid = radius - 0.0025
    p.to(r_lid, height - rec_t)
    return p, r_lid, height - rec_t


def build(rng: np.random.Generator, size: float):
    """A closed can whose largest extent is about ``size`` metres (trimesh, axis +z)."""
    if rng.random() < 0.55:
        height = size
        p, r_lid, z_lid = _drink_profile(rng, height)
    else:
        if size <= 0.105 and rng.random() < 0.5:  # wide and low (tuna, pet food)
            diameter, height = size, size * rng.uniform(0.4, 0.9)
        else:  # tall (soup, beans), at most 105 mm across
            height = size
            diameter = rng.uniform(min(max(0.055, height / 1.6), 0.1), min(0.105, height))
        p, r_lid, z_lid = _food_profile(rng, height, 0.5 * diameter)
    tab = rng.random() < 0.75
    p.to(0.0, z_lid, max(0.0008, r_lid / 24.0) if tab else r_lid / 8.0)  # fine rings under a tab
    mesh = revolve(p.array(), 112 if tab else 96)
    if tab:
        v = mesh.vertices
        flat = (np.abs(v[:, 2] - z_lid) < 1e-7) & (np.hypot(v[:, 0], v[:, 1]) < r_lid - 1e-4)
        length = r_lid * rng.uniform(0.55, 0.8)
        half_w = 0.5 * length * rng.uniform(0.4, 0.55)
        cx = 0.5 * length - 0.2 * r_lid
        d = round_rect(v[:, 0] - cx, v[:, 1], 0.5 * length, half_w, 0.9 * half_w)
        lift = rng.uniform(0.0007, 0.0012) * smoothstep(0.0006, -0.0006, d)
        if rng.random() < 0.6:  # ring-pull: a hole through the tab's outer half
            hole = round_rect(v[:, 0] - (cx + 0.18 * length), v[:, 1], 0.22 * length, 0.55 * half_w, 0.5 * half_w)
            lift *= smoothstep(-0.0004, 0.0004, hole)
        lift_top(mesh, lift, flat)
    return mesh
