"""Mesh hygiene shared by DDF-HO's meshes (Poisson, depth fusion) and the SDF baseline's
marching cubes.

On the signed field (negative inside, voxel grid), before the level set is taken:

- :func:`clean_solid`: keep the inside components holding at least
  ``min_fraction`` of the largest one's voxels (stray blobs go) and fill enclosed
  outside pockets (inner voids no ray could see into);
- :func:`carve_hand`: the object never enters the hand's volume: the field becomes
  ``max(field, -d_hand / T)`` with ``d_hand`` the signed distance to the hand's
  surface (positive outside), so a part that penetrates the hand is cut back to the
  hand's skin (the hand is known, the object's guess is not).

On the triangle mesh (:func:`finish_mesh`): outward winding (positive signed volume),
decimation to a face budget (quadric error, ``fast_simplification``: flat regions lose
their triangles first), kept only when the result stays closed and manifold, and unit
outward vertex normals.  :func:`level_set_mesh` does both steps and keeps the budget
when no decimation stays manifold (marching cubes on a coarser step).

:func:`penetration_volume` measures how much of a closed mesh lies inside the hand.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ddfho.errors import DdfhoError

__all__ = ["clean_solid", "carve_hand", "finish_mesh", "level_set_mesh", "is_closed_manifold", "penetration_volume",
           "signed_distance_to_hand", "hand_mesh_normalised"]


def clean_solid(field: np.ndarray, min_fraction: float = 0.1, keep: np.ndarray | None = None) -> np.ndarray:
    """``field`` (X, Y, Z), negative inside, with small inside components removed and
    enclosed outside pockets filled; a component holding a voxel of ``keep`` (bool,
    the field's shape: e.g. where the DDF's point cloud puts a part) stays whatever its
    size.  Raises DdfhoError when nothing is inside."""
    inside = field < 0
    labels, n = ndimage.label(inside, structure=np.ones((3, 3, 3)))
    if n == 0:
        raise DdfhoError("the fused DDF has no inside: the model's hits do not agree on any object; "
                         "check the hand pose and the camera K, or use another checkpoint")
    out = field.copy()
    if n > 1:
        sizes = np.bincount(labels.ravel())[1:]
        drop = np.zeros(n + 1, dtype=bool)
        drop[1:] = sizes < min_fraction * sizes.max()
        if keep is not None:
            drop[np.unique(labels[keep & inside])] = False
        drop[0] = False
        gone = drop[labels]
        out[gone] = np.abs(out[gone]) + 1e-3
        inside &= ~gone
    # outside space that cannot reach the grid's border (6-connected, as a void would be)
    void = enclosed(~inside)
    out[void] = -np.abs(out[void]) - 1e-3
    return out


def enclosed(mask: np.ndarray) -> np.ndarray:
    """The voxels of ``mask`` (3-D bool) whose 6-connected region of ``mask`` does not
    reach the grid's border: the voids a closed surface encloses when ``mask`` is the
    space outside a solid."""
    labels, n = ndimage.label(mask)
    if n == 0:
        return np.zeros_like(mask)
    border = np.zeros(n + 1, dtype=bool)
    for sl in (np.s_[0], np.s_[-1]):
        border[np.unique(labels[sl, :, :])] = True
        border[np.unique(labels[:, sl, :])] = True
        border[np.unique(labels[:, :, sl])] = True
    border[0] = True  # label 0 is outside the mask
    return ~border[labels]


def hand_mesh_normalised(builder, record) -> tuple[np.ndarray, np.ndarray]:
    """The posed hand of ``record`` in the normalised frame (vertices (V, 3), faces
    (F, 3)), as the model sees it (left hands mirrored); ``builder`` is the
    :class:`ddfho.data.items.ItemBuilder` that made the item."""
    import torch

    from ddfho.data.items import mirror_record

    if record.side == "left":
        record = mirror_record(record)
    frames = builder.hand_frames(record)
    hand = builder.hand
    dt = hand.v_template.dtype
    betas = None
    if record.betas is not None and hand.num_betas:
        betas = torch.as_tensor(np.asarray(record.betas, dtype=np.float64)[: hand.num_betas], dtype=dt)[None]
    with torch.no_grad():  # the hand frame: no global rotation or translation (as hand_frames)
        out = hand(pose=torch.as_tensor(np.asarray(record.pose, dtype=np.float64), dtype=dt), betas=betas)
    v = out.vertices[0].double().numpy()
    h2n = frames["hand_to_normalised"]
    return v @ h2n[:3, :3].T + h2n[:3, 3], np.asarray(hand.faces, dtype=np.int64)


def signed_distance_to_hand(points: np.ndarray, hand_vertices: np.ndarray, hand_faces: np.ndarray) -> np.ndarray:
    """(N,) distance from each point to the hand's surface, negative inside it.

    The distance is to the nearest hand vertex (the hand's vertices are a few mm apart,
    so it overestimates by at most half that); inside/outside by ``trimesh``'s ray
    containment test (exact for ddfho's closed template hand; near the open wrist of a
    MANO mesh a few points may be misjudged, far from where objects are held).
    """
    import trimesh
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    d, _ = cKDTree(hand_vertices).query(points, k=1, workers=-1)
    hand = trimesh.Trimesh(hand_vertices, hand_faces, process=False)
    lo, hi = hand_vertices.min(axis=0), hand_vertices.max(axis=0)
    maybe = np.all((points >= lo) & (points <= hi), axis=1)
    inside = np.zeros(len(points), dtype=bool)
    if maybe.any():
        inside[maybe] = hand.contains(points[maybe])
    return np.where(inside, -d, d)


def carve_hand(field: np.ndarray, origin: np.ndarray, h: float, hand_vertices: np.ndarray, hand_faces: np.ndarray,
               truncation: float) -> np.ndarray:
    """``max(field, -d_hand / truncation)`` on the voxels near the hand (module
    docstring); ``field`` is scaled so that 1 = ``truncation`` (normalised units)."""
    lo = np.asarray(origin, dtype=np.float64)
    dims = np.array(field.shape)
    hv = np.asarray(hand_vertices, dtype=np.float64)
    # only voxels within the truncation of the hand's box can change
    i0 = np.clip(np.floor((hv.min(axis=0) - truncation - lo) / h).astype(int), 0, dims)
    i1 = np.clip(np.ceil((hv.max(axis=0) + truncation - lo) / h).astype(int) + 1, 0, dims)
    if np.any(i1 <= i0):
        return field
    sub = tuple(slice(a, b) for a, b in zip(i0, i1))
    axes = [lo[k] + h * np.arange(i0[k], i1[k]) for k in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    block = field[sub]
    # the hand only matters where the object is (inside or near its surface)
    near = (block < 0.999).reshape(-1)
    if not near.any():
        return field
    sd = np.full(len(pts), np.inf)
    sd[near] = signed_distance_to_hand(pts[near], hv, hand_faces)
    carved = np.maximum(block.reshape(-1), np.clip(-sd / truncation, -1.0, 1.0)).reshape(block.shape)
    out = field.copy()
    out[sub] = carved.astype(field.dtype)
    return out


def is_closed_manifold(faces: np.ndarray) -> bool:
    """Every edge is shared by exactly two faces, once in each direction (a closed,
    consistently wound, edge-manifold surface)."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    n = int(f.max()) + 1
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    directed = np.sort(a * n + b)  # one int64 key per directed edge (1-D sorts are fast)
    if np.any(directed[1:] == directed[:-1]):
        return False  # an edge used twice in one direction
    # each directed edge once and its reverse present: every edge has exactly two faces
    return bool(np.array_equal(directed, np.sort(b * n + a)))


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals of an outward-wound mesh."""
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)


def finish_mesh(vertices: np.ndarray, faces: np.ndarray, max_faces: int | None = None):
    """Outward winding, decimation to ``max_faces`` (when the result stays closed and
    manifold) and normals: (vertices (V, 3) float64, faces (F, 3) int64, normals (V, 3))."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if _signed_volume(v, f) < 0:
        f = f[:, ::-1].copy()
    if max_faces is not None and len(f) > max_faces:
        import fast_simplification

        # fast_simplification's default aggressiveness (7) now and then pinches an edge
        # into four faces; gentler passes (measured: 5 and 3 kept those meshes manifold)
        for agg, target in ((5.0, 1.0), (3.0, 1.0), (7.0, 1.0), (5.0, 0.9), (3.0, 0.8)):
            dv, df = fast_simplification.simplify(v, f.astype(np.int32), target_count=int(max_faces * target),
                                                  agg=agg)
            dv, df = np.asarray(dv, dtype=np.float64), np.asarray(df, dtype=np.int64)
            if len(df) and is_closed_manifold(df):
                if _signed_volume(dv, df) < 0:
                    df = df[:, ::-1].copy()
                v, f = dv, df
                break
    return v, f, vertex_normals(v, f)


