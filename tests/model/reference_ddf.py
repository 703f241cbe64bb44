"""The DDF-HO query as first written (commit 6d8cd03), kept as the slow reference of
the fast path in :mod:`ddfho.model`.

It evaluates the same function with the same parameters (a :class:`ddfho.model.DDFHO`'s
modules) the straightforward way: rays laid out (B, R), one ``grid_sample`` per pyramid
level, ``nn.MultiheadAttention`` over the K_l projected keys and values, the hand
features on the dense layout, and every mirrored pair queried, masked or not. Only the
fixed-segment 2-D ray (``rfa_segment: fixed``) is modelled here.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ddfho.geometry.camera import invert_transform, pixel_to_grid
from ddfho.geometry.frames import transform_directions, transform_points
from ddfho.geometry.geodesic import nearest_joints_geodesic
from ddfho.geometry.rays import image_ray
from ddfho.geometry.segments import closest_bone


def sample_features(pyramid, grid):
    """(B, N, 2) grid -> (B, N, C): bilinear samples summed over levels, one grid_sample per level."""
    g = grid[:, None]
    out = None
    for fmap in pyramid:
        s = F.grid_sample(fmap.to(g.dtype), g, mode="bilinear", padding_mode="zeros", align_corners=False)
        out = s if out is None else out + s
    return out[:, :, 0].transpose(1, 2)


def project_rays(rays_o, rays_d, K, norm_to_cam, width, height, length, num_points):
    p_cam = transform_points(norm_to_cam, rays_o)
    q_cam = transform_points(norm_to_cam, rays_o + length * rays_d)
    ir = image_ray(p_cam, q_cam - p_cam, K[:, None], 1.0, num_samples=num_points)
    return pixel_to_grid(ir.start_px, width, height), pixel_to_grid(ir.samples_px, width, height), ir.degenerate


def ray_features(rfa_module, pyramid, rays_o, rays_d, K, norm_to_cam, width, height):
    b, r = rays_o.shape[:2]
    kl = rfa_module.num_points if rfa_module.rfa else 1
    grid_p, grid_l, degenerate = project_rays(rays_o, rays_d, K, norm_to_cam, width, height, rfa_module.length, kl)
    f_p = sample_features(pyramid, grid_p)
    if not rfa_module.rfa:
        return f_p
    f_l = sample_features(pyramid, grid_l.reshape(b, r * kl, 2)).reshape(b * r, kl, -1)
    att, _ = rfa_module.attn(f_p.reshape(b * r, 1, -1), f_l, f_l, need_weights=False)
    keep = (~degenerate).to(att.dtype).reshape(b * r, 1, 1)
    return f_p + (att * keep).reshape(b, r, -1)


def hand_features(module, rays_o, rays_d, joints_n, joint_frames_n):
    parts = []
    if module.global_hand:
        inv = invert_transform(joint_frames_n)
        o = transform_points(inv, rays_o[:, None])
        d = transform_directions(inv, rays_d[:, None])
        parts.append(torch.cat((o, d), -1).transpose(1, 2).flatten(-2))
    if module.ihf:
        cb = closest_bone(rays_o, rays_d, joints_n)
        nj = nearest_joints_geodesic(cb.bone, cb.u, joints_n, k=module.k)
        inv = invert_transform(joint_frames_n)
        local = transform_points(inv, cb.p_ray[:, None]).transpose(1, 2)
        idx = nj.indices[..., None].expand(nj.indices.shape + (3,))
        feat = torch.gather(local, -2, idx).flatten(-2)
        if module.with_distance:
            feat = torch.cat((feat, cb.dist[..., None]), -1)
        parts.append(feat)
    return torch.cat(parts, -1) if parts else None


def reference_query(model, pyramid, batch, rays_o, rays_d):
    """{"vis_logit": (B, R), "dist": (B, R)} of rays (B, R, 3), the slow way."""
    w, h = batch["image"].shape[-1], batch["image"].shape[-2]
    parts = [model.pe_origin(rays_o), model.pe_dir(rays_d),
             ray_features(model.ray_features, pyramid, rays_o, rays_d, batch["K"], batch["norm_to_cam"], w, h)]
    f3d = hand_features(model.hand_features, rays_o, rays_d, batch["joints_n"], batch["joint_frames_n"])
    if f3d is not None:
        parts.append(f3d)
    f = torch.cat(parts, -1)
    hh, h_vis = model.mlp(f, f[..., : model.ray_dim])
    return {"vis_logit": model.vis_head(h_vis)[..., 0], "dist": model.dist_head(hh)[..., 0]}


def reference_forward_train(model, batch):
    """``(pred, sym_pred)`` as :meth:`DDFHO.forward_train`, every mirrored pair queried."""
    pyramid = model.encoder(batch["image"])
    rays_o, rays_d = batch["rays_o"], batch["rays_d"]
    r, m = rays_o.shape[1], batch["sym_a_o"].shape[1]
    o = torch.cat((rays_o, batch["sym_a_o"], batch["sym_b_o"]), 1)
    d = torch.cat((rays_d, batch["sym_a_d"], batch["sym_b_d"]), 1)
    out = reference_query(model, pyramid, batch, o, d)
    pred = {k: v[:, :r] for k, v in out.items()}
    return pred, {"dist_a": out["dist"][:, r:r + m], "dist_b": out["dist"][:, r + m:]}
