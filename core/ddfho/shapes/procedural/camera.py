"""Cameras: a rounded body, a lens barrel (mount ring, optional grip rings, a front
recess) usually off centre, a hand grip bulge, a shutter button, an optional mode
dial, and a viewfinder hump (mirrorless style) or a flash window (compact style).
Width along x, up +z (controls on top), the lens looks along -y."""

from __future__ import annotations

import numpy as np

from ddfho.shapes.procedural.implicit import Field, cylinder, round_box

TARGET_FACES = 14000


def build(rng: np.random.Generator, size: float):
    """A closed camera about ``size`` metres wide (trimesh)."""
    hx = 0.5 * size
    hz = hx * rng.uniform(0.55, 0.72)
    hy = hx * rng.uniform(0.2, 0.34)
    body_r = min(hy, hz) * rng.uniform(0.2, 0.5)
    mirrorless = rng.random() < 0.6

    grip_w = 2.0 * hx * rng.uniform(0.16, 0.26)
    grip_d = rng.uniform(0.008, 0.02) if mirrorless else rng.uniform(0.003, 0.008)
    if mirrorless:
        lens_r = min(hz * rng.uniform(0.6, 0.85), 0.032)
        lens_len = rng.uniform(0.012, min(0.045, 1.6 * hx - 2.0 * hy))
    else:
        lens_r = hz * rng.uniform(0.4, 0.62)
        lens_len = rng.uniform(0.004, 0.015)
    x_min = -hx + lens_r + 0.004
    x_max = min(hx - grip_w - lens_r - 0.003, 0.25 * hx)
    if x_max < x_min:  # lens too wide for the space left of the grip
        lens_r = 0.5 * (2.0 * hx - grip_w - 0.007)
        x_min = x_max = -hx + lens_r + 0.004
    lens_x = rng.uniform(x_min, x_max)
    lens_z = rng.uniform(-0.2, 0.05) * hz
    lens_z = float(np.clip(lens_z, -hz + lens_r + 0.002, hz - lens_r - 0.002)) if lens_r < hz - 0.002 else 0.0

    shutter_r, shutter_h = rng.uniform(0.0035, 0.0055), rng.uniform(0.002, 0.004)
    hump_h = rng.uniform(0.008, 0.016) if mirrorless and rng.random() < 0.8 else 0.0
    dial_r, dial_h = (rng.uniform(0.007, 0.011), rng.uniform(0.003, 0.006)) if rng.random() < 0.6 else (0.0, 0.0)
    top = hz + max(shutter_h, hump_h, dial_h)

    spacing = np.full(3, size / 135.0)
    pad = 3.0 * spacing
    lo = np.array([-hx, -hy - max(lens_len, grip_d), -hz]) - pad
    hi = np.array([hx, hy, top]) + pad
    field = Field(lo, hi, spacing)
    field.add(lambda x, y, z: round_box(x, y, z, hx, hy, hz, body_r))

    # Lens barrel along -y: mount ring, barrel, optional grip rings, front recess.
    y_face = -hy
    y_front = y_face - lens_len
    mount_r, mount_len = lens_r * rng.uniform(1.04, 1.12), min(rng.uniform(0.003, 0.005), 0.5 * lens_len)
    round_r = min(0.0015, 0.3 * lens_len)

    def barrel(r, y0, y1, rounding):
        field.add(
            lambda x, y, z: cylinder(x - lens_x, z - lens_z, y - 0.5 * (y0 + y1), r, 0.5 * (y0 - y1), rounding),
            (lens_x - r, y1, lens_z - r), (lens_x + r, y0, lens_z + r), blend=0.0012,
        )

    barrel(lens_r, y_face + 0.003, y_front, round_r)
    barrel(mount_r, y_face + 0.003, y_face - mount_len, 0.5 * round_r)
    if mirrorless and lens_len > 0.02 and rng.random() < 0.6:
        ring_y = y_face - lens_len * rng.uniform(0.45, 0.7)
        barrel(lens_r * 1.03, ring_y + 0.003, ring_y - rng.uniform(0.004, 0.008), 0.0008)
    glass_r = lens_r * rng.uniform(0.68, 0.82)
    depth = min(rng.uniform(0.0015, 0.004), 0.8 * lens_len)
    y0, y1 = y_front - 0.005, y_front + depth  # from in front of the lens into it
    field.cut(
        lambda x, y, z: cylinder(x - lens_x, z - lens_z, y - 0.5 * (y0 + y1), glass_r, 0.5 * (y1 - y0), 0.0005),
        (lens_x - glass_r, y0, lens_z - glass_r), (lens_x + glass_r, y1, lens_z + glass_r), blend=0.0006,
    )

    # Grip bulge on the +x side of the front.
    gx, gz = hx - 0.5 * grip_w, -hz * rng.uniform(0.0, 0.1)
    ghz = hz * rng.uniform(0.75, 0.92)
    g_in = 0.5 * hy
    gy = -hy - grip_d + 0.5 * (grip_d + g_in)
    ghy = 0.5 * (grip_d + g_in)
    g_r = min(0.5 * grip_w, ghy, ghz) * rng.uniform(0.6, 0.95)
    field.add(
        lambda x, y, z: round_box(x - gx, y - gy, z - gz, 0.5 * grip_w, ghy, ghz, g_r),
        (hx - grip_w, -hy - grip_d, gz - ghz), (hx, gy + ghy, gz + ghz), blend=0.004,
    )

    # Shutter button (and mode dial) on the top plate.
    sx, sy = gx, -hy * rng.uniform(0.0, 0.5)
    _top_cylinder(field, sx, sy, hz, shutter_r, shutter_h, 0.0008)
    if dial_r:
        dx = sx - shutter_r - dial_r - rng.uniform(0.002, 0.006)
        if dx - dial_r > -hx + 0.004 and (not hump_h or dx - dial_r > lens_x + 0.02):
            _top_cylinder(field, dx, min(0.0, hy - dial_r - 0.002), hz, dial_r, dial_h, 0.001)

    if hump_h:  # viewfinder hump above the lens, narrowing upwards
        vw = hx * rng.uniform(0.2, 0.3)
        vd = hy * rng.uniform(0.6, 0.9)
        z0 = hz - 0.004

        def hump(x, y, z):
            t = np.clip((z - z0) / (hump_h + 0.004), 0.0, 1.0)
            taper = 1.0 - 0.35 * t
            return round_box(x - lens_x, y, z - (z0 + 0.5 * (hump_h + 0.004)), vw * taper, vd, 0.5 * (hump_h + 0.004),
                             min(0.003, 0.4 * hump_h))

        field.add(hump, (lens_x - vw, -vd, z0), (lens_x + vw, vd, hz + hump_h), blend=0.003)
    elif not mirrorless and rng.random() < 0.6:  # flash window on the front, top left
        fw, fh = rng.uniform(0.006, 0.012), rng.uniform(0.003, 0.005)
        fx, fz = -hx + body_r + fw + 0.003, hz - body_r - fh - 0.002
        field.add(
            lambda x, y, z: round_box(x - fx, y + hy, z - fz, fw, 0.0015, fh, 0.001),
            (fx - fw, -hy - 0.0015, fz - fh), (fx + fw, -hy + 0.0015, fz + fh), blend=0.001,
        )
    return field.to_mesh(TARGET_FACES)


def _top_cylinder(field: Field, cx: float, cy: float, hz: float, r: float, h: float, rounding: float) -> None:
    """A vertical cylinder of radius r standing h metres above the top face z = hz."""
    z0, z1 = hz - 0.003, hz + h
    field.add(
        lambda x, y, z: cylinder(x - cx, y - cy, z - 0.5 * (z0 + z1), r, 0.5 * (z1 - z0), rounding),
        (cx - r, cy - r, z0), (cx + r, cy + r, z1), blend=0.001,
    )