def level_set_mesh(values: np.ndarray, origin: np.ndarray, h: float, max_faces: int | None = None):
    """The closed, outward-wound mesh of ``values`` (X, Y, Z) < 0 (voxel (i, j, k) at
    ``origin + h * (i, j, k)``, a free border), within ``max_faces``: marching cubes and
    :func:`finish_mesh`; when no decimation pass keeps the mesh manifold (a surface with
    many thin tunnels: quadric collapses pinch their edges), marching cubes again on every
    2nd, then 3rd voxel, which is closed by construction.  Returns (vertices (V, 3),
    faces (F, 3), normals (V, 3))."""
    from skimage.measure import marching_cubes

    for step in (1, 2, 3):
        verts, faces, _, _ = marching_cubes(values, 0.0, spacing=(h, h, h), step_size=step, allow_degenerate=False)
        out = finish_mesh(verts.astype(np.float64) + np.asarray(origin, dtype=np.float64), faces, max_faces)
        if max_faces is None or len(out[1]) <= max_faces:
            break
    return out


def penetration_volume(vertices: np.ndarray, faces: np.ndarray, hand_vertices: np.ndarray, hand_faces: np.ndarray,
                       step: float) -> float:
    """Volume of the closed mesh that lies inside the hand (units³ of the input),
    counted on a grid of spacing ``step`` over the two meshes' common box."""
    import trimesh

    v = np.asarray(vertices, dtype=np.float64)
    hv = np.asarray(hand_vertices, dtype=np.float64)
    lo = np.maximum(v.min(axis=0), hv.min(axis=0))
    hi = np.minimum(v.max(axis=0), hv.max(axis=0))
    if np.any(hi <= lo):
        return 0.0
    axes = [np.arange(lo[k] + step / 2, hi[k], step) for k in range(3)]
    if any(len(a) == 0 for a in axes):
        return 0.0
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    in_hand = trimesh.Trimesh(hv, hand_faces, process=False).contains(pts)
    if not in_hand.any():
        return 0.0
    in_obj = trimesh.Trimesh(v, faces, process=False).contains(pts[in_hand])
    return float(in_obj.sum() * step**3)
