"""Mirrored ray sets for the paper's symmetry loss.

A plane is ``(n, d)``: unit normal ``n`` and offset ``d``, the points with
``n . x = d``. The paper puts symmetric objects' reflective plane in the **object
frame** (its z = 0 plane: ``n = (0, 0, 1), d = 0``); :func:`plane_in_frame` carries
it into the normalised frame with the object->normalised transform (rigid motion and
uniform scale). :func:`mirror_rays` reflects origins and directions (Householder),
the paper's ``P2 = (x, y, -z), theta2 = (a, b, -g)`` in that frame.

For a mesh that is mirror-symmetric about the plane, a ray and its mirror image have
the same ground truth (visibility and distance, up to Embree's float32 choice of
triangle near edges and grazing rays); for an asymmetric mesh they generally differ.
:func:`mirrored_pairs` builds the two sets ``B1`` (drawn from a ray set) and
``B2 = mirror(B1)``, each with its own cast ground truth.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ddfho.ddf.casting import RayCaster, check_mesh
from ddfho.ddf.rayset import RaySet, cast_rayset
from ddfho.errors import DdfhoError


def _plane(n, d) -> tuple[np.ndarray, float]:
    n = np.asarray(n, dtype=np.float64)
    if n.shape != (3,) or not np.isfinite(n).all():
        raise DdfhoError(f"plane normal has shape {n.shape} or is not finite; expected a (3,) vector")
    k = np.linalg.norm(n)
    if k < 1e-12:
        raise DdfhoError("plane normal has zero length; give the plane's (unit) normal")
    d = float(d)
    if not np.isfinite(d):
        raise DdfhoError("plane offset d is not finite")
    return n / k, d / k


def check_similarity(T) -> tuple[np.ndarray, float]:
    """``T`` as a float64 4x4 if it is a rigid motion times a uniform scale (>0); also the scale."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise DdfhoError(f"transform has shape {T.shape} or is not finite; expected a finite 4x4 matrix")
    if not np.allclose(T[3], (0, 0, 0, 1), atol=1e-9):
        raise DdfhoError("transform's last row must be (0, 0, 0, 1)")
    A = T[:3, :3]
    s2 = np.trace(A.T @ A) / 3.0
    if s2 <= 0 or not np.allclose(A.T @ A, s2 * np.eye(3), rtol=0, atol=1e-6 * s2):
        raise DdfhoError("transform must be a rotation times a uniform scale (mirror planes need it); got shear or non-uniform scale")
    return T, float(np.sqrt(s2))


def plane_in_frame(n, d, T) -> tuple[np.ndarray, float]:
    """The plane ``n . x = d`` (frame A) expressed in frame B, with ``x_B = T x_A``.

    ``T`` (4x4) is rigid motion times uniform scale (e.g. object->normalised). With
    ``T = [s R | t]``: ``n' = R n`` and ``d' = s d + n' . t``. Returns
    ``(n' (3,) float64 unit, d' float)``.
    """
    n, d = _plane(n, d)
    T, _ = check_similarity(T)
    A, t = T[:3, :3], T[:3, 3]
    m = np.linalg.solve(A.T, n)  # A^-T n
    k = np.linalg.norm(m)
    return m / k, float((d + m @ t) / k)


def mirror_points(points, n, d) -> np.ndarray:
    """Reflect (N, 3) points across the plane ``n . x = d`` (float64 result)."""
    n, d = _plane(n, d)
    p = np.asarray(points, dtype=np.float64)
    return p - 2.0 * (p @ n - d)[..., None] * n


