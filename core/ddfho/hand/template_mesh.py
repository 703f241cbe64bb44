"""Procedural, watertight, skinned mesh of the open right hand (ddfho's own asset).

The surface is the zero level set of an implicit function built from the rest
skeleton (:mod:`ddfho.hand.template_skeleton`): tapered capsules for the finger
bones, an extruded rounded polygon for the palm, ellipsoids for the thenar and
hypothenar eminences and a short rounded forearm stub, blended with a smooth
minimum.  Marching cubes (scikit-image) turns it into a closed triangle mesh; a
quadric decimation brings it to a size that is cheap to skin.

Skinning weights come from the distance of each vertex to the bones (inverse
distance to a high power, then smoothed over the mesh), so that each vertex follows
the bones it lies on and blends across joints.
"""

from __future__ import annotations

import functools

import numpy as np

from ddfho.hand import skeleton
from ddfho.hand.template_skeleton import FINGER_RADII, rest_extended_joints

#: Marching-cubes voxel size (m); fine enough to keep the 2 mm gaps between fingers.
VOXEL_SIZE = 0.0012
#: Face count after decimation.
TARGET_FACES = 12000
#: Smooth-union radius (m) between palm parts and the fingers.
_BLEND = 0.006

# Palm core polygon in the (x, z) plane, metres (outer outline is this plus _PALM_ROUND).
_PALM_POLYGON = np.array([
    [-0.004, -0.022], [-0.004, 0.016], [-0.030, 0.026], [-0.080, 0.024],
    [-0.086, 0.005], [-0.081, -0.014], [-0.071, -0.029], [-0.035, -0.029],
])
_PALM_Y = -0.001          # palm mid-plane height
_PALM_HALF_CORE = 0.0072  # half thickness before rounding
_PALM_ROUND = 0.0075      # edge rounding radius


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields (blend radius ``k``)."""
    h = np.clip(k - np.abs(a - b), 0.0, None) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _tapered_capsule(p: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    """Approximate distance (N,) from points p (N,3) to a capsule a->b with radii ra->rb."""
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    closest = a + t[:, None] * ab
    return np.linalg.norm(p - closest, axis=1) - (ra + (rb - ra) * t)


def _polygon_2d(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance (N,) from 2-D points q (N,2) to a simple polygon (M,2)."""
    d = np.sum((q - poly[0]) ** 2, axis=1)
    sign = np.ones(len(q))
    n = len(poly)
    for i in range(n):
        vi, vj = poly[i], poly[i - 1]
        e = vj - vi
        w = q - vi
        b = w - e[None, :] * np.clip((w @ e) / (e @ e), 0.0, 1.0)[:, None]
        d = np.minimum(d, np.sum(b * b, axis=1))
        c1 = q[:, 1] >= vi[1]
        c2 = q[:, 1] < vj[1]
        c3 = e[0] * w[:, 1] > e[1] * w[:, 0]
        flip = (c1 & c2 & c3) | (~c1 & ~c2 & ~c3)
        sign = np.where(flip, -sign, sign)
    return sign * np.sqrt(d)


def _palm(p: np.ndarray) -> np.ndarray:
    d2 = _polygon_2d(p[:, [0, 2]], _PALM_POLYGON)
    # Thicker over the middle metacarpals than at the edges: a domed back of the hand.
    across = np.clip((p[:, 2] + 0.004) / 0.034, -1.0, 1.0)
    along = np.clip((p[:, 0] + 0.045) / 0.05, -1.0, 1.0)
    half = _PALM_HALF_CORE * (1.0 - 0.55 * across**2) * (1.0 - 0.25 * along**2)
    dy = np.abs(p[:, 1] - _PALM_Y) - half
    outside = np.linalg.norm(np.stack([np.maximum(d2, 0), np.maximum(dy, 0)], 1), axis=1)
    return outside + np.minimum(np.maximum(d2, dy), 0.0) - _PALM_ROUND


