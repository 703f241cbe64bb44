"""Evaluation metrics (IHOI convention): Chamfer distance and F-scores on point clouds; the
normal angle of a mesh (smoothness)."""

from ddfho.metrics.normals import normal_angle
from ddfho.metrics.pointcloud import (
    DEFAULT_TAUS,
    chamfer_distance,
    evaluate_points,
    fscore,
    nearest_distances,
    sample_surface,
    tau_key,
)

__all__ = [
    "DEFAULT_TAUS",
    "chamfer_distance",
    "evaluate_points",
    "fscore",
    "nearest_distances",
    "normal_angle",
    "sample_surface",
    "tau_key",
]
