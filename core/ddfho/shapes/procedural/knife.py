"""Knives: a lofted solid from a rounded handle (bulge, flared butt, domed end)
through a short bolster into a thin blade that tapers to a point.  The blade is a
wedge (thicker at the spine) at least ~2 mm thick over most of its length.
Length along z (tip at +z), blade width along x (spine +x, edge -x), thickness
along y; the plane y = 0 is a mirror plane."""

from __future__ import annotations

import numpy as np

from ddfho.shapes.procedural.loft import loft, superellipse

RING_POINTS = 48


def _blade_outline(rng, width: float):
    """Width profile g(u) in [0, 1] and spine drop d(u) (metres) along the blade, u in [0, 1]."""
    style = rng.choice(["chef", "utility", "slicer"])
    if style == "chef":  # curved belly up to the tip
        k, m, drop = rng.uniform(1.6, 3.0), rng.uniform(1.5, 2.5), width * rng.uniform(0.0, 0.15)
    elif style == "utility":  # straight edge, spine drops to the point
        k, m, drop = rng.uniform(4.0, 8.0), rng.uniform(1.2, 1.8), width * rng.uniform(0.3, 0.6)
    else:  # long, straight, late taper
        k, m, drop = rng.uniform(6.0, 12.0), rng.uniform(1.5, 3.0), width * rng.uniform(0.0, 0.3)
    j = rng.uniform(2.0, 4.0)
    return (lambda u: np.clip(1.0 - u**k, 0.0, 1.0) ** (1.0 / m)), (lambda u: drop * u**j)


def build(rng: np.random.Generator, size: float):
    """A closed knife about ``size`` metres long (trimesh)."""
    length = size
    handle_len = length * rng.uniform(0.36, 0.48)
    bolster_len = rng.uniform(0.004, 0.012)
    blade_len = length - handle_len - bolster_len

    # Handle: superellipse sections, bulging in the middle, flaring at the butt.
    ha, hb = rng.uniform(0.008, 0.013), rng.uniform(0.006, 0.0095)
    h_power = rng.uniform(2.2, 3.5)
    bulge, flare = rng.uniform(-0.05, 0.15), rng.uniform(0.0, 0.2)
    end_r = min(ha, hb) * rng.uniform(0.6, 1.1)
    alpha = np.linspace(0.12, 0.5 * np.pi, 8)
    z_dome = end_r * (1.0 - np.cos(alpha))
    z_handle = np.concatenate([z_dome, np.linspace(end_r, handle_len, 22)[1:]])
    s = z_handle / handle_len
    dome = np.concatenate([np.sin(alpha), np.ones(21)])
    widen = (1.0 + bulge * np.sin(np.pi * s) + flare * np.exp(-s / 0.08)) * dome
    hu, hv = superellipse(RING_POINTS, ha * widen, hb * widen, h_power)

    # Blade: wedge sections between the spine (x_top) and the edge (x_top - width).
    width = rng.uniform(0.016, 0.05) if blade_len > 0.1 else rng.uniform(0.014, 0.03)
    outline, drop = _blade_outline(rng, width)
    spine0 = ha * rng.uniform(0.2, 0.8)
    half_t = rng.uniform(0.0011, 0.0016)
    wedge = rng.uniform(0.2, 0.4)
    t = np.linspace(0.0, 1.0, 40)
    u = 1.0 - (1.0 - t) ** 2  # denser towards the tip
    top = spine0 - drop(u)
    w = np.maximum(width * outline(u), 0.0012)
    thick = half_t * (1.0 - 0.3 * u**2)
    bu, bv = superellipse(RING_POINTS, 0.5 * w, thick, rng.uniform(3.0, 5.0), top - 0.5 * w)
    across = (bu - (top - w)[:, None]) / w[:, None]  # 0 at the edge, 1 at the spine
    bv = bv * (1.0 - wedge * (1.0 - across))
    z_blade = handle_len + bolster_len + (blade_len - 0.0015) * u  # the point is 1.5 mm beyond

    # Bolster: a slightly proud collar, then a blend into the blade heel.
    collar = rng.uniform(1.0, 1.12)
    cu, cv = superellipse(RING_POINTS, ha * collar, hb * collar, h_power)
    blend = np.linspace(0.0, 1.0, 5)[1:-1, None]
    mu, mv = (1 - blend) * cu + blend * bu[:1], (1 - blend) * cv + blend * bv[:1]
    z_bolster = handle_len + bolster_len * np.linspace(0.0, 1.0, 5)[1:-1]

    u_all = np.vstack([hu, cu, mu, bu])
    v_all = np.vstack([hv, cv, mv, bv])
    z_all = np.concatenate([z_handle, [handle_len + 0.2 * bolster_len], z_bolster, z_blade])
    assert np.all(np.diff(z_all) > 0), "knife sections must be ordered along z"
    rings = np.stack([u_all, v_all, np.broadcast_to(z_all[:, None], u_all.shape)], -1)
    start = np.array([0.0, 0.0, 0.0])
    end = np.array([top[-1] - 0.5 * w[-1], 0.0, length])  # the point
    return loft(rings, start, end)
