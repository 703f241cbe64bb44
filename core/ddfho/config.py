"""One configuration object per run (model, loss, data, training), loaded from YAML
and saved inside every checkpoint, so a checkpoint alone rebuilds its model.

``configs/test.yaml`` (seconds), ``configs/cpu.yaml`` (trainable on 2 cores) and
``configs/paper.yaml`` (the paper's settings) are instances of :class:`Config`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from ddfho.errors import DdfhoError


@dataclass
class ModelConfig:
    """The network.  ``kind`` "ddf" is DDF-HO; "sdf" the IHOI-style SDF baseline."""

    kind: str = "ddf"
    encoder: str = "resnet34"  # torchvision resnet18 | resnet34 (random init)
    encoder_weights: str | None = None  # optional local .pth of torchvision weights, never downloaded
    pyramid_levels: int = 5  # feature maps used (stem + 4 stages)
    feature_dim: int = 256  # channels after the per-level 1x1 projection, summed over levels
    pe_freqs_origin: int = 10  # NeRF positional encoding frequencies for P
    pe_freqs_dir: int = 4  # ... and for theta
    mlp_width: int = 512
    mlp_depth: int = 8
    vis_head_layer: int = 3  # visibility head after this layer (1-based)
    skip_layer: int = 4  # the encoded ray is concatenated again into this layer
    rfa: bool = True  # 2-D ray-based feature aggregation (else the patch at p only)
    rfa_points: int = 8  # K_l points along the 2-D ray
    rfa_heads: int = 2
    rfa_length: float = 1.0  # length of the 3-D ray segment projected (normalised units)
    rfa_segment: str = "fixed"  # the 3-D segment RFA projects: fixed (P..P+rfa_length theta) | chord (in the domain ball, clipped to the crop)
    global_hand: bool = True  # the ray in the 16 joint frames (F3D^G)
    ihf: bool = True  # intersection-aware local hand feature (F3D^L)
    ihf_joints: int = 8  # K_3D
    sdf_points_per_object: int = 8192  # SDF baseline: query points per object and step


@dataclass
class LossConfig:
    lambda_dist: float = 5.0
    lambda_sym: float = 0.5
    symmetry: bool = True  # symmetry loss on mirrored ray pairs (objects that are symmetric)


@dataclass
class DataConfig:
    image_size: int = 224  # square crop fed to the encoder
    crop_scale: float = 2.0  # crop side = scale x the larger side of the hand's box (the object is not used)
    crop_jitter: float = 0.1  # random shift/scale of the crop (fraction of its side), training only
    color_jitter: float = 0.2  # brightness/contrast/saturation jitter, training only
    rays_per_object: int = 20000  # rays drawn per sample and step
    # Shares of the stored ray kinds in those rays, kind name -> share (docs/ddf-rays.md), e.g.
    # {uniform: 0.05, ..., near_miss: 0.2, test_like: 0.2}; None: the original kinds (a)-(d) as stored.
    ray_mix: dict | None = None
    sym_pairs_per_object: int = 1024
    # Training only: Gaussian noise (radians) on the input hand pose (global rotation and the
    # 45 articulation angles), drawn afresh every epoch; the ground truth stays the true
    # object, moved into the noisy hand's frame (docs/training.md, "Pose noise"). 0: none.
    pose_noise: float = 0.0


@dataclass
class TrainConfig:
    batch_size: int = 8
    lr: float = 1e-4
    epochs: int = 100
    max_steps: int | None = None  # stop early (tests, quick runs)
    weight_decay: float = 0.0
    checkpoint_every: int = 1000  # steps
    validate_every: int = 1000  # steps
    val_samples: int = 64  # validation samples per evaluation (0: no validation)
    num_workers: int = 2
    amp: bool = True  # mixed precision on GPU (ignored on CPU)
    seed: int = 0
    grad_clip: float | None = 1.0
    lr_schedule: str = "constant"  # constant | cosine | linear (decay to lr * lr_final over the run's planned steps)
    warmup_steps: int = 0  # linear warm-up from lr / warmup_steps to lr
    lr_final: float = 0.0  # the decayed schedules end at lr * lr_final
    ema_decay: float = 0.0  # exponential moving average of the weights (e.g. 0.999); 0: none
    compile: bool = False  # torch.compile the DDF model's per-ray geometry (same values; ddfho.model.compiled)


@dataclass
class Config:
    name: str = "ddfho"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> Config:
        if not isinstance(d, dict):
            raise DdfhoError(f"{source} must be a mapping with sections model, loss, data, train")
        sections = {"model": ModelConfig, "loss": LossConfig, "data": DataConfig, "train": TrainConfig}
        unknown = set(d) - set(sections) - {"name"}
        if unknown:
            raise DdfhoError(f"{source}: unknown sections {sorted(unknown)}; allowed: name, {', '.join(sections)}")
        kwargs = {}
        for key, klass in sections.items():
            values = d.get(key) or {}
            names = {f.name for f in dataclasses.fields(klass)}
            bad = set(values) - names
            if bad:
                raise DdfhoError(f"{source}: unknown {key} options {sorted(bad)}; allowed: {', '.join(sorted(names))}")
            kwargs[key] = klass(**values)
        cfg = cls(name=d.get("name", "ddfho"), **kwargs)
        cfg.validate(source)
        return cfg

    def validate(self, source: str = "config") -> None:
        m = self.model
        if m.kind not in ("ddf", "sdf"):
            raise DdfhoError(f"{source}: model.kind must be 'ddf' or 'sdf', got {m.kind!r}")
        if m.encoder not in ("resnet18", "resnet34"):
            raise DdfhoError(f"{source}: model.encoder must be resnet18 or resnet34, got {m.encoder!r}")
        if not 1 <= m.vis_head_layer < m.mlp_depth or not 1 <= m.skip_layer < m.mlp_depth:
            raise DdfhoError(f"{source}: vis_head_layer and skip_layer must lie in 1..mlp_depth-1")
        t = self.train
        if t.lr_schedule not in ("constant", "cosine", "linear"):
            raise DdfhoError(f"{source}: train.lr_schedule must be constant, cosine or linear, got {t.lr_schedule!r}")
        if t.warmup_steps < 0 or not 0.0 <= t.lr_final <= 1.0 or not 0.0 <= t.ema_decay < 1.0:
            raise DdfhoError(f"{source}: train.warmup_steps must be >= 0, train.lr_final in [0, 1] and "
                             "train.ema_decay in [0, 1)")
        if m.rfa_segment not in ("fixed", "chord"):
            raise DdfhoError(f"{source}: model.rfa_segment must be 'fixed' or 'chord', got {m.rfa_segment!r}")
        if not 1 <= m.ihf_joints <= 16:
            raise DdfhoError(f"{source}: model.ihf_joints (K_3D) must be in 1..16")
        if self.data.ray_mix is not None:
            self._validate_ray_mix(source)
        noise = self.data.pose_noise
        if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0.0 <= noise <= 1.0:
            raise DdfhoError(f"{source}: data.pose_noise must be a number of radians in [0, 1], got {noise!r}")
        if self.data.image_size % 32:
            raise DdfhoError(f"{source}: data.image_size must be a multiple of 32 (ResNet strides)")

    def _validate_ray_mix(self, source: str) -> None:
        from ddfho.ddf.rayset import TRAINING_KIND_NAMES  # numpy only

        mix = self.data.ray_mix
        if not isinstance(mix, dict) or not mix:
            raise DdfhoError(f"{source}: data.ray_mix must map ray kinds to shares (e.g. {{near_miss: 0.2, ...}}), "
                             f"got {mix!r}")
        unknown = sorted(set(mix) - set(TRAINING_KIND_NAMES))
        if unknown:
            raise DdfhoError(f"{source}: data.ray_mix names unknown ray kinds {unknown}; "
                             f"use {', '.join(TRAINING_KIND_NAMES)}")
        bad = {k: v for k, v in mix.items() if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0}
        if bad or sum(mix.values()) <= 0:
            raise DdfhoError(f"{source}: data.ray_mix shares must be numbers >= 0 with a positive sum, got {mix}")
        self.data.ray_mix = {k: float(v) for k, v in mix.items()}


def _override_value(text: str):
    """A command-line value as YAML, with "1e-4" read as a number (YAML 1.1 wants "1.0e-4")."""
    import yaml

    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    return value


def load_config(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The config in a YAML file, with ``overrides`` such as ``"model.kind=sdf"`` or
    ``"train.lr=1e-4"`` applied on top (values are parsed as YAML)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"config file not found: {path}; see configs/ for examples")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise DdfhoError(f"{path} is not valid YAML ({exc})") from None
    for item in overrides:
        key, sep, value = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not (sep and dot and section and name):
            raise DdfhoError(f"override '{item}' must look like section.option=value (e.g. model.kind=sdf)")
        if not isinstance(data.get(section, {}), dict):
            raise DdfhoError(f"{path}: section '{section}' is not a mapping")
        data.setdefault(section, {})[name] = _override_value(value)
    source = str(path) + (f" with {', '.join(overrides)}" if overrides else "")
    return Config.from_dict(data, source=source)
