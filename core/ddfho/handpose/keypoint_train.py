"""Training of :class:`~ddfho.handpose.keypoint_net.KeypointNet` on our renders
(``ddfho hand train-keypoints``): resumable, checkpointed, on the finished samples of a
growing dataset folder.

Each epoch re-scans ``DATA/samples`` for finished samples (``meta.json`` and ``rays.npz``
present) whose ``meta.json`` "split" is the training split, so a dataset still being
rendered is picked up as it grows.  A batch is made on the fly from the photos kept in
memory (uint8, 196 KB each at 256 px):

- **positives**: the photo rotated about the principal point (exact: an
  in-plane rotation of the image about the principal point is a rotation of the camera
  about its optical axis, so the 3-D targets rotate about z by the same angle; needs
  fx = fy) by up to ±20°, then a square crop of 1.6-2.5 (70 %) or 1.25-3.6 times the
  keypoints' extent (the refining passes crop at 2, the whole photo is 1.3-3.4 times
  the hand on our renders), shifted so every keypoint stays inside, resized to 128 px; colour jitter (brightness, contrast,
  saturation, per-channel gain), noise and blur.  No horizontal flip: the network knows
  right hands only (a left hand is run mirrored);
- **negatives** (15 %): crops of the photos that miss the hand, uniform noise, smooth
  random colour fields: presence target 0, no keypoint loss.

The trunk's stem and stages 1-2 keep the shipped DDF encoder's weights (frozen,
:data:`FROZEN`); stage 3, the decoder and the heads train (AdamW).

Loss (positives): L1 of the soft-argmax keypoints (in 128-px crop pixels) + 0.5 x the
heatmaps' cross-entropy against a Gaussian (sigma one cell) + L1 of the root-relative
3-D keypoints (centimetres); all crops: presence binary cross-entropy.

``RUN/last.pt`` (model, optimiser, step, RNG, samples seen) is written atomically every
``--checkpoint-every`` steps and at the end; a rerun resumes from it.  ``RUN/best.pt``
keeps the weights with the lowest validation 2-D error (first 48 "val" samples, the
detector's own passes); ``RUN/log.jsonl`` gets one line per log interval and validation.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ddfho.errors import DdfhoError
from ddfho.handpose.keypoint_net import (INPUT_SIZE, WEIGHTS_FORMAT, WEIGHTS_VERSION, KeypointNet, crop_grid,
                                         crop_ray)
from ddfho.io_utils import atomic_path
from ddfho.stop_signals import StopRequest

NEG_SHARE = 0.15
ROTATION = math.radians(20)
SCALE_RANGE = (1.25, 3.6)
#: Share of crops drawn near the refining passes' scale (:data:`~ddfho.handpose.keypoint_net.CROP_FACTOR`).
REFINE_SCALE_SHARE, REFINE_SCALE_RANGE = 0.7, (1.6, 2.5)
VAL_SAMPLES = 48
RUN_FORMAT = "ddfho-hand-keypoints-run"


def finished_samples(data: Path, split: str, known: dict) -> list[str]:
    """Names of finished samples of ``split`` under ``data/samples`` (``known`` caches splits)."""
    root = data / "samples"
    if not root.is_dir():
        raise DdfhoError(f"{data} has no samples/ folder; pass a folder written by `ddfho synth`")
    names = []
    for d in sorted(root.iterdir()):
        if d.name.startswith("."):  # a sample being written (renamed into place when finished)
            continue
        if d.name not in known:
            if not ((d / "meta.json").is_file() and (d / "rays.npz").is_file()):
                continue
            try:
                known[d.name] = json.loads((d / "meta.json").read_text())["split"]
            except (OSError, ValueError, KeyError):
                continue
        if known[d.name] == split:
            names.append(d.name)
    return names


class SampleCache:
    """Photos and targets of samples, loaded once: name -> (image (3, H, W) uint8 tensor,
    keypoints_2d (21, 2) px, keypoints_3d (21, 3) m camera frame, K (3, 3))."""

    def __init__(self, data: Path):
        self.data, self.items = data, {}

    def get(self, name: str):
        if name not in self.items:
            from ddfho.data.transforms import load_rgb

            d = self.data / "samples" / name
            meta = json.loads((d / "meta.json").read_text())
            if meta["hand"].get("side", "right") != "right":
                raise DdfhoError(f"sample {name} has a left hand; the keypoint net trains on right hands")
            img = torch.from_numpy(np.ascontiguousarray(load_rgb(d / "rgb.png"))).permute(2, 0, 1).contiguous()
            self.items[name] = (img, np.asarray(meta["hand"]["keypoints_2d"], np.float64),
                                np.asarray(meta["hand"]["keypoints_3d"], np.float64),
                                np.asarray(meta["camera"]["K"], np.float64))
        return self.items[name]


def _colour(x: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Per-crop colour jitter, noise and blur of (B, 3, S, S) in [0, 1]."""
    b = x.shape[0]
    u = lambda lo, hi, *shape: torch.from_numpy(rng.uniform(lo, hi, (b, *shape)).astype(np.float32))  # noqa: E731
    x = x * u(0.7, 1.3, 1, 1, 1)
    mean = x.mean((1, 2, 3), keepdim=True)
    x = (x - mean) * u(0.7, 1.3, 1, 1, 1) + mean
    grey = x.mean(1, keepdim=True)
    x = (x - grey) * u(0.6, 1.4, 1, 1, 1) + grey
    x = x * u(0.9, 1.1, 3, 1, 1)
    blur = torch.from_numpy(rng.random(b) < 0.2)
    if blur.any():
        x[blur] = F.avg_pool2d(x[blur], 3, 1, 1, count_include_pad=False)
    # the noise comes from the run's own generator (saved in last.pt), so a resume repeats it
    x = x + torch.from_numpy(rng.standard_normal(x.shape, dtype=np.float32)) * u(0.0, 0.03, 1, 1, 1)
    return x.clamp(0, 1)


