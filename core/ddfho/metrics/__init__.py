"""Evaluation metrics (IHOI convention): Chamfer distance and F-scores on point clouds."""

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
    "sample_surface",
    "tau_key",
]
