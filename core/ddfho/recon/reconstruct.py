"""From a trained model and its inputs only, to a mesh of the held object.

DDF-HO: query rays that depend only on the hand's normalised frame (orthographic ray
grids from evenly spread view directions over the domain ball, never the object) ->
visible hits ``P + D θ`` -> a closed mesh (:func:`ddfho.recon.meshing.mesh_from_points`).
SDF baseline: the SDF on a regular grid over the domain -> marching cubes at 0.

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


@dataclass
class Reconstruction:
    """vertices_* (V, 3), faces (F, 3), points_* (N, 3) visible DDF hits (or SDF
    surface samples); "n" = normalised frame, "hand"/"camera" = metres."""

    faces: np.ndarray
    vertices_n: np.ndarray
    vertices_hand: np.ndarray
    vertices_camera: np.ndarray
    points_n: np.ndarray
    points_hand: np.ndarray
    points_camera: np.ndarray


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
        threshold: visibility probability above which a ray's hit is kept; None: the
            model's calibrated one for ``quality`` (``model.visibility_thresholds``, from
            its checkpoint; :mod:`ddfho.calibration`), else 0.8.
        outlier_radius, min_neighbours: hits with fewer neighbours within the radius
            (normalised units) are dropped before meshing.
    """

    def __init__(self, model, cfg, quality: str = "normal", chunk: int = 32768, threshold: float | None = None,
                 device: str | torch.device = "cpu", outlier_radius: float = 0.05, min_neighbours: int = 8):
        if quality not in QUALITY:
            raise DdfhoError(f"unknown quality '{quality}'; choose one of {', '.join(QUALITY)}")
        self.model = model.eval().to(device)
        self.cfg = cfg
        self.device = torch.device(device)
        self.views, self.grid, self.resolution = QUALITY[quality]
        self.chunk = chunk
        if threshold is None:  # the model's calibrated threshold (from its checkpoint), else 0.8
            from ddfho.calibration import threshold_for

            threshold = threshold_for(getattr(model, "visibility_thresholds", {}), quality)
        self.threshold = float(threshold)
        self.outlier_radius = outlier_radius  # normalised units (0.05 = 1 cm)
        self.min_neighbours = min_neighbours

    @torch.no_grad()
    def surface_points_n(self, item: dict, progress=None) -> np.ndarray:
        """(N, 3) surface points in the normalised frame predicted for one item."""
        batch = _batched(item, self.device)
        pyramid = self.model.encode_image(batch)
        if self.cfg.model.kind == "sdf":
            return self._sdf_points(batch, pyramid, progress)
        from ddfho.ddf import grid_query_rays
        from ddfho.recon.meshing import points_from_ddf

        rays = grid_query_rays(self.views, self.grid)
        o = torch.as_tensor(rays.origins, device=self.device)
        d = torch.as_tensor(rays.dirs, device=self.device)
        found = []
        n = len(o)
        for start in range(0, n, self.chunk):
            out = self.model.query(pyramid, batch, o[None, start:start + self.chunk], d[None, start:start + self.chunk])
            vis = torch.sigmoid(out["vis_logit"])[0]
            pts = points_from_ddf(o[start:start + self.chunk], d[start:start + self.chunk], vis, out["dist"][0],
                                  self.threshold)
            found.append(pts.cpu().numpy())
            if progress is not None:
                progress(min(n, start + self.chunk) / n)
        from ddfho.recon.meshing import remove_outliers

        return remove_outliers(np.concatenate(found), self.outlier_radius, self.min_neighbours)

    def _sdf_points(self, batch, pyramid, progress) -> np.ndarray:
        from skimage.measure import marching_cubes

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
        queried = torch.cat(values).numpy()
        field = np.full(len(grid), max(1.0, float(queried.max(initial=0.0))), dtype=queried.dtype)
        field[inside] = queried
        field = field.reshape(r, r, r)
        if not (field.min() < 0 < field.max()):
            return np.zeros((0, 3))
        verts, _, _, _ = marching_cubes(field, 0.0, spacing=(2.0 / (r - 1),) * 3)
        return verts - 1.0

    def __call__(self, item: dict, progress=None) -> Reconstruction:
        from ddfho.recon.meshing import mesh_from_points

        points_n = self.surface_points_n(item, progress)
        mesh = mesh_from_points(points_n, resolution=self.resolution)
        n2c = item[keys.NORM_TO_CAM].double().numpy()
        if keys.HAND_TO_NORM not in item:
            raise DdfhoError(f"the input lacks '{keys.HAND_TO_NORM}'; build inputs with ddfho.data (batch contract)")
        n2h = np.linalg.inv(item[keys.HAND_TO_NORM].double().numpy())
        return Reconstruction(
            faces=mesh.faces, vertices_n=mesh.vertices, vertices_hand=_apply(n2h, mesh.vertices),
            vertices_camera=_apply(n2c, mesh.vertices), points_n=points_n, points_hand=_apply(n2h, points_n),
            points_camera=_apply(n2c, points_n))
