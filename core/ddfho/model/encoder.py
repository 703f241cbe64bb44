"""Image encoder: a torchvision ResNet (random init, never downloaded) giving a feature pyramid.

Levels (ResNet18/34, input S x S): 0 stem (64 ch, S/2), 1 layer1 (64, S/4),
2 layer2 (128, S/8), 3 layer3 (256, S/16), 4 layer4 (512, S/32). The first
``pyramid_levels`` are kept; each is projected by a 1x1 conv to ``feature_dim``
channels. Because the 1x1 conv is linear and bilinear sampling is linear, projecting
the (small) maps once at encode time equals projecting every sample, and is far
cheaper for 20K rays x 9 samples. :func:`sample_features` then sums the bilinear
samples over levels.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from ddfho.errors import DdfhoError
from ddfho.model.resnet import resnet

#: Output channels of each pyramid level of ResNet18/34 (stem, layer1..4).
RESNET_CHANNELS = (64, 64, 128, 256, 512)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _load_state_dict(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"encoder_weights file not found: {path}; give a local torchvision ResNet state dict (.pth) or null")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's to fix
        raise DdfhoError(f"encoder_weights {path} is not a readable torch state dict ({type(exc).__name__})") from None
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise DdfhoError(f"encoder_weights {path} does not hold a state dict of tensors; save model.state_dict()")
    return state


class ImageEncoder(nn.Module):
    """ResNet feature pyramid with per-level 1x1 projections.

    Args:
        name: "resnet18" or "resnet34" (torchvision, ``weights=None``).
        pyramid_levels: number of levels kept, 1..5 (stem, layer1, ..., layer4).
        feature_dim: channels C of every projected level.
        weights_path: optional local torchvision state dict for the backbone
            (keys like ``conv1.weight``, ``layer1.0.conv1.weight``; ``fc.*`` ignored).

    ``forward(image (B, 3, S, S) in [0, 1]) -> list of pyramid_levels maps (B, C, H_l, W_l)``;
    the image is normalised with the ImageNet mean/std inside.
    """

    def __init__(self, name: str = "resnet34", pyramid_levels: int = 5, feature_dim: int = 256,
                 weights_path: str | Path | None = None) -> None:
        super().__init__()
        if name not in ("resnet18", "resnet34"):
            raise DdfhoError(f"encoder must be resnet18 or resnet34, got {name!r}")
        if not 1 <= int(pyramid_levels) <= 5:
            raise DdfhoError(f"pyramid_levels = {pyramid_levels} must be in 1..5 (stem + 4 ResNet stages)")
        self.name, self.levels, self.feature_dim = name, int(pyramid_levels), int(feature_dim)
        net = resnet(name)  # torchvision's modules and names, without importing torchvision
        if weights_path is not None:
            self._load_backbone(net, weights_path)
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu)
        self.pool = net.maxpool
        self.stages = nn.ModuleList([net.layer1, net.layer2, net.layer3, net.layer4][: self.levels - 1])
        self.proj = nn.ModuleList(nn.Conv2d(c, self.feature_dim, 1) for c in RESNET_CHANNELS[: self.levels])
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _load_backbone(self, net: nn.Module, weights_path) -> None:
        state = {k: v for k, v in _load_state_dict(weights_path).items() if not k.startswith("fc.")}
        own = net.state_dict()
        missing = [k for k in own if not k.startswith("fc.") and k not in state]
        unexpected = [k for k in state if k not in own]
        bad = [k for k in state if k in own and state[k].shape != own[k].shape]
        if missing or unexpected or bad:
            what = (f"{len(missing)} missing (e.g. {missing[:1]}), {len(unexpected)} unexpected (e.g. {unexpected[:1]}), "
                    f"{len(bad)} of wrong shape (e.g. {bad[:1]})")
            raise DdfhoError(f"encoder_weights {weights_path} do not match torchvision {self.name}: {what}; "
                             f"pass a {self.name} state dict")
        net.load_state_dict(state, strict=False)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        if image.dim() != 4 or image.shape[1] != 3:
            raise DdfhoError(f"image has shape {tuple(image.shape)}, expected (B, 3, S, S) RGB in [0, 1]")
        x = (image - self.mean.to(image.dtype)) / self.std.to(image.dtype)
        # channels-last: faster convolutions on CPU, and the maps come out ready for the channel-last projection
        x = self.stem(x.contiguous(memory_format=torch.channels_last))
        feats = [x]
        if self.levels > 1:
            x = self.pool(x)
            for stage in self.stages:
                x = stage(x)
                feats.append(x)
        return [_project(p, f) for p, f in zip(self.proj, feats)]


def _project(conv: nn.Conv2d, fmap: torch.Tensor) -> torch.Tensor:
    """``conv(fmap)`` of a 1x1 conv as a linear map over channel-last pixels: the same values, a (B, C, H, W)
    view of channel-last memory (so :func:`ddfho.model.feature_table.feature_table` needs no copy), and on
    CPU faster than the 1x1 convolution's backward."""
    out = F.linear(fmap.permute(0, 2, 3, 1), conv.weight.flatten(1), conv.bias)  # (B, H, W, C)
    return out.permute(0, 3, 1, 2)


def sample_features(pyramid: list[torch.Tensor], grid: torch.Tensor) -> torch.Tensor:
    """Bilinear features at grid points, summed over the pyramid levels.

    Args:
        pyramid: list of (B, C, H_l, W_l) projected maps (:class:`ImageEncoder` output).
        grid: (B, N, 2) ``grid_sample`` coordinates (``align_corners=False``, from
            :func:`ddfho.geometry.camera.pixel_to_grid` of the crop's pixels); they are
            valid for every level since all levels span the same image area. Points
            outside [-1, 1] get zero features (zero padding).

    Returns:
        (B, N, C) features.
    """
    if grid.dim() != 3 or grid.shape[-1] != 2:
        raise DdfhoError(f"grid has shape {tuple(grid.shape)}, expected (B, N, 2) grid_sample coordinates")
    g = grid[:, None]  # (B, 1, N, 2); kept in its own (float32) precision, maps are cast to it
    out = None
    for fmap in pyramid:
        s = F.grid_sample(fmap.to(g.dtype), g, mode="bilinear", padding_mode="zeros", align_corners=False)  # (B, C, 1, N)
        out = s if out is None else out + s
    return out[:, :, 0].transpose(1, 2)
