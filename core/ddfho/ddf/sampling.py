"""Training and test-time ray sampling in the hand's normalised frame.

The sampling **domain is fixed by the hand only**: the ball of radius
``domain_radius`` (normalised units, default 1.0 = 0.2 m) around the normalised
frame's origin ``c`` (index MCP + (0, -0.08, 0) m). It never depends on the object's
pose or scale. (The public reference code built its evaluation rays from the
ground-truth object's pose and scale, which leaks the answer into the query set;
:func:`query_rays` and :func:`grid_query_rays` take no mesh at all.)

Original training mix (:func:`sample_training_rays`, per object, default 25 % each):

(a) ``KIND_UNIFORM``: origin uniform in the ball, direction uniform on the sphere.
(b) ``KIND_AIMED``: origin uniform in the ball, aimed at a surface point plus a small
    isotropic jitter (``aim_jitter``, default 0.005 = 1 mm).
(c) ``KIND_TANGENT``: at a surface point ``p`` *inside the ball* with face normal
    ``n``, a direction ``d`` = a random tangent direction tilted towards ``±n`` by an
    angle uniform in ``[-max_tilt, max_tilt]`` (default 10 degrees); origin
    ``p - s d`` with ``s`` uniform in ``tangent_distance`` (default 0.02..0.5),
    shortened where needed so that the origin stays in the ball.
(d) ``KIND_SPHERE_AIMED``: origin uniform on the bounding sphere (radius
    ``domain_radius``), aimed at a jittered surface point.

Kinds that look like the rays reconstruction asks (a ``mix`` given as a mapping of
kind names to shares, e.g. :data:`NEAR_MISS_MIX`):

- ``KIND_NEAR_MISS``: the tangent plane at a surface point ``p`` (inside the ball)
  shifted outward by ``delta`` ~ U(``miss_offset``) (default 0..0.15 = 0..3 cm) along
  the face normal; the ray runs through ``q = p + delta n`` along a random direction
  of that plane, from where it enters the ball (:func:`near_miss_rays`). It misses a
  convex object, passing it at exactly ``delta``; it teaches the halo around the
  object to say "no hit".
- ``KIND_OFFSET_AIMED``: origin uniform on the bounding sphere, aimed at ``q = p +
  delta n`` (the same offsets): from the side the normal faces such a ray passes ``q``
  and hits behind it, from elsewhere it hits before ``q``, and near the silhouette it
  misses.
- ``KIND_TEST_LIKE``: what the orthographic test grids (:func:`grid_query_rays`)
  ask, drawn at random (:func:`test_like_rays`): a view ``v`` uniform on the sphere,
  a point uniform in the ball's silhouette disc, origin on the bounding sphere,
  direction ``-v``. No mesh used; its hit rate is the object's mean projected area
  over the disc's.

Surface points come from :func:`trimesh.sample.sample_surface` (area-weighted),
seeded from ``rng``; everything is deterministic for a given ``rng`` state. Aimed
rays (b, d) may target surface points outside the ball when the object extends
beyond it; their origins are always in the ball. The rays are shuffled (so any
prefix is a fair sample of the mix) and stored as float32; the ground truth is cast
from the stored float32 rays. The kinds are drawn in their code order, and a kind
with no rays draws nothing from ``rng``: a mapping that names only (a)-(d) gives the
very rays of the equal 4-tuple.
"""

from __future__ import annotations

import numbers

import numpy as np
import trimesh

from ddfho.ddf.casting import RayCaster, check_mesh
from ddfho.ddf.rayset import (
    KIND_AIMED,
    KIND_NAMES,
    KIND_NEAR_MISS,
    KIND_OFFSET_AIMED,
    KIND_SPHERE_AIMED,
    KIND_SPHERE_INWARD,
    KIND_TANGENT,
    KIND_TEST_LIKE,
    KIND_UNIFORM,
    ORIGINAL_KINDS,
    TRAINING_KIND_NAMES,
    RaySet,
    cast_rayset,
)
from ddfho.errors import DdfhoError

#: Default training mix: fractions of kinds (a), (b), (c), (d).
DEFAULT_MIX = (0.25, 0.25, 0.25, 0.25)
#: A mix with near-miss and test-like rays whose hit rate is near 50 % on hand-held
#: objects (docs/ddf-rays.md has the measured rates); kind name -> share.
NEAR_MISS_MIX = {"uniform": 0.05, "aimed": 0.1, "tangent": 0.15, "sphere_aimed": 0.15,
                 "near_miss": 0.2, "offset_aimed": 0.15, "test_like": 0.2}
