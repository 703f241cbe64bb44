"""Remote controls: a long rounded slab, optionally tapered in width and thickness
(flat front, back bulging), with buttons standing out of the front: power, a D-pad
ring with a centre key, rocker keys and a keypad grid.  Long side along z (top
up), thickness along y, buttons facing -y."""

from __future__ import annotations

import numpy as np

from ddfho.shapes.procedural.implicit import Field, extrude, round_rect, slab

TARGET_FACES = 12000


def build(rng: np.random.Generator, size: float):
    """A closed remote control about ``size`` metres long (trimesh)."""
    hz = 0.5 * size
    hx0 = 0.5 * rng.uniform(0.036, 0.056)  # bottom half width
    hx1 = hx0 * (rng.uniform(0.75, 1.1) if rng.random() < 0.6 else 1.0)
    hy0 = 0.5 * rng.uniform(0.016, 0.026)
    hy1 = hy0 * (rng.uniform(0.65, 1.0) if rng.random() < 0.6 else 1.0)
    corner = min(hx0, hx1) * rng.uniform(0.3, 0.95)
    edge = min(hy0, hy1) * rng.uniform(0.45, 0.9)
    front = -hy1  # flat front face at y = -hy1 (the thinner end's half thickness)

    def lerp(a, b, z):
        return a + (b - a) * np.clip((z + hz) / (2.0 * hz), 0.0, 1.0)

    def body(x, y, z):
        hy = lerp(hy0, hy1, z)
        return slab(x, y - (hy + front), z, lerp(hx0, hx1, z), hy, hz, corner, edge)

    spacing = np.array([size / 270.0, 0.0005, size / 200.0])
    press = rng.uniform(0.001, 0.002)
    pad = 3.0 * spacing
    lo = np.array([-max(hx0, hx1), front - press, -hz]) - pad
    hi = np.array([max(hx0, hx1), front + 2.0 * max(hy0, hy1), hz]) + pad
    field = Field(lo, hi, spacing)
    field.add(body)

    def key(d2_fn, x0, x1, z0, z1, height=press):
        """A key with 2-D outline ``d2_fn(x, z)`` standing ``height`` proud of the front."""
        field.add(
            lambda x, y, z: extrude(d2_fn(x, z), y - front, height, 0.5 * height),
            (x0, front - height, z0), (x1, front + height, z1), blend=0.0006,
        )

    def button(cx, cz, r, height=press):
        key(lambda x, z: np.sqrt((x - cx) ** 2 + (z - cz) ** 2) - r, cx - r, cx + r, cz - r, cz + r, height)

    hx_min = min(hx0, hx1)
    z = hz - max(corner, 0.008) - rng.uniform(0.006, 0.014)
    power_r = rng.uniform(0.003, 0.0045)
    if rng.random() < 0.7:  # power key in a top corner or centred
        button(rng.choice([0.0, -(hx_min - power_r - 0.005)]), z - power_r, power_r)
        z -= 2.0 * power_r + rng.uniform(0.004, 0.01)
    if rng.random() < 0.75:  # D-pad ring and centre key
        ring_r = hx_min * rng.uniform(0.55, 0.75)
        ring_w = rng.uniform(0.003, 0.005)
        cz = z - ring_r
        key(lambda x, zz: np.abs(np.sqrt(x**2 + (zz - cz) ** 2) - (ring_r - 0.5 * ring_w)) - 0.5 * ring_w,
            -ring_r, ring_r, cz - ring_r, cz + ring_r)
        button(0.0, cz, (ring_r - ring_w) * rng.uniform(0.45, 0.65))
        z = cz - ring_r - rng.uniform(0.004, 0.01)
    if rng.random() < 0.6:  # rocker keys left and right
        half_len, half_w = rng.uniform(0.008, 0.014), rng.uniform(0.0035, 0.005)
        cz = z - half_len
        for cx in (-0.55 * hx_min, 0.55 * hx_min):
            key(lambda x, zz, cx=cx: round_rect(x - cx, zz - cz, half_w, half_len, 0.9 * half_w),
                cx - half_w, cx + half_w, cz - half_len, cz + half_len)
        z = cz - half_len - rng.uniform(0.004, 0.01)
    # Keypad: 3 columns of round or rounded-square keys while space remains.
    pitch_x = hx_min * rng.uniform(0.55, 0.62)
    kr = min(0.4 * pitch_x, rng.uniform(0.0025, 0.0038))
    pitch_z = 2.0 * kr + rng.uniform(0.002, 0.005)
    square = rng.random() < 0.4
    rows = int(rng.integers(2, 6))
    bottom = -hz + max(corner, 0.008) + 0.004
    for r in range(rows):
        cz = z - kr - r * pitch_z
        if cz - kr < bottom:
            break
        for c in (-1, 0, 1):
            cx = c * pitch_x
            if square:
                key(lambda x, zz, cx=cx, cz=cz: round_rect(x - cx, zz - cz, kr, 0.8 * kr, 0.5 * kr),
                    cx - kr, cx + kr, cz - kr, cz + kr)
            else:
                button(cx, cz, kr)
    return field.to_mesh(TARGET_FACES)
