"""Clean-up of user meshes: merge, drop bad faces, close small holes, orient outward."""

from __future__ import annotations

import numpy as np

#: Holes whose perimeter is at most this fraction of the bounding-box diagonal are
#: closed; larger openings (a bowl's rim on a single-sheet model) are left alone.
SMALL_HOLE_FRACTION = 0.3


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Closed loops of boundary half-edges, each an array of vertex indices in the
    direction the faces traverse them.  Loops through a vertex that starts more
    than one boundary edge (non-manifold boundary) are skipped."""
    half = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, inverse, counts = np.unique(np.sort(half, axis=1), axis=0, return_inverse=True, return_counts=True)
    boundary = half[counts[inverse.reshape(-1)] == 1]
    starts, n_out = np.unique(boundary[:, 0], return_counts=True)
    bad = set(starts[n_out > 1].tolist())
    nxt = {int(a): int(b) for a, b in boundary if int(a) not in bad}
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, cur, ok = [start], nxt[start], True
        while cur != start:
            if cur not in nxt or cur in seen or len(loop) > len(nxt):
                ok = False
                break
            loop.append(cur)
            cur = nxt[cur]
        seen.update(loop)
        if ok and len(loop) >= 3:
            loops.append(np.array(loop))
    return loops


def fill_small_holes(mesh, max_perimeter: float) -> int:
    """Close each boundary loop shorter than ``max_perimeter`` (mesh units) with a fan of
    triangles around its centroid, wound to match its neighbours.  trimesh's own
    ``fill_holes`` only closes holes of one missing triangle or quad.

    Returns the number of holes closed; ``mesh`` is modified in place.
    """
    v = np.asarray(mesh.vertices)
    new_vertices, new_faces = [], []
    for loop in boundary_loops(np.asarray(mesh.faces)):
        pts = v[loop]
        if np.linalg.norm(pts - np.roll(pts, -1, axis=0), axis=1).sum() > max_perimeter:
            continue
        centre = len(v) + len(new_vertices)
        new_vertices.append(pts.mean(axis=0))
        # The existing face runs a -> b along the hole, so the new one runs b -> a.
        new_faces.append(np.column_stack([np.roll(loop, -1), loop, np.full(len(loop), centre)]))
    if new_faces:
        mesh.vertices = np.vstack([v, np.array(new_vertices)])
        mesh.faces = np.vstack([mesh.faces] + new_faces)
    return len(new_faces)


def repair(mesh, return_source: bool = False):
    """Return a cleaned copy of a trimesh: textures/normals dropped, duplicate vertices
    merged, degenerate and duplicate faces removed, small holes closed, winding made
    consistent and normals outward where the mesh is closed.

    With ``return_source``, also (F,) int64: the input face each output face is (its
    winding may be flipped), -1 for faces added to close holes.

    Never raises for a bad (but readable) mesh; check ``is_watertight`` afterwards.
    """
    import trimesh

    m = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), process=False)
    source = np.arange(len(m.faces))
    m.merge_vertices()
    for which in ("nondegenerate_faces", "unique_faces"):
        keep = getattr(m, which)()
        m.update_faces(keep)
        source = source[keep]
    m.remove_unreferenced_vertices()
    if len(m.faces) == 0:
        return (m, source) if return_source else m
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
        diagonal = float(np.linalg.norm(m.extents))
        if not m.is_watertight and fill_small_holes(m, SMALL_HOLE_FRACTION * diagonal):
            m.merge_vertices()
    source = np.concatenate([source, np.full(len(m.faces) - len(source), -1, dtype=np.int64)])
    trimesh.repair.fix_normals(m, multibody=True)
    return (m, source) if return_source else m
