"""Deliberately broken user meshes (metres, about 0.1 m across), made here rather than
downloaded, for the watertight tests and the acceptance folder
(``python tests/shapes/broken_meshes.py DIR``).

Each case gives the mesh as a file writes it and points on the surface it stands for
(the reference a rebuilt object is measured against): the file's own surface, except
for the overlapping boxes, whose reference is the outer surface of their union.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh


def _sample(mesh, n=40000, seed=0):
    return trimesh.sample.sample_surface(mesh, n, seed=seed)[0]


def open_cylinder():
    """A can without its caps: the tube only (wide openings -> a thin-walled tube)."""
    cyl = trimesh.creation.cylinder(radius=0.033, height=0.12, sections=64)
    side = np.abs(cyl.face_normals[:, 2]) < 0.5
    tube = trimesh.Trimesh(cyl.vertices, cyl.faces[side], process=False)
    tube.remove_unreferenced_vertices()
    return tube, _sample(tube)


def sphere_with_holes():
    """A scan-like sphere with a dozen holes of one to five triangles, some touching
    (their boundaries share a vertex, which the light hole filler skips)."""
    sphere = trimesh.creation.icosphere(4, radius=0.05)
    rng = np.random.default_rng(3)
    drop = set()
    adjacency = {}
    for a, b in sphere.face_adjacency:
        adjacency.setdefault(a, []).append(b)
        adjacency.setdefault(b, []).append(a)
    for seed_face in rng.choice(len(sphere.faces), 12, replace=False):
        grow = [int(seed_face)]
        for _ in range(int(rng.integers(0, 4))):
            grow.append(int(rng.choice(adjacency[grow[-1]])))
        drop.update(grow)
    keep = np.setdiff1d(np.arange(len(sphere.faces)), sorted(drop))
    # two holes that touch at one vertex: drop two faces sharing only a vertex
    v0 = sphere.faces[keep[0], 0]
    around = [f for f in keep if v0 in sphere.faces[f]]
    pinch = [around[0]] + [f for f in around[1:] if len(set(sphere.faces[f]) & set(sphere.faces[around[0]])) == 1][:1]
    keep = np.setdiff1d(keep, pinch)
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    holed.remove_unreferenced_vertices()
    return holed, _sample(sphere)


def box_with_flipped_faces():
    box = trimesh.creation.box([0.12, 0.06, 0.04]).subdivide().subdivide()
    faces = box.faces.copy()
    flip = np.random.default_rng(1).choice(len(faces), len(faces) // 3, replace=False)
    faces[flip] = faces[flip][:, ::-1]
    mesh = trimesh.Trimesh(box.vertices, faces, process=False)
    return mesh, _sample(box)


def two_disjoint_parts():
    a = trimesh.creation.icosphere(3, radius=0.03)
    b = trimesh.creation.box([0.05, 0.04, 0.03])
    b.apply_translation([0.07, 0.0, 0.0])
    mesh = trimesh.util.concatenate([a, b])
    return mesh, _sample(mesh)


def seams_and_small_holes():
    """A UV sphere as a per-face exporter writes it (no vertex shared, so every seam is
    duplicated) with three small holes."""
    sphere = trimesh.creation.uv_sphere(radius=0.045, count=[32, 32])
    keep = np.ones(len(sphere.faces), dtype=bool)
    keep[[100, 101, 400, 700]] = False
    tri = sphere.vertices[sphere.faces[keep]]
    soup = trimesh.Trimesh(tri.reshape(-1, 3), np.arange(3 * keep.sum()).reshape(-1, 3), process=False)
    return soup, _sample(sphere)


def single_sheet_bowl():
    """A hemispherical bowl modelled as one sheet (no wall thickness), opening up."""
    sphere = trimesh.creation.icosphere(4, radius=0.06)
    bowl = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] < 0.0], process=False)
    bowl.remove_unreferenced_vertices()
    return bowl, _sample(bowl)


def overlapping_boxes():
    """Two closed boxes that interpenetrate (a T shape); reference: their union's outside."""
    a = trimesh.creation.box([0.12, 0.04, 0.04])
    b = trimesh.creation.box([0.04, 0.04, 0.10])
    b.apply_translation([0.0, 0.0, 0.04])
    mesh = trimesh.util.concatenate([a, b])
    pts = _sample(mesh, 80000)

    def inside(box, p, eps=1e-9):
        lo, hi = box.bounds
        return np.all((p > lo + eps) & (p < hi - eps), axis=1)

    return mesh, pts[~inside(a, pts) & ~inside(b, pts)]


CASES = {
    "open_cylinder": open_cylinder,
    "sphere_with_holes": sphere_with_holes,
    "box_flipped_faces": box_with_flipped_faces,
    "two_disjoint_parts": two_disjoint_parts,
    "seams_and_small_holes": seams_and_small_holes,
    "single_sheet_bowl": single_sheet_bowl,
    "overlapping_boxes": overlapping_boxes,
}


def chamfer_fraction(vertices, faces, reference_mesh, reference_points, n=20000, dense=400000) -> float:
    """Symmetric Chamfer between a mesh and what it should stand for, over the
    reference's largest extent: the mean of (a) the mean distance from the mesh's
    surface to ``reference_mesh`` and (b) the mean distance from ``reference_points``
    to the mesh.  Distances are to a dense sample (``dense`` points, spacing about
    0.1 % of a 0.1 m object), which is the metric's floor."""
    from scipy.spatial import cKDTree

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    ref = np.asarray(reference_points)
    ref = ref[np.random.default_rng(0).permutation(len(ref))[:n]]
    a = cKDTree(_sample(reference_mesh, dense, seed=6)).query(_sample(mesh, n, seed=5))[0].mean()
    b = cKDTree(_sample(mesh, dense, seed=7)).query(ref)[0].mean()
    return float(0.5 * (a + b) / (ref.max(0) - ref.min(0)).max())


def write_folder(folder) -> list[Path]:
    """Write every case as ``folder/<name>.ply`` (the acceptance folder); returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, make in CASES.items():
        mesh, _ = make()
        path = folder / f"{name}.ply"
        mesh.export(path)
        paths.append(path)
    return paths


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/shapes/broken_meshes.py DIR")
    for p in write_folder(sys.argv[1]):
        print(p)
