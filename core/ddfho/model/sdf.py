"""IHOI-style SDF baseline: per query point, image patch feature + point in the joint frames + PE -> SDF.

Per point X (normalised frame)::

    F = [gamma(X), F_patch(project(X)), X in the 16 joint frames (48)]
    sdf = Linear(MLP(F))   (normalised units; gamma(X) re-enters at skip_layer)
"""

from __future__ import annotations

import torch
from torch import nn

from ddfho.config import ModelConfig
from ddfho.data import batch as B
from ddfho.errors import DdfhoError
from ddfho.geometry.camera import pixel_to_grid, project
from ddfho.geometry.frames import transform_points
from ddfho.hand.skeleton import NUM_JOINTS
from ddfho.model import _inputs
from ddfho.model.encoder import ImageEncoder, sample_features
from ddfho.model.hand_features import points_in_joint_frames
from ddfho.model.mlp import SkipMLP
from ddfho.model.positional import PositionalEncoding

#: Points closer to the camera plane than this (metres) get zero image features.
Z_NEAR = 1e-3


class SDFBaseline(nn.Module):
    """The SDF baseline built from a ModelConfig (kind "sdf"; rfa/ihf/vis options unused).

    ``forward(batch, points=None) -> {"sdf": (B, P)}``; ``encode_image(batch)`` and
    ``query(pyramid, batch, points)`` split it for chunked evaluation. ``global_hand``
    toggles the joint-frame feature.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.kind != "sdf":
            raise DdfhoError(f"SDFBaseline needs model.kind 'sdf', got {cfg.kind!r}; use build_model")
        self.cfg = cfg
        self.encoder = ImageEncoder(cfg.encoder, cfg.pyramid_levels, cfg.feature_dim, cfg.encoder_weights)
        self.pe = PositionalEncoding(cfg.pe_freqs_origin)
        self.in_dim = self.pe.out_dim + cfg.feature_dim + NUM_JOINTS * 3 * bool(cfg.global_hand)
        self.mlp = SkipMLP(self.in_dim, self.pe.out_dim, cfg.mlp_width, cfg.mlp_depth, cfg.skip_layer, None)
        self.sdf_head = nn.Linear(cfg.mlp_width, 1)

    def encode_image(self, batch: dict) -> list[torch.Tensor]:
        _inputs.require(batch, B.IMAGE)
        return self.encoder(batch[B.IMAGE])

    def features(self, pyramid: list[torch.Tensor], batch: dict, points: torch.Tensor) -> torch.Tensor:
        """MLP input (B, P, in_dim)."""
        _inputs.require(batch, B.K, B.NORM_TO_CAM, B.JOINT_FRAMES_N)
        w, h = _inputs.image_size(batch)
        pix, z = project(transform_points(batch[B.NORM_TO_CAM], points), batch[B.K][:, None], return_depth=True)
        grid = torch.where((z >= Z_NEAR)[..., None], pixel_to_grid(pix, w, h), torch.full_like(pix, 2.0))  # 2: outside
        parts = [self.pe(points), sample_features(pyramid, grid)]
        if self.cfg.global_hand:
            parts.append(points_in_joint_frames(points, batch[B.JOINT_FRAMES_N]).flatten(-2))
        return torch.cat(parts, -1)

    def query(self, pyramid: list[torch.Tensor], batch: dict, points: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        if points is None:
            _inputs.require(batch, B.POINTS)
            points = batch[B.POINTS]
        if points.dim() != 3 or points.shape[-1] != 3:
            raise DdfhoError(f"points has shape {tuple(points.shape)}, expected (B, P, 3) in the normalised frame")
        f = self.features(pyramid, batch, points)
        h, _ = self.mlp(f, f[..., : self.pe.out_dim])
        return {"sdf": self.sdf_head(h)[..., 0]}

    def forward(self, batch: dict, points: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        return self.query(self.encode_image(batch), batch, points)
