"""Checkpoints: model, optimiser, step, RNG states and the run's config, in one file.

Written atomically (a crash never leaves a half-written checkpoint) and loaded with
``torch.load(weights_only=True)``: a checkpoint holds only tensors and plain Python
values, never code.  A checkpoint alone rebuilds its model (:func:`load_model`).
"""

from __future__ import annotations

import os
import random
from pathlib import Path

import numpy as np
import torch

from ddfho import __version__
from ddfho.config import Config
from ddfho.errors import DdfhoError
from ddfho.io_utils import atomic_path

CHECKPOINT_FORMAT = "ddfho-checkpoint"
CHECKPOINT_VERSION = 1


def rng_state() -> dict:
    """Python, numpy and torch RNG states as checkpoint-safe values."""
    np_state = np.random.get_state()
    state = {
        "python": random.getstate(),
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: str | Path, *, model: torch.nn.Module, cfg: Config, step: int, epoch: int,
                    optimizer: torch.optim.Optimizer | None = None, scaler=None, extra: dict | None = None) -> Path:
    """Write a checkpoint atomically; ``model`` may be wrapped in DDP."""
    net = model.module if hasattr(model, "module") else model
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "ddfho_version": __version__,
        "config": cfg.to_dict(),
        "model": net.state_dict(),
        "step": int(step),
        "epoch": int(epoch),
        "rng": rng_state(),
        "extra": extra or {},
    }
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
    if scaler is not None:
        payload["scaler"] = scaler.state_dict()
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """The checkpoint's contents, checked; clear errors for missing, damaged or foreign files."""
    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"checkpoint not found: {path}; train one with `ddfho train` or pass another --checkpoint")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure to unpickle means a damaged or foreign file
        raise DdfhoError(f"checkpoint {path} is damaged or not a ddfho checkpoint ({type(exc).__name__}); "
                         "use another checkpoint (runs keep last.pt and best.pt)") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise DdfhoError(f"{path} is not a ddfho checkpoint (no '{CHECKPOINT_FORMAT}' marker)")
    if data.get("version") != CHECKPOINT_VERSION:
        raise DdfhoError(f"{path} has checkpoint version {data.get('version')}; this ddfho reads version "
                         f"{CHECKPOINT_VERSION}")
    return data


def config_of(data: dict, path: str | Path = "checkpoint") -> Config:
    return Config.from_dict(data["config"], source=f"config stored in {path}")


def load_weights(model: torch.nn.Module, data: dict, path: str | Path = "checkpoint") -> None:
    """Load ``data['model']`` into ``model``, with a clear error when they do not fit."""
    net = model.module if hasattr(model, "module") else model
    try:
        net.load_state_dict(data["model"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[0][:200]
        raise DdfhoError(f"checkpoint {path} does not fit this model ({first}); it was trained with another "
                         "config: rebuild the model from the checkpoint (ddfho.checkpoint.load_model)") from None


def load_model(path: str | Path, map_location="cpu") -> tuple[torch.nn.Module, Config]:
    """Rebuild the model stored in a checkpoint, in eval mode.

    The model's ``visibility_thresholds`` attribute holds the calibrated visibility
    threshold per quality level stored in the checkpoint (``{}`` if none;
    :mod:`ddfho.calibration`), which reconstruction uses."""
    from ddfho.calibration import thresholds_of
    from ddfho.model.factory import build_model

    data = read_checkpoint(path, map_location)
    cfg = config_of(data, path)
    model = build_model(cfg)
    load_weights(model, data, path)
    model.eval()
    model.visibility_thresholds = thresholds_of(data.get("extra"))
    return model, cfg


def _shown_path(path: str | Path) -> str:
    """``path`` relative to the working directory when it lies below it (so a shipped
    model does not carry the exporting machine's absolute paths), else as given."""
    rel = os.path.relpath(Path(path).resolve())
    return str(path) if rel.startswith("..") else rel


def samples_seen(data: dict) -> int:
    """Training samples a checkpoint's model has seen: what its export recorded, else its
    run's steps x batch size plus what the model it was warm-started from had seen
    (``extra["init_samples_seen"]``, kept by ``ddfho train --init`` across resumes and
    copied by :func:`export_model`)."""
    extra = data.get("extra") or {}
    exported = extra.get("exported") or {}
    if "samples_seen" in exported:
        return int(exported["samples_seen"])
    batch = int(data["config"]["train"]["batch_size"])
    return int(data["step"]) * batch + int(extra.get("init_samples_seen", 0))


def export_model(src: str | Path, dst: str | Path, half: bool = True, info: dict | None = None) -> Path:
    """Write a checkpoint's model alone, for shipping: no optimiser or RNG state and no
    weight average (``extra["ema"]``; export a :func:`weight_average_checkpoint` to ship
    that), floating-point weights in float16 when ``half`` (about half the size; they are
    cast back to float32 on load), and ``info`` (how it was trained) kept in
    ``extra["exported"]`` together with the step, epoch and source file.  Atomic."""
    data = read_checkpoint(src)
    weights = {k: (v.half() if half and v.is_floating_point() else v) for k, v in data["model"].items()}
    exported = {"source": _shown_path(src), "step": int(data["step"]), "epoch": int(data["epoch"]),
                "dtype": "float16" if half else "float32", **(info or {})}
    payload = {key: data[key] for key in ("format", "version", "ddfho_version", "config", "step", "epoch")}
    extra = {k: v for k, v in (data.get("extra") or {}).items() if k != "ema"}  # a second model: 2x the size
    payload.update(model=weights, extra={**extra, "exported": exported})
    dst = Path(dst)
    with atomic_path(dst) as tmp:
        torch.save(payload, tmp)
    return dst


def weight_average_checkpoint(src: str | Path, dst: str | Path) -> Path | None:
    """Write ``src`` (a training checkpoint) with its weight average (``extra["ema"]``) as its
    model and no optimiser state to ``dst`` (atomic); None when ``src`` keeps no average."""
    data = read_checkpoint(src)
    if "ema" not in data.get("extra", {}):
        return None
    data["model"] = data["extra"].pop("ema")["weights"]
    data["extra"]["weights"] = "ema"
    data.pop("optimizer", None)
    dst = Path(dst)
    with atomic_path(dst) as tmp:
        torch.save(data, tmp)
    return dst
