"""Helpers for tests/model: small synthetic batches with the shapes of ``ddfho.data.batch`` (no files, no downloads)."""


import torch

from ddfho.config import ModelConfig
from ddfho.geometry.camera import intrinsics, make_transform
from ddfho.geometry.rays import normalize
from ddfho.geometry.rotations import axis_angle_to_matrix
from ddfho.hand.skeleton import EXTENDED_PARENTS, NUM_JOINTS


def small_model_config(**kw) -> ModelConfig:
    base = dict(encoder="resnet18", feature_dim=32, mlp_width=64, pe_freqs_origin=4, pe_freqs_dir=2)
    base.update(kw)
    return ModelConfig(**base)


def synthetic_hand(b: int, gen: torch.Generator, dtype=torch.float32):
    """joints_n (b, 21, 3) on a random tree (bones 0.2-0.5 units) and joint_frames_n (b, 16, 4, 4)."""
    joints = torch.zeros(b, len(EXTENDED_PARENTS), 3, dtype=torch.float64)
    for j, p in enumerate(EXTENDED_PARENTS):
        if p >= 0:
            step = normalize(torch.randn(b, 3, generator=gen, dtype=torch.float64))
            length = 0.2 + 0.3 * torch.rand(b, 1, generator=gen, dtype=torch.float64)
            joints[:, j] = joints[:, p] + step * length
        else:
            joints[:, j] = 0.3 * torch.randn(b, 3, generator=gen, dtype=torch.float64)
    rot = axis_angle_to_matrix(torch.randn(b, NUM_JOINTS, 3, generator=gen, dtype=torch.float64))
    frames = make_transform(rot, joints[:, :NUM_JOINTS])
    return joints.to(dtype), frames.to(dtype)


def make_batch(b: int = 2, r: int = 16, m: int = 4, p: int = 8, size: int = 64, seed: int = 0, dtype=torch.float32) -> dict:
    gen = torch.Generator().manual_seed(seed)
    joints, frames = synthetic_hand(b, gen, dtype)
    f = 1.5 * size
    K = intrinsics(f, f, (size - 1) / 2, (size - 1) / 2).to(dtype).expand(b, 3, 3).clone()
    # normalised -> camera: scale 0.2 m per unit, a rotation, and 0.6 m in front of the camera
    rot = axis_angle_to_matrix(0.5 * torch.randn(b, 3, generator=gen, dtype=torch.float64))
    t = torch.tensor([0.02, -0.01, 0.6], dtype=torch.float64).expand(b, 3)
    n2c = make_transform(0.2 * rot, t).to(dtype)
    rays_o = torch.randn(b, r, 3, generator=gen, dtype=torch.float64).to(dtype)
    rays_d = normalize(torch.randn(b, r, 3, generator=gen, dtype=torch.float64)).to(dtype)
    sym_a_o = torch.randn(b, m, 3, generator=gen).to(dtype)
    sym_a_d = normalize(torch.randn(b, m, 3, generator=gen)).to(dtype)
    flip = torch.tensor([1.0, 1.0, -1.0], dtype=dtype)
    hit = (torch.rand(b, r, generator=gen) > 0.5).to(dtype)
    return {
        "image": torch.rand(b, 3, size, size, generator=gen).to(dtype),
        "K": K,
        "norm_to_cam": n2c,
        "joints_n": joints,
        "joint_frames_n": frames,
        "rays_o": rays_o,
        "rays_d": rays_d,
        "rays_hit": hit,
        "rays_dist": hit * torch.rand(b, r, generator=gen).to(dtype),
        "sym_a_o": sym_a_o,
        "sym_a_d": sym_a_d,
        "sym_b_o": sym_a_o * flip,
        "sym_b_d": sym_a_d * flip,
        "sym_hit": (torch.rand(b, m, generator=gen) > 0.3).to(dtype),
        "sym_mask": torch.ones(b, m, dtype=dtype),
        "points": torch.randn(b, p, 3, generator=gen).to(dtype),
        "sdf": 0.2 * torch.randn(b, p, generator=gen).to(dtype),
        "category": torch.zeros(b, dtype=torch.long),
        "index": torch.arange(b),
    }