def _ellipsoid(p: np.ndarray, center, radii, axes=None) -> np.ndarray:
    q = p - np.asarray(center)
    if axes is not None:
        q = q @ np.asarray(axes).T
    r = np.asarray(radii)
    return (np.linalg.norm(q / r, axis=1) - 1.0) * r.min()


def _forearm(p: np.ndarray) -> np.ndarray:
    """Short forearm stub along +x, elliptical section, flat rounded cut at the end."""
    x0, x1, ry, rz, rr = 0.002, 0.032, 0.016, 0.026, 0.005
    q = np.stack([p[:, 0] - 0.5 * (x0 + x1), p[:, 1] * (rz / ry), p[:, 2]], 1)
    radial = np.linalg.norm(q[:, 1:], axis=1) - (rz - rr)
    axial = np.abs(q[:, 0]) - (0.5 * (x1 - x0) - rr)
    outside = np.linalg.norm(np.stack([np.maximum(radial, 0), np.maximum(axial, 0)], 1), axis=1)
    return (outside + np.minimum(np.maximum(radial, axial), 0.0) - rr) * (ry / rz)


def _finger(p: np.ndarray, joints: np.ndarray, finger: str) -> np.ndarray:
    ids = list(skeleton.FINGER_JOINTS[finger]) + [skeleton.TIP_IDS[finger]]
    d = np.full(len(p), np.inf)
    for k in range(3):
        a, b = joints[ids[k]], joints[ids[k + 1]]
        ra, rb = FINGER_RADII[finger][k]
        if k == 2:  # the skin of the fingertip ends at the tip keypoint
            b = b - (b - a) / np.linalg.norm(b - a) * rb
        d = _smin(d, _tapered_capsule(p, a, b, ra, rb), 0.003) if k else _tapered_capsule(p, a, b, ra, rb)
    return d


def hand_sdf(points: np.ndarray) -> np.ndarray:
    """Implicit function of the rest hand: negative inside, about metres outside.

    Args:
        points: (N, 3) hand-frame points, metres.
    Returns:
        (N,) approximate signed distance, metres.
    """
    j = rest_extended_joints()
    p = np.asarray(points, dtype=np.float64)
    thumb_axis = j[14] - j[13]
    thumb_axis /= np.linalg.norm(thumb_axis)
    side = np.cross(thumb_axis, [0.0, -1.0, 0.0])
    side /= np.linalg.norm(side)
    thenar_axes = np.stack([thumb_axis, np.cross(side, thumb_axis), side])
    body = _palm(p)
    body = _smin(body, _ellipsoid(p, (-0.032, -0.009, 0.016), (0.030, 0.011, 0.016), thenar_axes), _BLEND)
    body = _smin(body, _ellipsoid(p, (-0.040, -0.007, -0.022), (0.032, 0.009, 0.011)), _BLEND)
    body = _smin(body, _forearm(p), 0.012)
    fingers = np.minimum.reduce([_finger(p, j, f) for f in ("index", "middle", "ring", "pinky")])
    body = _smin(body, fingers, _BLEND)
    return _smin(body, _finger(p, j, "thumb"), _BLEND)


def _narrow_band_field(lo: np.ndarray, hi: np.ndarray, voxel: float, coarse_factor: int = 4) -> np.ndarray:
    """Sample :func:`hand_sdf` on a regular grid, exactly only near the surface.

    A coarse grid is evaluated first and interpolated; fine samples whose
    interpolated value lies within a safe band of the surface are evaluated exactly
    (the far field only needs the right sign).  About 5x faster than a dense grid.

    Returns:
        (nx, ny, nz) field on the grid ``lo + voxel * index``.
    """
    from scipy.ndimage import map_coordinates

    shape = np.floor((hi - lo) / voxel).astype(int) + 1
    coarse_shape = (shape - 1) // coarse_factor + 2
    c_axes = [lo[i] + voxel * coarse_factor * np.arange(coarse_shape[i]) for i in range(3)]
    c_grid = np.stack(np.meshgrid(*c_axes, indexing="ij"), -1).reshape(-1, 3)
    coarse = hand_sdf(c_grid).reshape(coarse_shape)
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), 0).reshape(3, -1)
    field = map_coordinates(coarse, idx / coarse_factor, order=1)
    band = 2.0 * np.sqrt(3.0) * voxel * coarse_factor
    near = np.abs(field) < band
    field[near] = hand_sdf(lo + voxel * idx[:, near].T)
    return field.reshape(shape)


