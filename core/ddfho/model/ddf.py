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
from ddfho.model.feature_table import FeatureTable, feature_table
from ddfho.model.hand_features import HandFeatures
from ddfho.model.mlp import SkipMLP
from ddfho.model.positional import PositionalEncoding
from ddfho.model.ray_features import RayFeatureAggregation


class DDFHO(nn.Module):
    """DDF-HO built from a :class:`ddfho.config.ModelConfig`.

    ``forward(batch, rays_o=None, rays_d=None) -> {"vis_logit": (B, R), "dist": (B, R)}``
    (the batch's rays by default). For many ray chunks of one image use
    ``table = feature_table(encode_image(batch))`` then ``query(table, batch, rays_o, rays_d)``.
    Inside, rays of all images are one flat list (:meth:`query_flat`).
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
        self.ray_features = RayFeatureAggregation(cfg.feature_dim, cfg.rfa, cfg.rfa_points, cfg.rfa_heads, cfg.rfa_length,
                                                  cfg.rfa_segment)
        self.hand_features = HandFeatures(cfg.global_hand, cfg.ihf, cfg.ihf_joints)
        self.ray_dim = self.pe_origin.out_dim + self.pe_dir.out_dim
        self.in_dim = self.ray_dim + self.ray_features.out_dim + self.hand_features.out_dim
        self.mlp = SkipMLP(self.in_dim, self.ray_dim, cfg.mlp_width, cfg.mlp_depth, cfg.skip_layer, cfg.vis_head_layer)
        self.vis_head = nn.Linear(cfg.mlp_width, 1)
        self.dist_head = nn.Sequential(nn.Linear(cfg.mlp_width, 1), nn.Softplus())

    def compile_geometry(self, enabled: bool = True) -> None:
        """Use ``torch.compile``'d per-ray geometry (the 2-D ray's feature-table taps, the hand features)
        from the next query on: the same values, faster on CPU; for training (``train.compile``), never
        the inference path. See :mod:`ddfho.model.compiled`."""
        self.ray_features.use_compiled = bool(enabled)
        self.hand_features.use_compiled = bool(enabled)

    def encode_image(self, batch: dict) -> list[torch.Tensor]:
        """The image feature pyramid: list of (B, feature_dim, H_l, W_l)."""
        _inputs.require(batch, B.IMAGE)
        return self.encoder(batch[B.IMAGE])

    def query_flat(self, table: FeatureTable, batch: dict, rays_o: torch.Tensor, rays_d: torch.Tensor,
                   image: torch.Tensor) -> dict[str, torch.Tensor]:
        """DDF values of a flat list of rays (N, 3) of the batch's images ``image`` (N,) long.

        ``table`` is :func:`~ddfho.model.feature_table.feature_table` of the encoded batch.
        Returns {"vis_logit": (N,), "dist": (N,)}.
        """
        _inputs.require(batch, B.K, B.NORM_TO_CAM, B.JOINTS_N, B.JOINT_FRAMES_N)
        w, h = _inputs.image_size(batch)
        ray = torch.cat((self.pe_origin(rays_o), self.pe_dir(rays_d)), -1)  # (N, ray_dim), no gradient
        parts = [ray, self.ray_features.flat(table, rays_o, rays_d, image, batch[B.K], batch[B.NORM_TO_CAM], w, h)]
        f3d = self.hand_features.flat(rays_o, rays_d, image, batch[B.JOINTS_N], batch[B.JOINT_FRAMES_N])
        if f3d is not None:
            parts.append(f3d.to(ray.dtype))
        hid, h_vis = self.mlp.forward_parts(parts, ray)
        return {"vis_logit": self.vis_head(h_vis)[:, 0], "dist": self.dist_head(hid)[:, 0]}

    def query(self, pyramid: list[torch.Tensor] | FeatureTable, batch: dict, rays_o: torch.Tensor | None = None,
              rays_d: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """DDF values of rays (B, R, 3) given an encoded image -> {"vis_logit": (B, R), "dist": (B, R)}.

        ``pyramid``: :meth:`encode_image`'s output, or its feature table (to query many chunks).
        """
        rays_o, rays_d = _inputs.rays(batch, rays_o, rays_d)
        table = pyramid if isinstance(pyramid, FeatureTable) else feature_table(pyramid)
        b, r = rays_o.shape[:2]
        image = torch.arange(b, device=rays_o.device).repeat_interleave(r)
        out = self.query_flat(table, batch, rays_o.reshape(b * r, 3), rays_d.reshape(b * r, 3), image)
        return {k: v.reshape(b, r) for k, v in out.items()}

    def forward(self, batch: dict, rays_o: torch.Tensor | None = None,
                rays_d: torch.Tensor | None = None, pairs: bool = False):
        """:meth:`query` of the batch's (or the given) rays; with ``pairs``, :meth:`forward_train` instead
        (so a DDP wrapper's forward can run it)."""
        if pairs:
            return self.forward_train(batch, symmetry=True)
        return self.query(self.encode_image(batch), batch, rays_o, rays_d)

    def forward_train(self, batch: dict, symmetry: bool = True) -> tuple[dict, dict | None]:
        """One encoder pass and one MLP pass over the rays and (if ``symmetry``) the mirrored pairs.

        Returns ``(pred, sym_pred)``: ``pred`` as :meth:`forward` for the batch's rays;
        ``sym_pred`` {"dist_a": (B, M), "dist_b": (B, M)} (None without symmetry), the
        input :func:`ddfho.model.losses.ddf_loss` expects. Only the pairs the symmetry
        loss weighs (``sym_mask * sym_hit > 0``) are queried; the others cost nothing
        and read 0 in both sets, where the loss gives them no weight.
        """
        table = feature_table(self.encode_image(batch))
        rays_o, rays_d = _inputs.rays(batch, None, None)
        if not symmetry:
            return self.query(table, batch, rays_o, rays_d), None
        _inputs.require(batch, B.SYM_A_O, B.SYM_A_D, B.SYM_B_O, B.SYM_B_D, B.SYM_HIT, B.SYM_MASK)
        b, r = rays_o.shape[:2]
        m = batch[B.SYM_A_O].shape[1]
        pair_img, pair_j = ((batch[B.SYM_MASK] * batch[B.SYM_HIT]) > 0).nonzero(as_tuple=True)
        image = torch.arange(b, device=rays_o.device).repeat_interleave(r)
        o = torch.cat((rays_o.reshape(b * r, 3), batch[B.SYM_A_O][pair_img, pair_j], batch[B.SYM_B_O][pair_img, pair_j]))
        d = torch.cat((rays_d.reshape(b * r, 3), batch[B.SYM_A_D][pair_img, pair_j], batch[B.SYM_B_D][pair_img, pair_j]))
        out = self.query_flat(table, batch, o, d, torch.cat((image, pair_img, pair_img)))
        pred = {k: v[: b * r].reshape(b, r) for k, v in out.items()}
        n = pair_img.shape[0]
        zeros = out["dist"].new_zeros(b, m)
        sym = {"dist_a": zeros.index_put((pair_img, pair_j), out["dist"][b * r: b * r + n]),
               "dist_b": zeros.index_put((pair_img, pair_j), out["dist"][b * r + n:])}
        return pred, sym
