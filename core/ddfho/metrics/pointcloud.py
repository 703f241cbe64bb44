"""Point-cloud metrics for reconstructed object surfaces (IHOI convention, as the paper).

Both point sets are in the same frame (the hand frame), in metres, with no alignment.
With ``d(p, X) = min_x ||p - x||``:

- Chamfer distance ``CD = mean_{p in P} d(p, G)^2 + mean_{g in G} d(g, P)^2``
  (squared distances, each direction averaged, the two summed), in m^2.  The paper's
  "CD" figures are this value x 1e4 (cm^2) although the paper labels them mm.
- F-score at ``tau``: ``F = 2 P R / (P + R)`` with the textbook precision
  ``P = share of predicted points within tau of G`` (divided by the number of
  *predicted* points; the reference code divides by the GT count, a bug) and recall
  ``R = share of GT points within tau of P``.

An empty prediction scores ``F = P = R = 0`` and ``CD = inf``; an empty ground truth
is an input error.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ddfho.errors import DdfhoError

__all__ = [
    "DEFAULT_TAUS",
    "as_points",
    "nearest_distances",
    "chamfer_distance",
    "fscore",
    "evaluate_points",
    "sample_surface",
    "tau_key",
]

DEFAULT_TAUS = (0.005, 0.01)


def as_points(x, name: str = "points", allow_empty: bool = True) -> np.ndarray:
    """``x`` as a float64 (N, 3) array; a torch tensor, list or (N, 3) array is accepted."""
    if hasattr(x, "detach"):  # torch tensor, without importing torch
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        a = a.reshape(0, 3)
    if a.ndim != 2 or a.shape[1] != 3:
        raise DdfhoError(f"{name} must be an (N, 3) array of points, got shape {tuple(a.shape)}; pass xyz rows in metres")
    if not np.isfinite(a).all():
        bad = int((~np.isfinite(a)).any(axis=1).sum())
        raise DdfhoError(f"{name} holds {bad} non-finite point(s) (NaN or inf); drop them before evaluating")
    if not allow_empty and len(a) == 0:
        raise DdfhoError(f"{name} is empty; the ground-truth surface needs at least one point")
    return a


def nearest_distances(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """For each point of ``src`` the Euclidean distance to its nearest point in ``dst``
    (KD-tree on ``dst``, all cores); ``inf`` for every point when ``dst`` is empty."""
    src = as_points(src, "src")
    dst = as_points(dst, "dst")
    if len(src) == 0:
        return np.zeros(0)
    if len(dst) == 0:
        return np.full(len(src), np.inf)
    d, _ = cKDTree(dst).query(src, k=1, workers=-1)
    return np.asarray(d, dtype=np.float64)


def _cd_from(d_pg: np.ndarray, d_gp: np.ndarray) -> float:
    if len(d_pg) == 0 or len(d_gp) == 0:
        return math.inf
    return float(np.mean(d_pg**2) + np.mean(d_gp**2))


def _f_from(d_pg: np.ndarray, d_gp: np.ndarray, tau: float) -> tuple[float, float, float]:
    precision = float(np.mean(d_pg < tau)) if len(d_pg) else 0.0
    recall = float(np.mean(d_gp < tau)) if len(d_gp) else 0.0
    f = 2.0 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return float(f), precision, recall


def _check_tau(tau) -> float:
    tau = float(tau)
    if not (tau > 0 and math.isfinite(tau)):
        raise DdfhoError(f"F-score threshold tau must be a positive length in metres, got {tau}")
    return tau


def chamfer_distance(pred, gt) -> float:
    """Chamfer distance in m^2: ``mean_P d(p,G)^2 + mean_G d(g,P)^2``; ``inf`` if ``pred`` is empty."""
    pred = as_points(pred, "pred")
    gt = as_points(gt, "gt", allow_empty=False)
    return _cd_from(nearest_distances(pred, gt), nearest_distances(gt, pred))


def fscore(pred, gt, tau: float) -> tuple[float, float, float]:
    """``(f, precision, recall)`` at threshold ``tau`` (metres); a point counts when its
    nearest neighbour in the other set is strictly closer than ``tau``."""
    tau = _check_tau(tau)
    pred = as_points(pred, "pred")
    gt = as_points(gt, "gt", allow_empty=False)
    return _f_from(nearest_distances(pred, gt), nearest_distances(gt, pred), tau)


def tau_key(tau: float) -> str:
    """Name of the threshold in result dicts: 0.005 -> '5mm', 0.0025 -> '2.5mm'."""
    mm = round(float(tau) * 1000.0, 6)
    return f"{mm:g}mm"


def evaluate_points(pred, gt, taus=DEFAULT_TAUS) -> dict:
    """All point metrics in one pass (two KD-tree queries).

    Returns python floats: ``cd`` (m^2), ``cd_x1e4`` (the paper's unit), and for each
    tau ``f@5mm``, ``precision@5mm``, ``recall@5mm`` ..., plus ``n_pred`` / ``n_gt``.
    An empty prediction gives ``cd = cd_x1e4 = inf`` and all F / P / R = 0.
    """
    taus = [_check_tau(t) for t in taus]
    pred = as_points(pred, "pred")
    gt = as_points(gt, "gt", allow_empty=False)
    d_pg = nearest_distances(pred, gt)
    d_gp = nearest_distances(gt, pred)
    cd = _cd_from(d_pg, d_gp)
    out: dict = {"cd": cd, "cd_x1e4": cd * 1e4, "n_pred": int(len(pred)), "n_gt": int(len(gt))}
    for tau in taus:
        f, p, r = _f_from(d_pg, d_gp, tau)
        k = tau_key(tau)
        out[f"f@{k}"] = f
        out[f"precision@{k}"] = p
        out[f"recall@{k}"] = r
    return out


def sample_surface(mesh_or_vertices, faces=None, n: int = 12000, seed: int = 0) -> np.ndarray:
    """``n`` points sampled uniformly (by area) on a triangle mesh, reproducibly.

    ``mesh_or_vertices`` is a ``trimesh.Trimesh`` or a (V, 3) vertex array with
    ``faces`` (F, 3).  Uses ``trimesh.sample.sample_surface`` with ``seed``.
    """
    import trimesh

    if isinstance(mesh_or_vertices, trimesh.Trimesh):
        mesh = mesh_or_vertices
    else:
        if faces is None:
            raise DdfhoError("sample_surface needs faces when given a vertex array; pass (vertices, faces) or a trimesh")
        v = as_points(mesh_or_vertices, "vertices")
        f = np.asarray(faces, dtype=np.int64)
        if f.ndim != 2 or f.shape[1] != 3:
            raise DdfhoError(f"faces must be an (F, 3) integer array, got shape {tuple(f.shape)}")
        mesh = trimesh.Trimesh(v, f, process=False)
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise DdfhoError("cannot sample points on a mesh with no surface area; check the mesh has faces")
    n = int(n)
    if n <= 0:
        raise DdfhoError(f"number of surface samples must be positive, got {n}")
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts, dtype=np.float64)
