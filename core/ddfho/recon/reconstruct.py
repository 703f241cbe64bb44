"""From a trained model and its inputs only, to a mesh of the held object.

DDF-HO: a coarse pass of orthographic ray grids over the whole domain ball finds where
the object is; then :data:`QUALITY`'s query views (orthographic ray grids from evenly
spread directions) look at the ball around those hits only, so the rays are spent on
the object.  Both passes depend on the hand's normalised frame and the model's answers
only, never on the true object.  The visible hits ``P + D θ`` of the query views are
the DDF's point cloud.  ``meshing="poisson"`` (the default) meshes them by Poisson
reconstruction of the hits, each oriented towards the view that saw it
(:func:`ddfho.recon.poisson.mesh_by_poisson`); ``meshing="fusion"`` fuses the views
into a signed distance volume, misses included (:func:`ddfho.recon.fusion.mesh_from_views`).
Poisson was chosen on the val split (docs/BENCHMARKS.md, "Meshing: Poisson"): as
accurate, much smoother, one piece within the face budget, and faster.

``meshing="closing"`` is the earlier method, kept for comparison: full-ball grids
(:data:`CLOSING_QUALITY`) and a voxel closing of the hits
(:func:`ddfho.recon.meshing.mesh_from_points`).

SDF baseline: the SDF on a regular grid over the domain -> marching cubes at 0.  Both
models' meshes go through the same hygiene (:mod:`ddfho.recon.hygiene`): small parts
dropped, inner voids filled, the object cut back where it enters the hand (when the
hand is given), outward winding, a face budget per quality.

The mesh is returned in the normalised frame, the hand frame (metres) and the camera
frame (metres, OpenCV).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ddfho.data import batch as keys
from ddfho.errors import DdfhoError
from ddfho.quality import QUALITY_PRESETS

#: Quality presets: (views, rays per side of each view's grid, meshing resolution).
QUALITY = {name: (p.views, p.grid, p.resolution) for name, p in QUALITY_PRESETS.items()}

#: The coarse pass that finds the object: views x rays per side over the whole ball.
COARSE = (6, 20)

#: Most faces of the finished mesh, per quality (decimated where flat).
MAX_FACES = {"draft": 8000, "normal": 20000, "high": 60000}

#: The earlier meshing's presets (full-ball grids), for ``meshing="closing"``.
CLOSING_QUALITY = {"draft": (12, 48, 64), "normal": (20, 64, 96), "high": (42, 96, 128)}

MESHINGS = ("poisson", "fusion", "closing")

#: The query domain's radius (normalised units), as training samples it (ddfho.ddf.sampling).
DOMAIN_RADIUS = 1.0


@dataclass
class Reconstruction:
    """vertices_* (V, 3), faces (F, 3), normals_n (V, 3) unit outward vertex normals,
    points_* (N, 3) visible DDF hits (or SDF surface samples); "n" = normalised
    frame, "hand"/"camera" = metres."""

    faces: np.ndarray
    vertices_n: np.ndarray
    vertices_hand: np.ndarray
    vertices_camera: np.ndarray
    points_n: np.ndarray
    points_hand: np.ndarray
    points_camera: np.ndarray
    normals_n: np.ndarray | None = None


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def _batched(item: dict, device) -> dict:
    """A single dataset item as a batch of one, on ``device``."""
    out = {}
    for k, v in item.items():
        if isinstance(v, torch.Tensor):
            out[k] = v[None].to(device)
    return out


class Reconstructor:
    """Runs a DDF-HO or SDF model on one input at a time.

    Args:
        model: from :func:`ddfho.checkpoint.load_model`.
        cfg: its config.
        quality: "draft", "normal" or "high" (see :data:`QUALITY`).
        chunk: rays (or points) per forward pass.
        threshold: visibility probability above which a ray counts as a hit; None: 0.8
            for the coarse pass and the depth fusion's mesh, and for the point cloud and
            the Poisson mesh the model's calibrated one for ``quality``
            (``model.visibility_thresholds``, from its checkpoint; :mod:`ddfho.calibration`,
            which scores the points only), else 0.8.
        outlier_radius, min_neighbours: points with fewer neighbours within the radius
            (normalised units) are dropped from the point cloud.
        meshing: "poisson" (Poisson reconstruction of the query views' oriented hits),
            "fusion" (depth fusion of the query views) or "closing" (the earlier voxel
            closing of the hits, on the earlier full-ball grids).
    """

    def __init__(self, model, cfg, quality: str = "normal", chunk: int = 32768, threshold: float | None = None,
                 device: str | torch.device = "cpu", outlier_radius: float = 0.05, min_neighbours: int = 8,
                 meshing: str = "poisson"):
        if quality not in QUALITY:
            raise DdfhoError(f"unknown quality '{quality}'; choose one of {', '.join(QUALITY)}")
        if meshing not in MESHINGS:
            raise DdfhoError(f"unknown meshing '{meshing}'; choose one of {', '.join(MESHINGS)}")
        self.model = model.eval().to(device)
        self.cfg = cfg
        self.device = torch.device(device)
        self.quality = quality
        self.meshing = meshing
        table = CLOSING_QUALITY if meshing == "closing" else QUALITY
        self.views, self.grid, self.resolution = table[quality]
        self.max_faces = MAX_FACES[quality]
        self.chunk = chunk
        from ddfho.calibration import DEFAULT_THRESHOLD, threshold_for

        self.threshold = float(DEFAULT_THRESHOLD if threshold is None else threshold)
        self.points_threshold = float(threshold_for(getattr(model, "visibility_thresholds", {}), quality)
                                      if threshold is None else threshold)
        self.outlier_radius = outlier_radius  # normalised units (0.05 = 1 cm)
        self.min_neighbours = min_neighbours

    # ------------------------------------------------------------------ DDF queries
    def _ask(self, pyramid, batch, origins: np.ndarray, dirs: np.ndarray, progress, start: float, span: float):
        """(vis (N,), dist (N,)) float64 of the rays, in chunks; progress from ``start``
        over ``span``."""
        o = torch.as_tensor(origins, dtype=torch.float32, device=self.device)
        d = torch.as_tensor(dirs, dtype=torch.float32, device=self.device)
        vis, dist = [], []
        n = len(o)
        for s in range(0, n, self.chunk):
            out = self.model.query(pyramid, batch, o[None, s:s + self.chunk], d[None, s:s + self.chunk])
            vis.append(torch.sigmoid(out["vis_logit"])[0].reshape(-1).double().cpu())
            dist.append(out["dist"][0].reshape(-1).double().cpu())
            if progress is not None:
                progress(min(start + span * min(n, s + self.chunk) / n, 0.999))
        if n == 0:
            return np.zeros(0), np.zeros(0)
        return torch.cat(vis).numpy(), torch.cat(dist).numpy()

    def _object_bound(self, pyramid, batch, progress) -> tuple[np.ndarray, float]:
        """Centre and radius (normalised units) of a ball holding the coarse pass's hits
        plus a margin of 1.5 coarse ray spacings; the whole domain when it found too few."""
        from ddfho.recon.fusion import view_grids
        from ddfho.recon.meshing import remove_outliers

        radius = DOMAIN_RADIUS
        coarse = view_grids(*COARSE, radius=radius)
        vis, dist = self._ask(pyramid, batch, coarse.origins, coarse.directions, progress, 0.0, 0.1)
        hit = vis > self.threshold
        pts = coarse.origins[hit] + dist[hit, None] * coarse.directions[hit]
        pts = remove_outliers(pts, 2.5 * coarse.spacing, 2)
        if len(pts) < 5:
            return np.zeros(3), radius
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        r = float(np.linalg.norm(pts - centre, axis=1).max()) + 1.5 * coarse.spacing
        return centre, min(r, radius)

    def query_views(self, item: dict, progress=None):
        """The query views of one item and the DDF's answers: (ViewGrids, vis (N,),
        dist (N,)), normalised frame (DDF models only)."""
        from ddfho.recon.fusion import view_grids

        batch = _batched(item, self.device)
        with torch.no_grad():
            pyramid = self.model.encode_image(batch)
            radius = DOMAIN_RADIUS
            if self.meshing != "closing":
                centre, half = self._object_bound(pyramid, batch, progress)
                grids = view_grids(self.views, self.grid, centre=centre, half=half, radius=radius)
                start = 0.1
            else:
                grids = view_grids(self.views, self.grid, radius=radius)
                start = 0.0
            vis, dist = self._ask(pyramid, batch, grids.origins, grids.directions, progress, start, 1.0 - start)
        if progress is not None:
            progress(1.0)
        return grids, vis, dist

    def _points(self, grids, vis, dist) -> np.ndarray:
        from ddfho.recon.meshing import remove_outliers

        hit = vis > self.points_threshold
        pts = grids.origins[hit] + dist[hit, None] * grids.directions[hit]
        return remove_outliers(pts, self.outlier_radius, self.min_neighbours)

    @torch.no_grad()
    def surface_points_n(self, item: dict, progress=None) -> np.ndarray:
        """(N, 3) surface points in the normalised frame predicted for one item."""
        if self.cfg.model.kind == "sdf":
            return self._sdf_mesh(item, progress, None)[0]
        return self._points(*self.query_views(item, progress))

    # ------------------------------------------------------------------ SDF baseline
    def _sdf_field(self, batch, pyramid, progress) -> np.ndarray:
        """(r, r, r) SDF on the grid over [-1, 1]^3 (normalised units, negative inside)."""
        r = self.resolution
        axis = np.linspace(-1.0, 1.0, r)
        grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
        # The model knows the domain ball only (it is trained there, like DDF-HO's rays), so
        # only grid points within a voxel of it are queried (52 % of the cube); the rest
        # count as outside, which closes a surface cut by the ball as the DDF domain does.
        inside = np.linalg.norm(grid, axis=1) <= 1.0 + 2.0 / (r - 1)
        g = torch.as_tensor(grid[inside], dtype=torch.float32, device=self.device)
        values = []
        for start in range(0, len(g), self.chunk):
            values.append(self.model.query(pyramid, batch, g[None, start:start + self.chunk])["sdf"][0].cpu())
            if progress is not None:
                progress(min(len(g), start + self.chunk) / len(g))
        queried = torch.cat(values).numpy() if values else np.zeros(0, dtype=np.float32)
        field = np.full(len(grid), max(1.0, float(queried.max(initial=0.0))), dtype=np.float32)
        field[inside] = queried
        return field.reshape(r, r, r)

    def _sdf_points(self, batch, pyramid, progress) -> np.ndarray:
        """Vertices of the SDF's zero level set (the baseline's point cloud)."""
        from skimage.measure import marching_cubes

        field = self._sdf_field(batch, pyramid, progress)
        if not (field.min() < 0 < field.max()):
            return np.zeros((0, 3))
        r = self.resolution
        verts, _, _, _ = marching_cubes(field, 0.0, spacing=(2.0 / (r - 1),) * 3)
        return verts - 1.0

    def _sdf_mesh(self, item, progress, hand):
        """(points, SurfaceMesh) of the SDF baseline: marching cubes of its field after
        the shared hygiene."""
        from skimage.measure import marching_cubes

        from ddfho.recon.hygiene import carve_hand, clean_solid, level_set_mesh
        from ddfho.recon.meshing import SurfaceMesh

        batch = _batched(item, self.device)
        with torch.no_grad():
            pyramid = self.model.encode_image(batch)
            field = self._sdf_field(batch, pyramid, progress)
        if not (field.min() < 0 < field.max()):
            raise DdfhoError("the SDF baseline found no object surface (its field has no zero crossing); check the "
                             "hand pose and the camera K, or use another checkpoint")
        r = self.resolution
        h = 2.0 / (r - 1)
        origin = np.full(3, -1.0)
        trunc = 3.0 * h
        values = np.clip(field / trunc, -1.0, 1.0)
        values = np.pad(values, 1, constant_values=1.0)  # closed where the object meets the grid's side
        origin = origin - h
        points, _, _, _ = marching_cubes(values, 0.0, spacing=(h, h, h))
        points = points + origin
        if hand is not None:
            values = carve_hand(values, origin, h, np.asarray(hand[0]), np.asarray(hand[1]), truncation=trunc)
        values = clean_solid(values)
        verts, faces, normals = level_set_mesh(values, origin, h, self.max_faces)
        return points, SurfaceMesh(verts, faces, normals)

    # ------------------------------------------------------------------ the mesh
    def mesh_answers(self, grids, vis, dist, hand=None, points_n=None):
        """The DDF's mesh (:class:`ddfho.recon.meshing.SurfaceMesh`, normalised frame) from
        its answers ``vis``, ``dist`` (N,) on the query views ``grids``, by this
        reconstructor's meshing; ``hand`` as in :meth:`__call__`; ``points_n``: the
        point cloud (:meth:`_points`; made when not given)."""
        from ddfho.recon.fusion import mesh_from_views
        from ddfho.recon.meshing import mesh_from_points
        from ddfho.recon.poisson import mesh_by_poisson

        if self.meshing == "poisson":
            return mesh_by_poisson(grids, vis, dist, resolution=self.resolution, threshold=self.points_threshold,
                                   hand=hand, max_faces=self.max_faces, outlier_radius=self.outlier_radius,
                                   min_neighbours=self.min_neighbours)
        if points_n is None:
            points_n = self._points(grids, vis, dist)
        if self.meshing == "fusion":
            return mesh_from_views(grids, vis, dist, resolution=self.resolution, threshold=self.threshold,
                                   hand=hand, max_faces=self.max_faces, points=points_n)
        return mesh_from_points(points_n, resolution=self.resolution)

    def __call__(self, item: dict, progress=None, hand=None) -> Reconstruction:
        """The mesh of one item; ``hand``: optional (vertices (V, 3), faces (F, 3)) of
        the hand in the normalised frame (:func:`ddfho.recon.hygiene.hand_mesh_normalised`):
        the object is cut back where it enters the hand."""
        if keys.HAND_TO_NORM not in item:
            raise DdfhoError(f"the input lacks '{keys.HAND_TO_NORM}'; build inputs with ddfho.data (batch contract)")
        if self.cfg.model.kind == "sdf":
            points_n, mesh = self._sdf_mesh(item, progress, hand)
        else:
            grids, vis, dist = self.query_views(item, progress)
            points_n = self._points(grids, vis, dist)
            mesh = self.mesh_answers(grids, vis, dist, hand, points_n)
        n2c = item[keys.NORM_TO_CAM].double().numpy()
        n2h = np.linalg.inv(item[keys.HAND_TO_NORM].double().numpy())
        return Reconstruction(
            faces=mesh.faces, vertices_n=mesh.vertices, vertices_hand=_apply(n2h, mesh.vertices),
            vertices_camera=_apply(n2c, mesh.vertices), points_n=points_n, points_hand=_apply(n2h, points_n),
            points_camera=_apply(n2c, points_n), normals_n=mesh.normals)