def _negative(rng: np.random.Generator, cache: SampleCache, names: list[str]) -> torch.Tensor:
    """(3, S, S) in [0, 1]: a crop missing the hand, noise, or a smooth colour field."""
    kind = rng.integers(3)
    if kind == 0:
        img, kp2, _, _ = cache.get(names[rng.integers(len(names))])
        h, w = img.shape[1:]
        lo, hi = kp2.min(0), kp2.max(0)
        pad = 0.1 * float((hi - lo).max())
        for _ in range(20):
            side = rng.uniform(32, 110)
            c = rng.uniform(side / 2, [w - side / 2, h - side / 2])
            if (c[0] + side / 2 < lo[0] - pad or c[0] - side / 2 > hi[0] + pad
                    or c[1] + side / 2 < lo[1] - pad or c[1] - side / 2 > hi[1] + pad):
                grid = crop_grid(torch.tensor(c[None], dtype=torch.float32), torch.tensor([side], dtype=torch.float32),
                                 INPUT_SIZE, (h, w))
                return F.grid_sample(img[None].float() / 255, grid, align_corners=False)[0]
    if kind == 1:
        return torch.from_numpy(rng.uniform(0, 1, (3, INPUT_SIZE, INPUT_SIZE)).astype(np.float32))
    cells = int(rng.integers(2, 9))
    field = torch.from_numpy(rng.uniform(0, 1, (1, 3, cells, cells)).astype(np.float32))
    return F.interpolate(field, size=(INPUT_SIZE, INPUT_SIZE), mode="bicubic", align_corners=False)[0].clamp(0, 1)


def make_batch(rng: np.random.Generator, cache: SampleCache, names: list[str], batch: int):
    """One training batch: image (B, 3, S, S), crop_ray (B, 3), uv (B, 21, 2) in [0, 1],
    xyz (B, 21, 3) root-relative metres, positive (B,) bool."""
    n_neg = int(rng.binomial(batch, NEG_SHARE))
    pos = batch - n_neg
    imgs, rays, uvs, xyzs = [], [], [], []
    for _ in range(pos):
        img, kp2, kp3, K = cache.get(names[rng.integers(len(names))])
        h, w = img.shape[1:]
        pivot = K[:2, 2]
        ang = rng.uniform(-ROTATION, ROTATION)
        c, s = math.cos(ang), math.sin(ang)
        rot2 = np.array([[c, -s], [s, c]])
        q = (kp2 - pivot) @ rot2.T + pivot  # keypoints in the rotated photo
        lo, hi = q.min(0), q.max(0)
        extent = float((hi - lo).max())
        scales = REFINE_SCALE_RANGE if rng.random() < REFINE_SCALE_SHARE else SCALE_RANGE
        side = extent * math.exp(rng.uniform(*np.log(scales)))
        slack = np.maximum(side - (hi - lo), 0) / 2
        centre = (lo + hi) / 2 + rng.uniform(-1, 1, 2) * slack * 0.9
        grid = crop_grid(torch.tensor(centre[None], dtype=torch.float32), torch.tensor([side], dtype=torch.float32),
                         INPUT_SIZE, (h, w), rotation=torch.tensor([ang], dtype=torch.float32),
                         pivot=torch.tensor(pivot[None], dtype=torch.float32))
        imgs.append(F.grid_sample(img[None].float() / 255, grid, align_corners=False)[0])
        rays.append(crop_ray(centre[None], np.array([side]), K)[0])
        uvs.append((q - centre) / side + 0.5)
        rel = kp3 - kp3[0]
        xyzs.append(np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], 1))
    for _ in range(n_neg):
        imgs.append(_negative(rng, cache, names))
        rays.append(np.array([rng.normal(0, 0.2), rng.normal(0, 0.2), rng.uniform(0.1, 0.6)], np.float32))
        uvs.append(np.full((21, 2), 0.5))
        xyzs.append(np.zeros((21, 3)))
    image = _colour(torch.stack(imgs), rng)
    positive = torch.zeros(batch, dtype=torch.bool)
    positive[:pos] = True
    return (image, torch.from_numpy(np.stack(rays)).float(), torch.from_numpy(np.stack(uvs)).float(),
            torch.from_numpy(np.stack(xyzs)).float(), positive)


