"""Networks: DDF-HO (:class:`DDFHO`), the IHOI-style SDF baseline (:class:`SDFBaseline`), their losses.

Modules: :mod:`encoder` (ResNet pyramid, :func:`sample_features`), :mod:`feature_table`
(the pyramid as one channel-last table, sampled by one embedding-bag lookup), :mod:`positional`
(NeRF encoding), :mod:`ray_features` (F2D / RFA), :mod:`hand_features` (F3D^G, F3D^L),
:mod:`mlp` (decoder), :mod:`ddf`, :mod:`sdf`, :mod:`losses`, :mod:`factory`.
Models consume the batch dict of :mod:`ddfho.data.batch`.
"""

from ddfho.model.ddf import DDFHO
from ddfho.model.encoder import ImageEncoder, sample_features
from ddfho.model.factory import build_model, count_parameters
from ddfho.model.feature_table import FeatureTable, feature_table, sample_table
from ddfho.model.hand_features import (
    GLOBAL_HAND_DIM,
    HandFeatures,
    LocalHandFeature,
    global_hand_feature,
    local_hand_dim,
    local_hand_feature,
    points_in_joint_frames,
)
from ddfho.model.losses import SDF_CLAMP, ddf_loss, sdf_loss, symmetry_loss
from ddfho.model.mlp import SkipMLP
from ddfho.model.positional import PositionalEncoding, positional_dim
from ddfho.model.ray_features import RayFeatureAggregation, RayProjection, project_rays
from ddfho.model.sdf import SDFBaseline

__all__ = [
    "DDFHO", "SDFBaseline", "build_model", "count_parameters",
    "ImageEncoder", "sample_features", "FeatureTable", "feature_table", "sample_table",
    "PositionalEncoding", "positional_dim",
    "RayFeatureAggregation", "RayProjection", "project_rays",
    "HandFeatures", "LocalHandFeature", "global_hand_feature", "local_hand_feature", "local_hand_dim",
    "points_in_joint_frames", "GLOBAL_HAND_DIM", "SkipMLP",
    "ddf_loss", "sdf_loss", "symmetry_loss", "SDF_CLAMP",
]