def mirror_rays(origins, dirs, n, d) -> tuple[np.ndarray, np.ndarray]:
    """Reflect rays across the plane ``n . x = d``: ``P' = P - 2 (n.P - d) n``, ``theta' = theta - 2 (n.theta) n``.

    Computed in float64, returned in the inputs' float dtype (float32 stays float32).
    The Householder reflection is an isometry, so unit directions stay unit and
    mirroring twice gives the rays back.
    """
    o = np.asarray(origins)
    v = np.asarray(dirs)
    if o.ndim != 2 or o.shape[1] != 3 or v.shape != o.shape:
        raise DdfhoError(f"origins/dirs have shapes {o.shape}/{v.shape}, expected (N, 3) each")
    n, d = _plane(n, d)
    o64, v64 = o.astype(np.float64), v.astype(np.float64)
    o2 = o64 - 2.0 * (o64 @ n - d)[:, None] * n
    v2 = v64 - 2.0 * (v64 @ n)[:, None] * n
    dtype = np.result_type(o.dtype, v.dtype, np.float32)
    return o2.astype(dtype), v2.astype(dtype)


def mirror_rayset(rays: RaySet, plane) -> RaySet:
    """The mirror image of ``rays`` (no ground truth: cast it)."""
    n, d = plane
    o, v = mirror_rays(rays.origins, rays.dirs, n, d)
    return RaySet(o, v, rays.kind, domain_radius=rays.domain_radius)


def mirrored_pairs(rays: RaySet, plane, rng: np.random.Generator, n_pairs: int, caster,
                   keep_in_domain: bool = True) -> tuple[RaySet, RaySet]:
    """Two bijective ray sets for the symmetry loss: ``B1`` from ``rays`` and ``B2 = mirror(B1)``.

    Args:
        rays: ray set in the normalised frame (with or without ground truth).
        plane: ``(n, d)`` symmetry plane **in the normalised frame** (see
            :func:`plane_in_frame`).
        rng: numpy Generator (which rays are picked, without replacement).
        n_pairs: number of pairs.
        caster: :class:`RayCaster` (or mesh) of the object in the normalised frame.
        keep_in_domain: pick only rays whose mirrored origin also lies in the ball
            of radius ``rays.domain_radius`` (a plane off the centre sends some
            mirrored origins outside it).

    Returns:
        ``(B1, B2)``, row ``i`` of ``B2`` the mirror of row ``i`` of ``B1``; each with
        its own ground truth (``B1`` keeps ``rays``' if it has one, else is cast).
    """
    if not isinstance(rng, np.random.Generator):
        raise DdfhoError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    if not isinstance(caster, RayCaster):
        caster = RayCaster(check_mesh(caster))
    n, d = _plane(*plane)
    n_pairs = int(n_pairs)
    cand = np.arange(len(rays))
    if keep_in_domain:
        mo = mirror_points(rays.origins.astype(np.float64), n, d)
        r = rays.domain_radius
        cand = cand[np.einsum("ij,ij->i", mo, mo) <= r * r * (1 + 1e-6)]
    if n_pairs < 0 or n_pairs > len(cand):
        raise DdfhoError(
            f"asked for {n_pairs} mirrored pairs but only {len(cand)} rays qualify; ask for fewer or sample more rays"
        )
    pick = np.sort(rng.choice(cand, size=n_pairs, replace=False))
    b1 = rays.subset(pick)
    if not b1.has_gt:
        b1 = cast_rayset(b1, caster)
    b2 = cast_rayset(mirror_rayset(b1, (n, d)), caster)
    return b1, b2


def mirror_chamfer(mesh, plane, rng: np.random.Generator, n_points: int = 10000) -> float:
    """Symmetry test of the paper: Chamfer distance between the surface and its mirror.

    Samples ``n_points`` surface points ``P``, mirrors them to ``P'`` and returns
    ``mean d(P', P)^2 + mean d(P, P')^2`` (squared, as the evaluation's CD), in the
    mesh's units squared. The paper calls an object symmetric below 1e-3 without
    stating the units or scale; callers choose the threshold for their frame.
    """
    from ddfho.ddf.sampling import surface_points

    mesh = check_mesh(mesh)
    n, d = _plane(*plane)
    p, _ = surface_points(mesh, rng, int(n_points))
    q = mirror_points(p, n, d)
    d1, _ = cKDTree(p).query(q)
    d2, _ = cKDTree(q).query(p)
    return float(np.mean(d1**2) + np.mean(d2**2))