def loss_terms(out: dict, uv: torch.Tensor, xyz: torch.Tensor, positive: torch.Tensor) -> dict[str, torch.Tensor]:
    """The loss terms (see the module docstring); ``total`` is their sum."""
    p = positive
    terms = {"presence": F.binary_cross_entropy_with_logits(out["presence"], p.float())}
    if p.any():
        terms["uv_px"] = (out["uv"][p] - uv[p]).abs().mean() * INPUT_SIZE
        heat = out["heatmaps"][p]
        hh, ww = heat.shape[-2:]
        xs = torch.arange(ww, dtype=heat.dtype) + 0.5
        ys = torch.arange(hh, dtype=heat.dtype) + 0.5
        tx, ty = uv[p][..., 0:1] * ww, uv[p][..., 1:2] * hh
        g = torch.exp(-0.5 * ((xs - tx)[..., None, :] ** 2 + (ys - ty)[..., :, None] ** 2))  # (P, 21, H, W)
        g = g.flatten(2) / g.flatten(2).sum(-1, keepdim=True).clamp_min(1e-8)
        terms["heat"] = 0.5 * -(g * heat.flatten(2).log_softmax(-1)).sum(-1).mean()
        terms["xyz_cm"] = (out["xyz"][p] - xyz[p]).abs().mean() * 100
    terms["total"] = sum(terms.values())
    return terms


FROZEN = ("stem", "layer1", "layer2")


def frozen_parameters(net: KeypointNet) -> list[torch.nn.Parameter]:
    """The stem and stages 1-2 (initialised from the DDF encoder, :data:`FROZEN`) are not
    trained: on the shared 2-core machine their backward was half of a step."""
    return [p for name in FROZEN for p in getattr(net, name).parameters()]


def set_train(net: KeypointNet) -> None:
    """Training mode, with the frozen modules keeping their batch-norm statistics."""
    net.train()
    for name in FROZEN:
        getattr(net, name).eval()


def init_from_ddf(net: KeypointNet, path: Path) -> int:
    """Copy the shipped DDF model's ResNet-18 encoder (stem, stages 1-3) into ``net``;
    returns the number of tensors copied."""
    from ddfho.checkpoint import read_checkpoint

    state = read_checkpoint(path)["model"]
    own = net.state_dict()
    mapping = {"encoder.stem.0.": "stem.0.", "encoder.stem.1.": "stem.1.", "encoder.stages.0.": "layer1.",
               "encoder.stages.1.": "layer2.", "encoder.stages.2.": "layer3."}
    new = {}
    for k, v in state.items():
        for a, b in mapping.items():
            if k.startswith(a) and b + k[len(a):] in own and own[b + k[len(a):]].shape == v.shape:
                new[b + k[len(a):]] = v.to(own[b + k[len(a):]].dtype)
    net.load_state_dict(new, strict=False)
    return len(new)


@torch.no_grad()
def validate(net: KeypointNet, cache: SampleCache, names: list[str]) -> dict:
    """The detector's passes (:class:`~ddfho.handpose.keypoint_net.KeypointPredictor`) on
    val samples: mean 2-D error (px), root-relative 3-D error of the raw net (mm), presence."""
    from ddfho.handpose.keypoint_net import KeypointPredictor

    pred = KeypointPredictor.__new__(KeypointPredictor)
    pred.net = net
    was = net.training
    net.eval()
    e2, e3, pr = [], [], []
    for name in names:
        img, kp2, kp3, K = cache.get(name)
        hand = pred.predict(img.permute(1, 2, 0).numpy(), K)
        e2.append(float(np.linalg.norm(hand.keypoints_2d - kp2, axis=1).mean()))
        e3.append(1e3 * float(np.linalg.norm(hand.keypoints_3d - (kp3 - kp3[0]), axis=1).mean()))
        pr.append(hand.score)
    if was:
        set_train(net)
    return {"val_samples": len(names), "val_2d_px": float(np.mean(e2)), "val_2d_px_median": float(np.median(e2)),
            "val_3d_mm": float(np.mean(e3)), "val_presence_min": float(np.min(pr))}


