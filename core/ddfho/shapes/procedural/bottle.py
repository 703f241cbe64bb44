"""Bottles: a lathe body (straight, waisted, bellied or tapered), a shoulder, a neck
with an optional support ring, and a screw cap (optionally knurled); the body's
cross-section may be elliptic or a rounded square.  Height along +z, cap up."""

from __future__ import annotations

import numpy as np

from ddfho.shapes.procedural.lathe import (
    Profile,
    band,
    cylindrical,
    radial_ridges,
    revolve,
    section_factor,
    smoothstep,
    warp_cross_section,
)


def _body_shape(rng, style: str):
    """Radius multiplier m(u), u in [0, 1] from the bottom to the shoulder, m ~ 1 near u = 0."""
    if style == "waist":
        depth, centre, width = rng.uniform(0.07, 0.18), rng.uniform(0.4, 0.65), rng.uniform(0.12, 0.22)
        return lambda u: 1.0 - depth * np.exp(-(((u - centre) / width) ** 2)) * smoothstep(0.0, 0.15, u)
    if style == "belly":
        amount = rng.uniform(0.05, 0.15)
        return lambda u: 1.0 + amount * np.sin(np.pi * u) ** 2
    if style == "taper":
        amount = rng.uniform(-0.2, 0.12)
        return lambda u: 1.0 + amount * u**2
    return lambda u: np.ones_like(u)


def build(rng: np.random.Generator, size: float):
    """A closed bottle about ``size`` metres tall (trimesh, metres, axis +z)."""
    height = size
    radius = float(np.clip(height * rng.uniform(0.13, 0.22), 0.02, 0.045))
    shape = _body_shape(rng, rng.choice(["straight", "waist", "belly", "taper"], p=[0.4, 0.2, 0.2, 0.2]))

    f_cap, f_neck, f_shoulder = rng.uniform(0.05, 0.09), rng.uniform(0.03, 0.16), rng.uniform(0.08, 0.26)
    z_cap = height * (1.0 - f_cap)
    z_neck = z_cap - height * f_neck
    z_shoulder = z_neck - height * f_shoulder
    r_neck = float(np.clip(radius * rng.uniform(0.3, 0.55), 0.009, 0.7 * radius))
    r_cap = r_neck * rng.uniform(1.04, 1.25) + 0.0005
    cap_round = min(0.3 * r_cap, 0.35 * (height - z_cap))
    bevel = radius * rng.uniform(0.08, 0.3)
    step = height / 40.0

    # Bottom: flat, or a punt (domed recess) rising to the axis.
    if rng.random() < 0.4:
        punt_r, punt_h = (radius - bevel) * rng.uniform(0.6, 0.9), rng.uniform(0.002, 0.01)
        rs = np.linspace(0.0, punt_r, 8)
        p = Profile(0.0, punt_h).curve(rs[1:], punt_h * 0.5 * (1.0 + np.cos(np.pi * rs[1:] / punt_r)))
        p.to(radius - bevel, 0.0)
    else:
        p = Profile(0.0, 0.0).to(radius - bevel, 0.0, step)
    p.arc(radius - bevel, bevel, bevel, -0.5 * np.pi, 0.0, 6)

    # Body.
    u = np.linspace(bevel / z_shoulder, 1.0, 24)[1:]
    p.curve(radius * shape(u), u * z_shoulder)
    r_top = radius * float(shape(np.array([1.0]))[0])

    # Shoulder: leaves the body vertically (no crease), reaches the neck as a blend
    # of a domed (soda), a rounded-cone (water) and an S-shaped (wine) shoulder.
    t = np.linspace(0.0, 1.0, 16)[1:]
    w = rng.dirichlet([1.0, 1.0, 1.0])
    s = w[0] * (1.0 - np.sqrt(np.clip(1.0 - t * t, 0.0, None))) + w[1] * (1.0 - np.cos(0.5 * np.pi * t)) \
        + w[2] * t * t * (3.0 - 2.0 * t)
    p.curve(r_top - (r_top - r_neck) * s, z_shoulder + (z_neck - z_shoulder) * t)

    # Neck, with an optional support ring below the cap.
    if rng.random() < 0.5 and z_cap - z_neck > 0.008:
        ring_z = z_cap - rng.uniform(0.003, min(0.012, z_cap - z_neck - 0.004))
        ring_r, ring_h = r_neck + rng.uniform(0.0015, 0.003), 0.0015
        p.to(r_neck, ring_z - ring_h).to(ring_r, ring_z - 0.4 * ring_h).to(ring_r, ring_z).to(r_neck, ring_z)
    p.to(r_neck, z_cap)

    # Cap: a step out, the side, a rounded top edge, and an optional sport-cap nub.
    p.to(r_cap - 0.0004, z_cap).to(r_cap, z_cap + 0.0004).to(r_cap, height - cap_round, step)
    p.arc(r_cap - cap_round, height - cap_round, cap_round, 0.0, 0.5 * np.pi, 6)
    if rng.random() < 0.2:
        nub_r = r_cap * rng.uniform(0.35, 0.6)
        nub_h = rng.uniform(0.004, 0.01)
        p.to(nub_r, height).to(nub_r, height + nub_h - 0.001).to(nub_r - 0.001, height + nub_h)
        p.to(0.0, height + nub_h)
    else:
        p.to(0.0, height, step)

    knurl = int(rng.integers(18, 31)) if rng.random() < 0.5 else 0
    sections = max(96, 4 * knurl)
    mesh = revolve(p.array(), sections)

    if knurl:
        radial_ridges(mesh, knurl, rng.uniform(0.0004, 0.0008), band(z_cap + 0.0015, height - cap_round, 0.0015))
    if rng.random() < 0.4:  # elliptic or rounded-square body
        theta = cylindrical(mesh.vertices)[1]
        if rng.random() < 0.5:
            factor = section_factor(theta, aspect=rng.uniform(0.55, 0.85), power=rng.uniform(2.0, 3.0))
        else:
            factor = section_factor(theta, power=rng.uniform(3.0, 6.0)) * 0.92
        warp_cross_section(mesh, factor, lambda z: smoothstep(z_neck, z_shoulder, z))  # round at the neck
    return mesh