#: Default offsets (normalised units, 0..0.15 = 0..3 cm) of the near-miss kinds.
DEFAULT_MISS_OFFSET = (0.0, 0.15)
#: Rays stored per object in the reference setup (20K of them drawn per step).
DEFAULT_N = 48000


# ------------------------------------------------------------------ validation
def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise DdfhoError(f"rng must be a numpy Generator, got {type(rng).__name__}; use np.random.default_rng(seed)")
    return rng


def _check_count(n, name: str = "n") -> int:
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
        raise DdfhoError(f"{name} must be an integer >= 0, got {n!r}")
    return int(n)


def _check_radius(r) -> float:
    try:
        r = float(r)
    except (TypeError, ValueError):
        raise DdfhoError(f"domain_radius must be a positive number, got {r!r}") from None
    if not (np.isfinite(r) and r > 0):
        raise DdfhoError(f"domain_radius must be a positive number, got {r}")
    return r


def split_counts(n: int, mix) -> np.ndarray:
    """Integer counts per kind summing to ``n``, proportional to ``mix`` (largest remainder)."""
    w = np.asarray(mix, dtype=np.float64).reshape(-1)
    if w.size == 0 or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise DdfhoError(f"mix must be non-negative fractions with a positive sum, got {tuple(np.ravel(mix))}")
    exact = n * w / w.sum()
    counts = np.floor(exact).astype(np.int64)
    rest = n - counts.sum()
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:rest]] += 1
    return counts


def mix_shares(mix) -> np.ndarray:
    """A training mix as shares per kind code, (len(KIND_NAMES),) float64, not normalised.

    ``mix`` is either the original 4-tuple of fractions of kinds (a)-(d) or a mapping
    of kind names (:data:`~ddfho.ddf.rayset.TRAINING_KIND_NAMES`) to shares.
    """
    out = np.zeros(len(KIND_NAMES))
    if isinstance(mix, dict):
        unknown = sorted(set(mix) - set(TRAINING_KIND_NAMES))
        if unknown:
            raise DdfhoError(f"unknown ray kinds {unknown} in the mix; training kinds are {', '.join(TRAINING_KIND_NAMES)}")
        for name, share in mix.items():
            try:
                out[KIND_NAMES.index(name)] = float(share)
            except (TypeError, ValueError):
                raise DdfhoError(f"the share of ray kind {name!r} must be a number, got {share!r}") from None
    else:
        w = np.ravel(np.asarray(mix, dtype=np.float64))
        if len(w) != 4:
            raise DdfhoError(f"mix needs 4 fractions (uniform, aimed, tangent, sphere_aimed), got {len(w)}")
        out[list(ORIGINAL_KINDS)] = w
    if not np.isfinite(out).all() or (out < 0).any() or out.sum() <= 0:
        raise DdfhoError(f"mix must be non-negative fractions with a positive sum, got {mix}")
    return out


# ------------------------------------------------------------------ primitives
def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def uniform_directions(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) float64 directions uniform on the unit sphere."""
    v = rng.standard_normal((n, 3))
    norm = np.linalg.norm(v, axis=1)
    bad = norm < 1e-12
    v[bad] = (1.0, 0.0, 0.0)  # probability ~0; keeps the function total
    norm[bad] = 1.0
    return v / norm[:, None]


def uniform_ball(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    """(n, 3) float64 points uniform in the ball of ``radius`` around the origin."""
    return uniform_directions(rng, n) * (radius * np.cbrt(rng.random(n)))[:, None]


def _aim(rng: np.random.Generator, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
    v = targets - origins
    norm = np.linalg.norm(v, axis=1)
    bad = norm < 1e-9  # origin on the target: any direction is as good
    out = np.empty_like(v)
    out[~bad] = v[~bad] / norm[~bad, None]
    out[bad] = uniform_directions(rng, int(bad.sum()))
    return out


def surface_points(mesh: trimesh.Trimesh, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-weighted surface points and their face normals, (n, 3) float64 each.

    Uses :func:`trimesh.sample.sample_surface` with a seed drawn from ``rng``.
    """
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    seed = int(rng.integers(0, 2**63 - 1))
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts, dtype=np.float64), np.asarray(mesh.face_normals[face], dtype=np.float64)