def _save(path: Path, payload: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def train(data, run, *args, threads: int = 2, **kwargs) -> dict:
    """:func:`_train` with torch's thread count set to ``threads`` for the run and restored after
    (the caller's process, e.g. a test session, keeps its own setting), stopping cleanly on
    SIGTERM/SIGINT.

    Returns:
        ``checkpoint`` (Path of RUN/last.pt), ``steps`` done in all, ``stopped_by`` (the
        signal's name when a signal stopped the run before its end, else None).
    """
    before = torch.get_num_threads()
    torch.set_num_threads(max(1, int(threads)))
    try:
        with StopRequest("stopping after this step and writing last.pt") as stop:
            return _train(data, run, *args, stop=stop, **kwargs)
    finally:
        torch.set_num_threads(before)


def _train(data, run, steps: int = 20000, batch: int = 32, lr: float = 1e-3,
           init: str | Path | None = "default", checkpoint_every: int = 200, val_every: int = 1000, seed: int = 0,
           log_every: int = 50, progress: bool = True, minutes: float | None = None,
           stop: StopRequest | None = None) -> dict:
    """Train (or resume) the keypoint net on the "train" samples of ``data`` (returns as :func:`train`).

    ``stop``: when its signal is set (SIGTERM, Ctrl-C) the run writes last.pt at the step
    in progress and returns; a rerun resumes there.

    init: "default" (the trunk from the shipped DDF model's encoder), None (random), or a
    keypoint weights file to go on from (its samples seen are counted in the export).

    The learning rate warms up over 50 steps, then follows a cosine to 5 % over the run,
    whose progress is ``step / steps`` or, with ``minutes``, the larger of that and the
    share of ``minutes`` of training wall time spent (the run ends at either limit), so a
    run on a busy machine still finishes its schedule on time.
    """
    data, run = Path(data), Path(run)
    run.mkdir(parents=True, exist_ok=True)
    with torch.random.fork_rng(devices=[]):  # a seeded start that leaves the caller's generator alone
        torch.manual_seed(seed)
        net = KeypointNet().to(memory_format=torch.channels_last)
    for p in frozen_parameters(net):
        p.requires_grad_(False)
    opt = torch.optim.AdamW([p for p in net.parameters() if p.requires_grad], lr=lr, weight_decay=1e-4)
    last = run / "last.pt"
    state = {"step": 0, "samples_seen": 0, "best_val_2d_px": float("inf"), "started": time.time(), "wall_s": 0.0}
    rng = np.random.default_rng(seed)
    if last.is_file():
        ck = torch.load(last, map_location="cpu", weights_only=True)
        if ck.get("format") != RUN_FORMAT:
            raise DdfhoError(f"{last} is not a keypoint-net training checkpoint; pass another --out")
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        state.update(ck["state"])
        rng.bit_generator.state = ck["rng"]
        print(f"resumed {last} at step {state['step']}", flush=True)
    elif init == "default":
        from ddfho.default_model import DEFAULT_CHECKPOINT

        print(f"initialised {init_from_ddf(net, Path(DEFAULT_CHECKPOINT))} trunk tensors from {DEFAULT_CHECKPOINT}",
              flush=True)
    elif init is not None:  # keypoint weights (e.g. the shipped ones): go on from them, the schedule afresh
        from ddfho.handpose.keypoint_net import load_net, read_weights

        net.load_state_dict(load_net(init).state_dict())  # checks the file and that its tensors fit
        before = read_weights(init).get("record") or {}
        state["init"] = {"weights": str(init), "samples_seen": int(before.get("samples_seen", 0)),
                         "steps": int(before.get("steps", 0)), "wall_s": float(before.get("wall_s", 0.0))}
        print(f"initialised from the keypoint weights {init} ({state['init']['samples_seen']:,} samples seen)",
              flush=True)
    known: dict = {}
    cache = SampleCache(data)
    set_train(net)
    log = (run / "log.jsonl").open("a")
    if state["step"] == 0 and state.get("init"):
        # the weights started from are the best so far: the export never ships worse ones
        val0 = finished_samples(data, "val", known)[:VAL_SAMPLES]
        if val0:
            row = {"step": 0, **validate(net, cache, val0)}
            log.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)
            state["best_val_2d_px"], state["best"] = row["val_2d_px"], row
            _save(run / "best.pt", {"format": RUN_FORMAT, "model": net.state_dict(), "state": dict(state),
                                    "train_samples": 0})
    t_run = time.time()
    wall0 = state["wall_s"]
    agg: dict[str, float] = {}
    names: list[str] = []
    val_names: list[str] = []
    epoch_left = 0
    def progress_share() -> float:
        share = state["step"] / steps
        return max(share, state["wall_s"] / (60 * minutes)) if minutes else share

    while progress_share() < 1.0:
        if epoch_left <= 0:  # a new epoch: pick up samples rendered since
            names = finished_samples(data, "train", known)
            val_names = finished_samples(data, "val", known)[:VAL_SAMPLES]
            if not names:
                raise DdfhoError(f"{data} has no finished 'train' samples yet; render some with `ddfho synth`")
            epoch_left = max(1, len(names) // batch)
        step = state["step"]
        warm = min(1.0, (step + 1) / 50)
        for g in opt.param_groups:
            g["lr"] = lr * warm * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * progress_share())))
        image, ray, uv, xyz, positive = make_batch(rng, cache, names, batch)
        image = image.contiguous(memory_format=torch.channels_last)
        terms = loss_terms(net(image, ray), uv, xyz, positive)
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        opt.step()
        state["step"] += 1
        state["samples_seen"] += batch
        epoch_left -= 1
        for k, v in terms.items():
            agg[k] = agg.get(k, 0.0) + float(v.detach())
        state["wall_s"] = wall0 + time.time() - t_run
        if state["step"] % log_every == 0:
            row = {"step": state["step"], "train_samples": len(names), "wall_s": round(state["wall_s"], 1),
                   **{k: round(v / log_every, 4) for k, v in agg.items()}}
            agg = {}
            log.write(json.dumps(row) + "\n")
            log.flush()
            if progress:
                print(json.dumps(row), flush=True)
        done = progress_share() >= 1.0
        stopping = stop is not None and stop.signal is not None
        if val_names and (state["step"] % val_every == 0 or done):
            row = {"step": state["step"], **validate(net, cache, val_names)}
            log.write(json.dumps(row) + "\n")
            log.flush()
            print(json.dumps(row), flush=True)
            if row["val_2d_px"] < state["best_val_2d_px"]:
                state["best_val_2d_px"] = row["val_2d_px"]
                state["best"] = row
                _save(run / "best.pt", {"format": RUN_FORMAT, "model": net.state_dict(), "state": dict(state),
                                        "train_samples": len(names)})
        if state["step"] % checkpoint_every == 0 or done or stopping:
            state["train_samples"] = len(names)
            _save(last, {"format": RUN_FORMAT, "model": net.state_dict(), "optimizer": opt.state_dict(),
                         "state": state, "rng": rng.bit_generator.state})
        if stopping:
            break
    log.close()
    return {"checkpoint": last, "steps": state["step"], "stopped_by": stop.signal if stop is not None else None}


