"""Cellphones: a rounded slab with a raised camera module (corner square, vertical
strip, centred disc or full-width bar) carrying lens rings, and side button ridges.
Long side along z, thickness along y; the screen faces -y, the camera +y."""

from __future__ import annotations

import numpy as np

from ddfho.shapes.procedural.implicit import Field, cylinder, extrude, round_rect, slab

TARGET_FACES = 12000


def build(rng: np.random.Generator, size: float):
    """A closed phone whose height (z) is about ``size`` metres (trimesh)."""
    hz = 0.5 * size
    hx = 0.5 * size * rng.uniform(0.44, 0.52)
    hy = 0.5 * rng.uniform(0.0072, 0.0105)
    corner = 2.0 * hx * rng.uniform(0.07, 0.16)
    edge = hy * rng.uniform(0.45, 0.95)
    bump = rng.uniform(0.0008, 0.0022)
    lens_h = rng.uniform(0.0003, 0.0009)
    button_out = rng.uniform(0.0004, 0.0008)

    spacing = np.array([size / 190.0, 0.00035, size / 170.0])
    pad = 3.0 * spacing
    lo = np.array([-hx - button_out, -hy, -hz]) - pad
    hi = np.array([hx + button_out, hy + bump + lens_h, hz]) + pad
    field = Field(lo, hi, spacing)
    field.add(lambda x, y, z: slab(x, y, z, hx, hy, hz, corner, edge))

    # Camera module on the back (+y): rounded rectangle standing ``bump`` proud.
    side = rng.choice([-1.0, 1.0])
    margin = edge + rng.uniform(0.003, 0.007)
    style = rng.choice(["square", "strip", "disc", "bar"], p=[0.4, 0.25, 0.15, 0.2])
    if style == "square":
        mx = mz = 2.0 * hx * rng.uniform(0.15, 0.22)
        cx, cz, mr = side * (hx - margin - mx), hz - margin - mz, mx * rng.uniform(0.25, 0.5)
    elif style == "strip":
        mx, mz = 2.0 * hx * rng.uniform(0.06, 0.09), hz * rng.uniform(0.14, 0.22)
        cx, cz, mr = side * (hx - margin - mx), hz - margin - mz, mx * rng.uniform(0.6, 1.0)
    elif style == "disc":
        mx = mz = mr = 2.0 * hx * rng.uniform(0.14, 0.2)
        cx, cz = 0.0, hz - margin - mz
    else:
        mx, mz = hx - edge - 0.001, hz * rng.uniform(0.06, 0.09)
        cx, cz, mr = 0.0, hz * rng.uniform(0.6, 0.72), mz * rng.uniform(0.5, 1.0)
    y0, y1 = hy - 0.001, hy + bump
    field.add(
        lambda x, y, z: extrude(round_rect(x - cx, z - cz, mx, mz, mr), y - 0.5 * (y0 + y1), 0.5 * (y1 - y0), 0.4 * bump),
        (cx - mx, y0, cz - mz), (cx + mx, y1, cz + mz), blend=0.0006,
    )

    # Lenses: discs on the module.
    count = int(rng.integers(1, 4)) if style != "bar" else int(rng.integers(2, 4))
    lr = min(mx, mz) * (0.55 if count == 1 else 0.4) * rng.uniform(0.8, 1.0)
    if style == "bar":
        lr = 0.8 * mz
        centres = [(cx + side * (mx - 0.3 * mz - (2.2 * lr) * i - lr), cz) for i in range(count)]
    elif style == "strip":
        centres = [(cx, cz + mz - mx - (mz - mx) * 2 * i / max(count - 1, 1)) for i in range(count)]
        lr = min(lr, 0.8 * mx, mz / (count + 0.5))
    else:
        ring = [(-0.45, 0.45), (0.45, -0.45), (-0.45, -0.45)] if count > 1 else [(0.0, 0.0)]
        centres = [(cx + mx * a, cz + mz * b) for a, b in ring[:count]]
    ly0, ly1 = y1 - 0.0005, y1 + lens_h
    for lx, lz in centres:
        field.add(
            lambda x, y, z, lx=lx, lz=lz: cylinder(x - lx, z - lz, y - 0.5 * (ly0 + ly1), lr, 0.5 * (ly1 - ly0), 0.6 * lens_h),
            (lx - lr, ly0, lz - lr), (lx + lr, ly1, lz + lr), blend=0.0002,
        )

    # Side buttons: ridges standing out of the +x edge (and maybe one on -x).
    z_top = hz * rng.uniform(0.25, 0.55)
    for i in range(int(rng.integers(1, 4))):
        length = rng.uniform(0.004, 0.012)
        z_c = z_top - i * (2.0 * length + 0.004)
        if z_c - length < -0.6 * hz:
            break
        _add_ridge(field, hx, z_c, length, hy, button_out)
    if rng.random() < 0.5:
        _add_ridge(field, -hx, hz * rng.uniform(0.2, 0.5), rng.uniform(0.006, 0.014), hy, button_out)
    return field.to_mesh(TARGET_FACES)


def _add_ridge(field: Field, x_edge: float, z_c: float, half_len: float, hy: float, out: float) -> None:
    """A button ridge of half length ``half_len`` (z) on the side face at x = x_edge."""
    hw = 0.4 * hy
    sign = np.sign(x_edge)
    x0 = x_edge - sign * 0.0015
    x1 = x_edge + sign * out
    cxr, hxr = 0.5 * (x0 + x1), 0.5 * abs(x1 - x0)
    field.add(
        lambda x, y, z: extrude(round_rect(y, z - z_c, hw, half_len, 0.9 * hw), x - cxr, hxr, 0.4 * out),
        (min(x0, x1), -hw, z_c - half_len), (max(x0, x1), hw, z_c + half_len), blend=0.0003,
    )