def _surface_points_in_ball(mesh, rng, n, radius, tries: int = 8):
    """``n`` surface points inside the ball (with their normals), by rejection."""
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    got_p, got_n, have = [], [], 0
    draw = n
    for _ in range(tries):
        p, nrm = surface_points(mesh, rng, draw)
        keep = np.einsum("ij,ij->i", p, p) <= radius * radius
        got_p.append(p[keep])
        got_n.append(nrm[keep])
        have += int(keep.sum())
        if have >= n:
            break
        frac = max(keep.mean(), 1.0 / (8 * draw))
        draw = int(min(max(2 * (n - have) / frac, n), 64 * n + 1024))
    p, nrm = np.concatenate(got_p), np.concatenate(got_n)
    if len(p) == 0:
        raise DdfhoError(
            f"no part of the object's surface lies inside the sampling ball (radius {radius} normalised units); "
            "is the mesh in the hand's normalised frame (ddfho.ddf.object_to_normalised)?"
        )
    if len(p) < n:  # tiny overlap with the ball: reuse the points found
        pick = rng.integers(0, len(p), n)
        return p[pick], nrm[pick]
    return p[:n], nrm[:n]


def _random_tangents(rng, normals):
    """(n, 3) unit directions uniform in the planes perpendicular to ``normals``."""
    n = len(normals)
    u = uniform_directions(rng, n)
    t = u - np.einsum("ij,ij->i", u, normals)[:, None] * normals
    tn = np.linalg.norm(t, axis=1)
    bad = tn < 1e-6  # u (almost) along the normal: pick any perpendicular
    if bad.any():
        alt = np.cross(normals[bad], np.where(np.abs(normals[bad, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        t[bad] = alt
        tn[bad] = np.linalg.norm(alt, axis=1)
    return t / tn[:, None]


def _back_to_sphere(points, dirs, radius):
    """Distance ``s >= 0`` with ``|points - s dirs| = radius`` (``points`` inside the ball):
    how far back along the ray its origin may start."""
    pd = np.einsum("ij,ij->i", points, dirs)
    pp = np.einsum("ij,ij->i", points, points)
    return pd + np.sqrt(np.maximum(pd * pd - pp + radius * radius, 0.0))


def _tangent_rays(rng, points, normals, radius, max_tilt, distance_range):
    n = len(points)
    t = _random_tangents(rng, normals)
    beta = rng.uniform(-max_tilt, max_tilt, n)
    d = _unit(np.cos(beta)[:, None] * t + np.sin(beta)[:, None] * normals)
    s = rng.uniform(distance_range[0], distance_range[1], n)
    # keep the origin p - s d inside the ball: s <= s_exit (p is inside the ball)
    s_exit = _back_to_sphere(points, d, radius)
    s = np.minimum(s, np.maximum(s_exit, 0.0) * (1.0 - 1e-6))
    return points - s[:, None] * d, d


def near_miss_rays(rng: np.random.Generator, points: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
                   radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Tangent rays shifted off the surface (kind ``near_miss``).

    Args:
        rng: draws the direction in each tangent plane.
        points: (n, 3) surface points inside the ball, normalised units.
        normals: (n, 3) their unit outward normals.
        offsets: (n,) shift ``delta >= 0`` along the normal, normalised units; clipped
            where ``p + delta n`` would leave the ball.
        radius: the domain ball's radius.

    Returns:
        origins (n, 3) on the bounding sphere and unit dirs (n, 3), float64: the ray
        through ``q = p + delta n`` perpendicular to ``n``, starting where it enters
        the ball. Against a convex object (which lies on one side of its tangent
        planes) it misses, and its closest approach to the surface is ``delta``.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    nrm = _unit(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
    delta = np.asarray(offsets, dtype=np.float64).reshape(-1)
    if len(delta) != len(p) or len(nrm) != len(p):
        raise DdfhoError(f"near_miss_rays needs as many points, normals and offsets, got {len(p)}, {len(nrm)}, "
                         f"{len(delta)}")
    if (delta < 0).any() or not np.isfinite(delta).all():
        raise DdfhoError("near-miss offsets must be finite and >= 0 (outward along the normal)")
    # the largest delta keeping q inside the ball: |p + delta n| <= radius (1 - 1e-6)
    pn = np.einsum("ij,ij->i", p, nrm)
    r_in = radius * (1.0 - 1e-6)
    delta_max = -pn + np.sqrt(np.maximum(pn * pn - np.einsum("ij,ij->i", p, p) + r_in * r_in, 0.0))
    q = p + np.minimum(delta, np.maximum(delta_max, 0.0))[:, None] * nrm
    d = _random_tangents(rng, nrm)
    return q - _back_to_sphere(q, d, radius)[:, None] * d, d


def grid_like_rays(rng: np.random.Generator, n: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Rays drawn like the orthographic test grids (kind ``test_like``), no mesh used.

    A view ``v`` uniform on the sphere and a point uniform in the silhouette disc of
    the ball seen along ``v``; the ray starts on the bounding sphere and runs along
    ``-v``: (n, 3) origins and (n, 3) unit dirs, float64. Against an object inside the
    ball its hit rate is the object's mean projected area over ``pi radius^2`` (a
    ball of radius ``r`` anywhere inside: ``(r / radius)^2``).
    """
    v = uniform_directions(rng, n)
    helper = np.where(np.abs(v[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    a = _unit(np.cross(v, helper))
    b = np.cross(v, a)
    rho = np.sqrt(rng.random(n))
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    u, w = rho * np.cos(phi), rho * np.sin(phi)
    h = np.sqrt(np.maximum(1.0 - u * u - w * w, 0.0))
    o = radius * (u[:, None] * a + w[:, None] * b + h[:, None] * v)
    return o, -v


def _finish(origins_list, dirs_list, kinds_list, rng, radius, shuffle: bool) -> RaySet:
    o = np.concatenate(origins_list) if origins_list else np.zeros((0, 3))
    d = np.concatenate(dirs_list) if dirs_list else np.zeros((0, 3))
    k = np.concatenate(kinds_list) if kinds_list else np.zeros(0, dtype=np.uint8)
    if shuffle and len(o):
        perm = rng.permutation(len(o))
        o, d, k = o[perm], d[perm], k[perm]
    return RaySet(o.astype(np.float32), _unit(d).astype(np.float32) if len(d) else d, k, domain_radius=radius)


# ------------------------------------------------------------------ public samplers
def sample_training_rays(
    mesh_normalised: trimesh.Trimesh,
    rng: np.random.Generator,
    n: int = DEFAULT_N,
    mix=DEFAULT_MIX,
    domain_radius: float = 1.0,
    aim_jitter: float = 0.005,
    max_tilt: float = np.deg2rad(10.0),
    tangent_distance: tuple[float, float] = (0.02, 0.5),
    shuffle: bool = True,
    miss_offset: tuple[float, float] = DEFAULT_MISS_OFFSET,
) -> RaySet:
    """The training ray mix for one object (no ground truth yet; see :func:`generate_ground_truth`).

    Args:
        mesh_normalised: the object mesh in the hand's normalised frame.
        rng: numpy Generator; the result is a deterministic function of its state.
        n: total number of rays.
        mix: fractions of kinds (a) uniform, (b) aimed from the ball, (c) near-tangent,
            (d) aimed from the sphere, or a mapping of kind names to shares (any of
            :data:`~ddfho.ddf.rayset.TRAINING_KIND_NAMES`, e.g. :data:`NEAR_MISS_MIX`);
            normalised to sum 1, split by largest remainder.
        domain_radius: ball radius, normalised units (1.0 = 0.2 m around ``c``).
        aim_jitter: std of the isotropic jitter added to aimed-at surface points.
        max_tilt: largest tilt (radians) of tangent rays out of the tangent plane.
        tangent_distance: (min, max) of the distance ``s`` from the origin to the
            surface point for tangent rays (clipped to stay in the ball).
        shuffle: shuffle the rays (default); otherwise they come grouped by kind.
        miss_offset: (min, max) of the outward offset ``delta`` of the near-miss and
            offset-aimed kinds, normalised units (default 0..0.15 = 0..3 cm).

    Returns:
        :class:`RaySet` with origins, dirs, kind (hit/dist None).
    """
    mesh = check_mesh(mesh_normalised)
    rng = _check_rng(rng)
    n = _check_count(n)
    radius = _check_radius(domain_radius)
    shares = mix_shares(mix)
    if not (np.isfinite(aim_jitter) and aim_jitter >= 0):
        raise DdfhoError(f"aim_jitter must be >= 0, got {aim_jitter}")
    lo, hi = (float(x) for x in tangent_distance)
    if not (0 <= lo <= hi and np.isfinite(hi)):
        raise DdfhoError(f"tangent_distance must be (min, max) with 0 <= min <= max, got {tangent_distance}")
    mlo, mhi = (float(x) for x in miss_offset)
    if not (0 <= mlo <= mhi and np.isfinite(mhi)):
        raise DdfhoError(f"miss_offset must be (min, max) with 0 <= min <= max, got {miss_offset}")
    counts = [int(c) for c in split_counts(n, shares)]

    origins, dirs, kinds = [], [], []

    def add(o, d, kind):
        origins.append(o)
        dirs.append(d)
        kinds.append(np.full(len(o), kind, dtype=np.uint8))

    def jittered_surface(m):
        p, _ = surface_points(mesh, rng, m)
        return p + aim_jitter * rng.standard_normal(p.shape)

    # the original four kinds draw even when empty (as they always did: same rays for the same rng)
    na, nb, nc, nd = (counts[k] for k in ORIGINAL_KINDS)
    # (a) uniform
    add(uniform_ball(rng, na, radius), uniform_directions(rng, na), KIND_UNIFORM)
    # (b) from inside the ball, aimed at surface points
    ob = uniform_ball(rng, nb, radius)
    add(ob, _aim(rng, ob, jittered_surface(nb)), KIND_AIMED)
    # (c) near-tangent at surface points inside the ball
    pc, nrm = _surface_points_in_ball(mesh, rng, nc, radius)
    oc, dc = _tangent_rays(rng, pc, nrm, radius, float(max_tilt), (lo, hi))
    add(oc, dc, KIND_TANGENT)
    # (d) from the bounding sphere, aimed at surface points
    od = uniform_directions(rng, nd) * radius
    add(od, _aim(rng, od, jittered_surface(nd)), KIND_SPHERE_AIMED)
    # near miss: tangent planes shifted outward, from the sphere
    if counts[KIND_NEAR_MISS]:
        m = counts[KIND_NEAR_MISS]
        p, nrm = _surface_points_in_ball(mesh, rng, m, radius)
        add(*near_miss_rays(rng, p, nrm, rng.uniform(mlo, mhi, m), radius), KIND_NEAR_MISS)
    # aimed from the sphere at points offset outward along the normal
    if counts[KIND_OFFSET_AIMED]:
        m = counts[KIND_OFFSET_AIMED]
        o = uniform_directions(rng, m) * radius
        p, nrm = surface_points(mesh, rng, m)
        add(o, _aim(rng, o, p + rng.uniform(mlo, mhi, m)[:, None] * nrm), KIND_OFFSET_AIMED)
    # like the test grids (no mesh)
    if counts[KIND_TEST_LIKE]:
        add(*grid_like_rays(rng, counts[KIND_TEST_LIKE], radius), KIND_TEST_LIKE)

    return _finish(origins, dirs, kinds, rng, radius, shuffle)


def generate_ground_truth(
    mesh_normalised: trimesh.Trimesh,
    rng: np.random.Generator,
    n: int = DEFAULT_N,
    mix=DEFAULT_MIX,
    domain_radius: float = 1.0,
    caster: RayCaster | None = None,
    **sampling_kwargs,
) -> RaySet:
    """:func:`sample_training_rays` then cast them: a :class:`RaySet` with hit/dist.

    ``caster`` reuses a :class:`RayCaster` built on ``mesh_normalised`` (Embree by
    default); extra keyword arguments go to :func:`sample_training_rays`.
    """
    rays = sample_training_rays(mesh_normalised, rng, n, mix, domain_radius, **sampling_kwargs)
    if caster is None:
        caster = RayCaster(mesh_normalised)
    elif caster.mesh is not mesh_normalised:
        raise DdfhoError("caster was built on a different mesh; build RayCaster(mesh_normalised) or omit caster")
    return cast_rayset(rays, caster)


def query_rays(rng: np.random.Generator, n: int, domain_radius: float = 1.0, mix=(0.5, 0.5),
               shuffle: bool = True) -> RaySet:
    """Test-time rays: they depend on the domain only (the hand's ball), never on the object.

    A share ``mix[0]`` of uniform rays (kind (a): origin uniform in the ball,
    direction uniform) and ``mix[1]`` of rays from the bounding sphere pointing inward
    (``KIND_SPHERE_INWARD``: origin uniform on the sphere, aimed at a point uniform in
    the ball, so every such ray crosses the domain).
    """
    rng = _check_rng(rng)
    n = _check_count(n)
    radius = _check_radius(domain_radius)
    mix = tuple(np.ravel(np.asarray(mix, dtype=np.float64)))
    if len(mix) != 2:
        raise DdfhoError(f"query mix needs 2 fractions (uniform, sphere_inward), got {len(mix)}")
    nu, ns = (int(c) for c in split_counts(n, mix))
    ou = uniform_ball(rng, nu, radius)
    du = uniform_directions(rng, nu)
    os_ = uniform_directions(rng, ns) * radius
    ds = _aim(rng, os_, uniform_ball(rng, ns, radius))
    kinds = [np.full(nu, KIND_UNIFORM, np.uint8), np.full(ns, KIND_SPHERE_INWARD, np.uint8)]
    return _finish([ou, os_], [du, ds], kinds, rng, radius, shuffle)


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) near-uniform, deterministic unit vectors (Fibonacci lattice)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def grid_query_rays(views: int, resolution: int, domain_radius: float = 1.0) -> RaySet:
    """Deterministic test-time rays: ``views`` orthographic "cameras" around the ball.

    For each view direction ``v`` (Fibonacci lattice), a ``resolution x resolution``
    grid of parallel rays with direction ``-v`` covering the ball's silhouette disc;
    only grid points inside the disc are kept, and each origin sits on the bounding
    sphere. Kind ``KIND_SPHERE_INWARD``. Depends on the domain only.
    """
    views = _check_count(views, "views")
    resolution = _check_count(resolution, "resolution")
    radius = _check_radius(domain_radius)
    if views == 0 or resolution == 0:
        return _finish([], [], [], None, radius, False)
    v = fibonacci_sphere(views)
    helper = np.where(np.abs(v[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    a = _unit(np.cross(v, helper))
    b = np.cross(v, a)
    g = np.linspace(-1.0, 1.0, resolution) if resolution > 1 else np.zeros(1)
    gu, gw = np.meshgrid(g, g, indexing="ij")
    keep = gu * gu + gw * gw <= 1.0
    gu, gw = gu[keep], gw[keep]
    h = np.sqrt(np.maximum(1.0 - gu * gu - gw * gw, 0.0))
    o = radius * (gu[None, :, None] * a[:, None] + gw[None, :, None] * b[:, None] + h[None, :, None] * v[:, None])
    d = np.broadcast_to(-v[:, None, :], o.shape)
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    return _finish([o], [d], [np.full(len(o), KIND_SPHERE_INWARD, np.uint8)], None, radius, False)


def training_ray_indices(kind: np.ndarray, n: int, mix=None, rng: np.random.Generator | None = None) -> np.ndarray:
    """Which ``n`` of a sample's stored rays (their ``kind`` codes, (N,) uint8) a step uses.

    ``mix`` None: the rays of the original kinds (a)-(d) as stored (a file made before
    the near-miss kinds holds only those, so the draws are the very ones of earlier
    versions); random without replacement when ``rng`` is given (with replacement only
    when too few), else the first ``n`` (the stored rays are shuffled, so a prefix is a
    fair sample). ``mix`` a mapping of kind names to shares (``data.ray_mix``): per kind
    ``split_counts(n, shares)`` rays, drawn the same way from the rays of that kind.

    Returns:
        (n,) int64 indices into the stored rays.
    """
    kind = np.asarray(kind)
    n = _check_count(n)
    if len(kind) == 0:
        raise DdfhoError("a sample has no ground-truth rays; re-create it")

    def pick(pool: np.ndarray, m: int) -> np.ndarray:
        if rng is not None:
            return pool[rng.choice(len(pool), size=m, replace=len(pool) < m)]
        return pool[np.arange(m) % len(pool)]

    if mix is None:
        original = np.isin(kind, ORIGINAL_KINDS)
        pool = np.arange(len(kind)) if original.all() else np.flatnonzero(original)
        if len(pool) == 0:
            raise DdfhoError("a sample has none of the original ray kinds (uniform, aimed, tangent, sphere_aimed); "
                             "set data.ray_mix to the kinds it stores")
        return pick(pool, n)
    counts = split_counts(n, mix_shares(mix))
    out = []
    for code in np.flatnonzero(counts):
        pool = np.flatnonzero(kind == code)
        if len(pool) == 0:
            raise DdfhoError(f"a sample stores no '{KIND_NAMES[code]}' rays but data.ray_mix asks for them; add them "
                             f"with `ddfho rays DIR --add {KIND_NAMES[code]}=12000` (no re-render)")
        out.append(pick(pool, int(counts[code])))
    return np.concatenate(out).astype(np.int64)
