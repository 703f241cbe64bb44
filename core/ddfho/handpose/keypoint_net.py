"""ddfho's own hand keypoint network (stage "keypoint net" of :mod:`~ddfho.handpose.detect`),
trained on our renders (:mod:`~ddfho.handpose.keypoint_train`), where the ground truth is free.

Input: a square crop of the photo resized to :data:`INPUT_SIZE` pixels, RGB in [0, 1],
and the crop's place in the camera (its centre's normalised image coordinates and its
side over the focal length, so the 3-D head knows the viewing ray).  Outputs:

- ``uv`` (B, 21, 2): the 21 keypoints (:mod:`ddfho.hand.skeleton` order) in crop
  coordinates normalised to [0, 1] (0 = the crop's left/top edge, 1 = its right/bottom
  edge), the soft-argmax of 21 heatmaps of (INPUT_SIZE / 4)² cells;
- ``xyz`` (B, 21, 3): the keypoints relative to the wrist, OpenCV camera axes, metres;
- ``presence`` (B,): the logit of "a right hand is in the crop".

The trunk is ResNet-18's stem and stages 1-3 (:mod:`ddfho.model.resnet`, stride 16),
initialised by the trainer from the shipped DDF model's image encoder (trained on our
hand-object renders; the stem and stages 1-2 stay frozen); a two-step upsampling decoder with lateral connections from
stages 1-2 gives the heatmaps (stride 4).  Right hands only: a left hand is detected in
the mirrored photo (:class:`KeypointPredictor`).

:class:`KeypointPredictor` runs it on a photo: once on the whole photo, then on crops
centred on the found keypoints (twice their extent), and keeps the last crop's answer.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ddfho.errors import DdfhoError
from ddfho.hand.skeleton import NUM_KEYPOINTS
from ddfho.model.resnet import resnet

#: Side (pixels) of the crop the network sees.
INPUT_SIZE = 128
#: Crop side over the keypoints' extent (longer side of their box) for the refining passes.
CROP_FACTOR = 2.0
#: Passes after the whole-photo one (each re-centred on the previous keypoints).
REFINE_PASSES = 2
#: Root-relative coordinates are predicted in this unit (metres) to keep the outputs near 1.
XYZ_UNIT = 0.1
WEIGHTS_FORMAT = "ddfho-hand-keypoints"
WEIGHTS_VERSION = 1
#: The shipped weights (``ddfho hand train-keypoints ... --export`` writes them).
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "models" / "hand_keypoints.pt"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
RETRAIN_HINT = ("restore core/ddfho/models/hand_keypoints.pt from the repository (git checkout -- "
                "core/ddfho/models/hand_keypoints.pt) or train new weights with `ddfho hand train-keypoints`")


def _conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class KeypointNet(nn.Module):
    """``forward(image (B, 3, S, S) in [0, 1], crop_ray (B, 3)) -> dict`` of ``uv`` (B, 21, 2)
    in [0, 1] crop coordinates, ``heatmaps`` (B, 21, S/4, S/4) logits, ``xyz`` (B, 21, 3)
    root-relative metres (camera axes) and ``presence`` (B,) logits.

    crop_ray: the crop centre's ((u - cx) / fx, (v - cy) / fy) and the crop side / fx.
    """

    def __init__(self) -> None:
        super().__init__()
        net = resnet("resnet18")
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool)  # stride 4, 64 ch
        self.layer1, self.layer2, self.layer3 = net.layer1, net.layer2, net.layer3  # strides 4, 8, 16
        self.up1 = nn.Sequential(nn.ConvTranspose2d(256, 64, 4, 2, 1, bias=False), nn.BatchNorm2d(64),
                                 nn.ReLU(inplace=True))
        self.lat2 = nn.Conv2d(128, 64, 1)
        self.up2 = nn.Sequential(nn.ConvTranspose2d(64, 32, 4, 2, 1, bias=False), nn.BatchNorm2d(32),
                                 nn.ReLU(inplace=True))
        self.lat1 = nn.Conv2d(64, 32, 1)
        self.heat = nn.Sequential(_conv_bn(32, 32), nn.Conv2d(32, NUM_KEYPOINTS, 1))
        self.reduce = _conv_bn(256, 128, stride=2)  # (B, 128, S/32, S/32)
        side = INPUT_SIZE // 32
        self.head = nn.Sequential(nn.Linear(128 * side * side + 3 + 2 * NUM_KEYPOINTS, 256), nn.ReLU(inplace=True),
                                  nn.Linear(256, 3 * NUM_KEYPOINTS + 1))
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, image: torch.Tensor, crop_ray: torch.Tensor) -> dict[str, torch.Tensor]:
        if image.dim() != 4 or tuple(image.shape[1:]) != (3, INPUT_SIZE, INPUT_SIZE):
            raise DdfhoError(f"keypoint net input has shape {tuple(image.shape)}, expected (B, 3, {INPUT_SIZE}, "
                             f"{INPUT_SIZE})")
        x = ((image - self.mean) / self.std).contiguous(memory_format=torch.channels_last)  # faster CPU convolutions
        frozen = not any(p.requires_grad for m in (self.stem, self.layer1, self.layer2) for p in m.parameters())
        with torch.set_grad_enabled(torch.is_grad_enabled() and not frozen):  # a frozen trunk needs no graph
            f1 = self.layer1(self.stem(x))
            f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        d = self.up2(self.up1(f3) + self.lat2(f2)) + self.lat1(f1)
        heat = self.heat(d)  # (B, 21, S/4, S/4)
        uv = soft_argmax(heat)
        g = torch.cat([self.reduce(f3).flatten(1), crop_ray, uv.detach().flatten(1) - 0.5], 1)
        out = self.head(g)
        b = image.shape[0]
        xyz = out[:, :-1].view(b, NUM_KEYPOINTS, 3) * XYZ_UNIT
        xyz = xyz - xyz[:, :1]  # the wrist is the origin by construction
        return {"uv": uv, "heatmaps": heat, "xyz": xyz, "presence": out[:, -1]}


def soft_argmax(heat: torch.Tensor) -> torch.Tensor:
    """(B, J, H, W) logits -> (B, J, 2) expected (x, y) of the softmax, in [0, 1] of the
    map's extent (cell centres at (i + 0.5) / W)."""
    b, j, h, w = heat.shape
    p = heat.flatten(2).softmax(-1).view(b, j, h, w)
    xs = (torch.arange(w, dtype=heat.dtype, device=heat.device) + 0.5) / w
    ys = (torch.arange(h, dtype=heat.dtype, device=heat.device) + 0.5) / h
    return torch.stack([(p.sum(2) * xs).sum(-1), (p.sum(3) * ys).sum(-1)], -1)