def export_weights(run, output, data_command: str = "") -> Path:
    """Write the run's best (else last) weights as float16 with their record to ``output``."""
    run = Path(run)
    src = run / "best.pt" if (run / "best.pt").is_file() else run / "last.pt"
    if not src.is_file():
        raise DdfhoError(f"{run} holds no keypoint-net checkpoint (best.pt / last.pt); train with "
                         "`ddfho hand train-keypoints` first")
    ck = torch.load(src, map_location="cpu", weights_only=True)
    st = ck["state"]
    before = st.get("init") or {}  # a warm start's lineage: its samples and steps count too
    record = {"data_command": data_command, "checkpoint": src.name,
              "steps": int(st["step"]) + before.get("steps", 0),
              "samples_seen": int(st["samples_seen"]) + before.get("samples_seen", 0),
              "train_samples": int(ck.get("train_samples", st.get("train_samples", 0))),
              "wall_s": round(float(st["wall_s"]) + before.get("wall_s", 0.0), 1), "validation": st.get("best", {}),
              **({"init": before["weights"]} if before else {})}
    payload = {"format": WEIGHTS_FORMAT, "version": WEIGHTS_VERSION, "input_size": INPUT_SIZE,
               "model": {k: v.half() if v.is_floating_point() else v for k, v in ck["model"].items()},
               "record": record}
    _save(Path(output), payload)
    return Path(output)