@functools.lru_cache(maxsize=2)
def build_template_mesh(voxel: float = VOXEL_SIZE, target_faces: int = TARGET_FACES) -> tuple[np.ndarray, np.ndarray]:
    """Extract the closed rest-pose hand mesh.

    Returns:
        verts (V, 3) float64 hand-frame metres, faces (F, 3) int64 with outward normals.
    """
    import trimesh
    from skimage.measure import marching_cubes

    lo = np.array([-0.20, -0.06, -0.07])
    hi = np.array([0.045, 0.035, 0.105])
    field = _narrow_band_field(lo, hi, voxel)
    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(voxel,) * 3)
    mesh = trimesh.Trimesh(verts + lo, faces, process=True)
    mesh = max(mesh.split(only_watertight=False), key=lambda m: len(m.faces))
    trimesh.smoothing.filter_taubin(mesh, iterations=10)  # removes marching-cubes ripples
    if target_faces and len(mesh.faces) > target_faces:
        mesh = mesh.simplify_quadric_decimation(face_count=target_faces)
    mesh.fix_normals()
    if not mesh.is_watertight:
        raise RuntimeError("internal error: the procedural hand mesh is not watertight")
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)


#: Inverse-distance power of the skinning weights: higher = sharper joints.
_WEIGHT_POWER = 8.0
_WEIGHT_SMOOTHING_STEPS = 3


def skinning_weights(verts: np.ndarray, faces: np.ndarray, extended_joints: np.ndarray) -> np.ndarray:
    """Linear-blend-skinning weights of each vertex over the 16 MANO joints.

    A bone (parent -> child of :data:`skeleton.BONES`, plus the forearm stub) moves
    with its parent joint; each vertex gets ``1 / distance^p`` to every bone, summed
    per joint, normalised, then averaged a few times with its mesh neighbours.

    Args:
        verts: (V, 3) rest vertices; faces: (F, 3); extended_joints: (21, 3), metres.
    Returns:
        (V, 16) float64, rows sum to 1.
    """
    import trimesh

    segs_a = [extended_joints[a] for a, _ in skeleton.BONES] + [np.array([0.03, 0.0, 0.0])]
    segs_b = [extended_joints[b] for _, b in skeleton.BONES] + [np.zeros(3)]
    owner = [a for a, _ in skeleton.BONES] + [0]
    a, b = np.stack(segs_a), np.stack(segs_b)
    ab = b - a
    t = np.clip(np.einsum("vsc,sc->vs", verts[:, None] - a[None], ab) / np.sum(ab * ab, 1), 0.0, 1.0)
    dist = np.linalg.norm(verts[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1)
    inv = (np.maximum(dist, 1e-4) / dist.min(1, keepdims=True).clip(1e-4)) ** -_WEIGHT_POWER
    weights = np.zeros((len(verts), skeleton.NUM_JOINTS))
    np.add.at(weights.T, np.asarray(owner), inv.T)
    weights /= weights.sum(1, keepdims=True)
    adjacency = trimesh.Trimesh(verts, faces, process=False).vertex_neighbors
    for _ in range(_WEIGHT_SMOOTHING_STEPS):
        weights = 0.5 * weights + 0.5 * np.stack([weights[n].mean(0) for n in adjacency])
    return weights / weights.sum(1, keepdims=True)
