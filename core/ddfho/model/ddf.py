"""DDF-HO: a conditional directed distance field (the paper's Sec. 3).

Per ray (P, theta) in the normalised frame::

    F = [gamma(P), gamma(theta), F2D, F3D^G (global_hand), F3D^L (ihf)]
    h = MLP(F)  (mlp_depth Linear+ReLU layers; [gamma(P), gamma(theta)] re-enter at skip_layer)
    vis_logit = Linear(h after vis_head_layer) -> 1   (a plain linear: P(hit) = sigmoid(logit) spans (0, 1))
    dist = Softplus(Linear(h after the last layer)) >= 0   (normalised units)
"""

from __future__ import annotations

import torch
from torch import nn

from ddfho.config import ModelConfig
from ddfho.data import batch as B
from ddfho.errors import DdfhoError
from ddfho.model import _inputs
from ddfho.model.encoder import ImageEncoder
from ddfho.model.hand_features import HandFeatures
from ddfho.model.mlp import SkipMLP
from ddfho.model.positional import PositionalEncoding
from ddfho.model.ray_features import RayFeatureAggregation


class DDFHO(nn.Module):
    """DDF-HO built from a :class:`ddfho.config.ModelConfig`.

    ``forward(batch, rays_o=None, rays_d=None) -> {"vis_logit": (B, R), "dist": (B, R)}``
    (the batch's rays by default). For many ray chunks of one image use
    ``pyramid = encode_image(batch)`` then ``query(pyramid, batch, rays_o, rays_d)``.
    Batch keys used: image, K, norm_to_cam, joints_n, joint_frames_n (+ rays_o, rays_d).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.kind != "ddf":
            raise DdfhoError(f"DDFHO needs model.kind 'ddf', got {cfg.kind!r}; use build_model")
        self.cfg = cfg
        self.encoder = ImageEncoder(cfg.encoder, cfg.pyramid_levels, cfg.feature_dim, cfg.encoder_weights)
        self.pe_origin = PositionalEncoding(cfg.pe_freqs_origin)
        self.pe_dir = PositionalEncoding(cfg.pe_freqs_dir)
        self.ray_features = RayFeatureAggregation(cfg.feature_dim, cfg.rfa, cfg.rfa_points, cfg.rfa_heads, cfg.rfa_length)
        self.hand_features = HandFeatures(cfg.global_hand, cfg.ihf, cfg.ihf_joints)
        self.ray_dim = self.pe_origin.out_dim + self.pe_dir.out_dim
        self.in_dim = self.ray_dim + self.ray_features.out_dim + self.hand_features.out_dim
        self.mlp = SkipMLP(self.in_dim, self.ray_dim, cfg.mlp_width, cfg.mlp_depth, cfg.skip_layer, cfg.vis_head_layer)
        self.vis_head = nn.Linear(cfg.mlp_width, 1)
        self.dist_head = nn.Sequential(nn.Linear(cfg.mlp_width, 1), nn.Softplus())

    def encode_image(self, batch: dict) -> list[torch.Tensor]:
        """The image feature pyramid: list of (B, feature_dim, H_l, W_l)."""
        _inputs.require(batch, B.IMAGE)
        return self.encoder(batch[B.IMAGE])

    def features(self, pyramid: list[torch.Tensor], batch: dict, rays_o: torch.Tensor, rays_d: torch.Tensor) -> torch.Tensor:
        """The MLP input F (B, R, in_dim) = [gamma(P), gamma(theta), F2D, F3D]."""
        _inputs.require(batch, B.K, B.NORM_TO_CAM, B.JOINTS_N, B.JOINT_FRAMES_N)
        w, h = _inputs.image_size(batch)
        parts = [self.pe_origin(rays_o), self.pe_dir(rays_d),
                 self.ray_features(pyramid, rays_o, rays_d, batch[B.K], batch[B.NORM_TO_CAM], w, h)]
        f3d = self.hand_features(rays_o, rays_d, batch[B.JOINTS_N], batch[B.JOINT_FRAMES_N])
        if f3d is not None:
            parts.append(f3d.to(parts[0].dtype))
        return torch.cat(parts, -1)

    def query(self, pyramid: list[torch.Tensor], batch: dict, rays_o: torch.Tensor | None = None,
              rays_d: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """DDF values of rays (B, R, 3) given an encoded image -> {"vis_logit": (B, R), "dist": (B, R)}."""
        rays_o, rays_d = _inputs.rays(batch, rays_o, rays_d)
        f = self.features(pyramid, batch, rays_o, rays_d)
        h, h_vis = self.mlp(f, f[..., : self.ray_dim])
        return {"vis_logit": self.vis_head(h_vis)[..., 0], "dist": self.dist_head(h)[..., 0]}

    def forward(self, batch: dict, rays_o: torch.Tensor | None = None,
                rays_d: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        return self.query(self.encode_image(batch), batch, rays_o, rays_d)

    def forward_train(self, batch: dict, symmetry: bool = True) -> tuple[dict, dict | None]:
        """One encoder pass and one MLP pass over rays and (if ``symmetry``) both mirrored sets.

        Returns ``(pred, sym_pred)``: ``pred`` as :meth:`forward` for the batch's rays;
        ``sym_pred`` {"dist_a": (B, M), "dist_b": (B, M)} (None without symmetry), the
        input :func:`ddfho.model.losses.ddf_loss` expects.
        """
        pyramid = self.encode_image(batch)
        rays_o, rays_d = _inputs.rays(batch, None, None)
        if not symmetry:
            return self.query(pyramid, batch, rays_o, rays_d), None
        _inputs.require(batch, B.SYM_A_O, B.SYM_A_D, B.SYM_B_O, B.SYM_B_D)
        r, m = rays_o.shape[1], batch[B.SYM_A_O].shape[1]
        o = torch.cat((rays_o, batch[B.SYM_A_O], batch[B.SYM_B_O]), 1)
        d = torch.cat((rays_d, batch[B.SYM_A_D], batch[B.SYM_B_D]), 1)
        out = self.query(pyramid, batch, o, d)
        pred = {k: v[:, :r] for k, v in out.items()}
        sym = {"dist_a": out["dist"][:, r: r + m], "dist_b": out["dist"][:, r + m:]}
        return pred, sym