def crop_grid(centre: torch.Tensor, side: torch.Tensor, size: int, image_hw: tuple[int, int],
              rotation: torch.Tensor | None = None, pivot: torch.Tensor | None = None) -> torch.Tensor:
    """``grid_sample`` grid (B, size, size, 2) (``align_corners=False``) of square crops.

    centre (B, 2): crop centres, photo pixels (pixel centres at integers); side (B,):
    crop sides, pixels.  Optional rotation (B,) radians: the photo is first rotated by
    this angle about ``pivot`` (B, 2) pixels (the principal point), i.e. the crop is
    taken from the rotated photo.  Pixels outside the photo read as zero (black).
    """
    dev, dt = centre.device, centre.dtype
    t = (torch.arange(size, device=dev, dtype=dt) + 0.5) / size - 0.5  # (size,) crop-normalised offsets
    gx = centre[:, 0, None, None] + t[None, None, :] * side[:, None, None]
    gy = centre[:, 1, None, None] + t[None, :, None] * side[:, None, None]
    gx, gy = torch.broadcast_tensors(gx, gy)
    if rotation is not None:  # photo pixel = pivot + R(-angle) (rotated pixel - pivot)
        c, s = torch.cos(rotation)[:, None, None], torch.sin(rotation)[:, None, None]
        dx, dy = gx - pivot[:, 0, None, None], gy - pivot[:, 1, None, None]
        gx, gy = pivot[:, 0, None, None] + c * dx + s * dy, pivot[:, 1, None, None] - s * dx + c * dy
    h, w = image_hw
    return torch.stack([(2 * gx + 1) / w - 1, (2 * gy + 1) / h - 1], -1)


