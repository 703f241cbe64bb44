"""Jars: a wide lathe body (round, polygonal or rounded-square cross-section), a
shoulder, a short neck and a screw lid as wide as the neck or wider, with a
horizontal ridge and/or knurling and an optional recessed top panel.  Axis +z,
lid up."""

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

#: Widest jar body a hand spans comfortably (m).
_MAX_DIAMETER = 0.11


def build(rng: np.random.Generator, size: float):
    """A closed jar whose largest extent is about ``size`` metres (trimesh, axis +z)."""
    if size <= _MAX_DIAMETER and rng.random() < 0.4:
        diameter, height = size, size * rng.uniform(0.7, 1.0)
    else:
        height = size
        diameter = rng.uniform(min(max(0.05, height / 1.7), 0.1), min(_MAX_DIAMETER, height))
    radius = 0.5 * diameter
    wide_mouth = rng.random() < 0.5
    if wide_mouth:
        r_neck = radius * rng.uniform(0.86, 0.95)
        r_lid = max(radius * rng.uniform(0.97, 1.04), r_neck + 0.0015)
    else:
        r_neck = radius * rng.uniform(0.6, 0.8)
        r_lid = r_neck * rng.uniform(1.04, 1.12) + 0.001
    lid_h = float(np.clip(height * rng.uniform(0.1, 0.2), 0.01, 0.03))
    neck_h = rng.uniform(0.003, 0.008)
    shoulder_h = (radius - r_neck) * rng.uniform(1.0, 2.0) + 0.003 if wide_mouth else height * rng.uniform(0.12, 0.22)
    z_lid = height - lid_h
    z_neck = z_lid - neck_h
    z_shoulder = z_neck - shoulder_h
    bevel = radius * rng.uniform(0.06, 0.18)
    step = height / 30.0

    p = Profile(0.0, 0.0).to(radius - bevel, 0.0, step)
    p.arc(radius - bevel, bevel, bevel, -0.5 * np.pi, 0.0, 6)
    belly = rng.uniform(-0.04, 0.06)
    u = np.linspace(0.0, 1.0, 14)[1:]
    p.curve(radius * (1.0 + belly * np.sin(np.pi * u)), bevel + (z_shoulder - bevel) * u)
    phi = np.linspace(0.0, 0.5 * np.pi, 12)[1:]
    p.curve(r_neck + (radius - r_neck) * np.cos(phi), z_shoulder + shoulder_h * np.sin(phi))
    if rng.random() < 0.5:  # glass bead at the neck
        b = min(0.0015, 0.3 * neck_h)
        p.to(r_neck, z_neck + b).to(r_neck + 0.0012, z_neck + 2 * b).to(r_neck, z_neck + 3 * b)
    p.to(r_neck, z_lid)

    # Lid: skirt with an optional horizontal ridge, rounded top edge, optional top panel.
    round_r = lid_h * rng.uniform(0.12, 0.3)
    p.to(r_lid - 0.0005, z_lid).to(r_lid, z_lid + 0.0005)
    if rng.random() < 0.6:
        rz = z_lid + lid_h * rng.uniform(0.15, 0.3)
        rh, ro = lid_h * rng.uniform(0.12, 0.2), rng.uniform(0.0008, 0.0015)
        p.to(r_lid, rz).to(r_lid + ro, rz + 0.3 * rh).to(r_lid + ro, rz + 0.7 * rh).to(r_lid, rz + rh)
    p.to(r_lid, height - round_r)
    p.arc(r_lid - round_r, height - round_r, round_r, 0.0, 0.5 * np.pi, 6)
    if rng.random() < 0.5:
        inset = rng.uniform(0.0005, 0.0012)
        edge = r_lid - round_r - rng.uniform(0.002, 0.005)
        p.to(edge, height).to(edge - inset, height - inset).to(0.0, height - inset, step)
    else:
        p.to(0.0, height, step)

    mesh = revolve(p.array(), 120)
    if rng.random() < 0.5:
        count = int(rng.choice([20, 24, 30]))
        radial_ridges(mesh, count, rng.uniform(0.0004, 0.0009), band(z_lid + 0.001, height - round_r, 0.001))
    shape = rng.choice(["round", "polygon", "square"], p=[0.6, 0.2, 0.2])
    if shape != "round":
        theta = cylindrical(mesh.vertices)[1]
        if shape == "polygon":
            factor = section_factor(theta, sides=int(rng.choice([6, 8])), polygon=rng.uniform(0.6, 0.9))
        else:
            factor = section_factor(theta, power=rng.uniform(3.0, 5.0)) * 0.92
        top = z_shoulder + 0.4 * shoulder_h
        warp_cross_section(mesh, factor, lambda z: smoothstep(top, z_shoulder, z))
    return mesh