def crop_ray(centre: np.ndarray, side: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(B, 3) network input for crops (centre (B, 2) and side (B,) in pixels) of a photo with K."""
    K = np.asarray(K, dtype=np.float64)
    return np.stack([(centre[:, 0] - K[0, 2]) / K[0, 0], (centre[:, 1] - K[1, 2]) / K[1, 1], side / K[0, 0]],
                    1).astype(np.float32)


def uv_to_pixels(uv: np.ndarray, centre: np.ndarray, side: float) -> np.ndarray:
    """(21, 2) crop-normalised keypoints -> photo pixels for a crop at ``centre`` (2,) of ``side`` px."""
    return centre + (uv - 0.5) * side


def read_weights(path=None) -> dict:
    """The weights file's contents, checked; one-line errors naming the fix."""
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    if not path.is_file():
        raise DdfhoError(f"hand keypoint weights not found: {path}; {RETRAIN_HINT}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a damaged file
        raise DdfhoError(f"hand keypoint weights {path} cannot be read ({type(exc).__name__}); {RETRAIN_HINT}") from None
    if not isinstance(data, dict) or data.get("format") != WEIGHTS_FORMAT or "model" not in data:
        raise DdfhoError(f"{path} is not a ddfho hand keypoint weights file; {RETRAIN_HINT}")
    if data.get("version") != WEIGHTS_VERSION:
        raise DdfhoError(f"hand keypoint weights {path} have version {data.get('version')}, this ddfho reads "
                         f"{WEIGHTS_VERSION}; {RETRAIN_HINT}")
    return data


def load_net(path=None) -> KeypointNet:
    """A :class:`KeypointNet` in eval mode with the weights of ``path`` (default: the shipped ones)."""
    data = read_weights(path)
    net = KeypointNet()
    state = {k: v.float() if v.is_floating_point() else v for k, v in data["model"].items()}
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise DdfhoError(f"hand keypoint weights {path or DEFAULT_WEIGHTS} do not fit this network "
                         f"({first[1].strip() if len(first) > 1 else first[0]}); {RETRAIN_HINT}") from None
    return net.eval()


@functools.lru_cache(maxsize=2)
def _cached_net(path: str) -> KeypointNet:
    return load_net(path)


@dataclass
class NetHand:
    """The network's hand in a photo.

    keypoints_2d (21, 2): photo pixels; keypoints_3d (21, 3): wrist-relative, camera axes,
    metres; score: presence probability in [0, 1]; side: "right" | "left";
    crop: the last pass's crop (x0, y0, x1, y1), photo pixels.
    """

    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    score: float
    side: str
    crop: tuple[float, float, float, float]


class KeypointPredictor:
    """The network on a photo: ``predict(image, K, side="right", start=None) -> NetHand``."""

    def __init__(self, weights=None):
        self.weights = str(weights or DEFAULT_WEIGHTS)
        self.net = _cached_net(self.weights)

    @torch.no_grad()
    def _pass(self, photo: torch.Tensor, K: np.ndarray, centre: np.ndarray, side: float):
        c = torch.tensor(centre, dtype=torch.float32)[None]
        grid = crop_grid(c, torch.tensor([side], dtype=torch.float32), INPUT_SIZE, tuple(photo.shape[-2:]))
        crop = F.grid_sample(photo, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        ray = torch.from_numpy(crop_ray(centre[None], np.array([side]), K))
        out = self.net(crop, ray)
        return (uv_to_pixels(out["uv"][0].double().numpy(), centre, side), out["xyz"][0].double().numpy(),
                float(torch.sigmoid(out["presence"][0])))

    def predict(self, image: np.ndarray, K: np.ndarray, side: str = "right", start=None) -> NetHand:
        """The hand in an (H, W, 3) uint8 photo with intrinsics K (3, 3).

        side: "left" runs the network on the mirrored photo (it knows right hands) and
        mirrors the keypoints back.  start: optional (x0, y0, x1, y1) box around the hand
        (pixels) for the first pass instead of the whole photo.
        """
        K = np.asarray(K, dtype=np.float64)
        h, w = image.shape[:2]
        if side == "left":  # mirror about the principal point's column so K still holds
            image, K = _mirror(image, K)
            start = None if start is None else (2 * K[0, 2] - start[2], start[1], 2 * K[0, 2] - start[0], start[3])
        photo = torch.from_numpy(np.array(image[..., :3], dtype=np.float32)).permute(2, 0, 1)[None] / 255.0
        if start is None:
            centre, length = np.array([(w - 1) / 2, (h - 1) / 2]), float(max(h, w))
        else:
            x0, y0, x1, y1 = start
            centre, length = np.array([(x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5]), CROP_FACTOR * max(x1 - x0, y1 - y0)
        uv, xyz, score = self._pass(photo, K, centre, length)
        for _ in range(REFINE_PASSES):
            lo, hi = uv.min(0), uv.max(0)
            centre, length = (lo + hi) / 2, CROP_FACTOR * float((hi - lo).max())
            uv, xyz, score = self._pass(photo, K, centre, max(length, 8.0))
        box = (float(centre[0] + 0.5 - length / 2), float(centre[1] + 0.5 - length / 2),
               float(centre[0] + 0.5 + length / 2), float(centre[1] + 0.5 + length / 2))
        if side == "left":
            uv = np.stack([2 * K[0, 2] - uv[:, 0], uv[:, 1]], 1)
            xyz = xyz * np.array([-1.0, 1.0, 1.0])
            box = (2 * K[0, 2] - box[2], box[1], 2 * K[0, 2] - box[0], box[3])
        return NetHand(uv, xyz, score, side, box)


def _mirror(image: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The photo reflected about the column u = cx (pixels beyond the photo black), same K."""
    h, w = image.shape[:2]
    cols = np.rint(2 * K[0, 2] - np.arange(w)).astype(int)
    ok = (cols >= 0) & (cols < w)
    out = np.zeros_like(image)
    out[:, ok] = image[:, cols[ok]]
    return out, K
