"""Training: ``ddfho train --config C --data DIR --out RUN [--resume]``.

* One :class:`~ddfho.config.Config` per run, stored in ``RUN/config.yaml`` and in
  every checkpoint.
* Checkpoints ``RUN/checkpoints/last.pt`` (every ``checkpoint_every`` steps and at
  the end) and ``best.pt`` (lowest validation loss), written atomically.
* ``--resume`` continues exactly: the data order and augmentations are a function of
  (seed, epoch, sample), so the resumed run sees the same batches as an
  uninterrupted one; model, optimiser, scaler and RNG states come from the checkpoint.
* ``RUN/metrics.csv`` (one row per logged step) and ``RUN/curves.png``.
* The learning rate follows ``train.lr_schedule`` (constant, or a linear warm-up of
  ``warmup_steps`` then cosine or linear decay to ``lr * lr_final`` at the run's planned
  last step; :func:`lr_factor`), a function of the step alone, so a resumed run picks it up.
* With ``train.ema_decay`` an exponential moving average of the weights
  (:class:`ddfho.model.ema.WeightAverage`) rides along: saved in every checkpoint,
  validated beside the raw weights (rows ``val_ema``); ``best.pt`` holds whichever
  weights scored the lowest validation loss (``extra.weights``: "raw" or "ema").
* SIGTERM or Ctrl-C (one process) stops the run after the step in progress: it writes
  ``last.pt`` at that step and returns, so ``--resume`` loses nothing.
* Multi-process with ``torchrun`` (DDP; gloo on CPU, nccl on GPU); mixed precision
  on GPU when ``train.amp``.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

# OpenMP threads that wait passively at the end of each parallel region: on a machine whose cores
# other work shares, spinning threads stall every op (5x slower steps measured, docs/BENCHMARKS.md).
# Read when torch first loads OpenMP, so it acts only when this module imports torch first (as `ddfho train` does).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.utils.data import DataLoader, Sampler  # noqa: E402

from ddfho.checkpoint import config_of, load_weights, read_checkpoint, save_checkpoint, set_rng_state  # noqa: E402
from ddfho.config import Config  # noqa: E402
from ddfho.errors import DdfhoError  # noqa: E402
from ddfho.io_utils import atomic_path, hold_folder_lock  # noqa: E402
from ddfho.stop_signals import StopRequest, ignore_stop_signals  # noqa: E402

log = logging.getLogger(__name__)

CSV_FIELDS = ("step", "epoch", "split", "loss", "loss_vis", "loss_dist", "loss_sym", "vis_acc", "dist_l1_m",
              "lr", "seconds")


# ----------------------------------------------------------------------------- data order
class EpochSampler(Sampler):
    """A permutation of the dataset fixed by (seed, epoch), this rank's share of it,
    from position ``start`` on (the datasets' augmentations are functions of
    (seed, epoch, sample) via ``set_epoch``)."""

    def __init__(self, n: int, seed: int, epoch: int, rank: int = 0, world: int = 1, start: int = 0):
        self.n, self.seed, self.epoch, self.rank, self.world, self.start = n, seed, epoch, rank, world, start

    def _order(self) -> list[int]:
        perm = np.random.default_rng([self.seed, self.epoch]).permutation(self.n)
        per_rank = math.ceil(self.n / self.world)
        perm = np.resize(perm, per_rank * self.world)  # pad by wrapping so every rank has as many
        return perm[self.rank::self.world].tolist()

    def __iter__(self):
        yield from (int(i) for i in self._order()[self.start:])

    def __len__(self) -> int:
        return max(0, math.ceil(self.n / self.world) - self.start)


# ----------------------------------------------------------------------------- helpers
@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def _setup_distributed(device: torch.device) -> DistInfo:
    if "WORLD_SIZE" not in os.environ or int(os.environ["WORLD_SIZE"]) == 1:
        return DistInfo()
    import torch.distributed as dist

    backend = "nccl" if device.type == "cuda" else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", 0)))


def pick_device(name: str = "auto") -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise DdfhoError(f"device {name} asked for but no CUDA GPU is available; use --device cpu")
    return torch.device(name)


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def compute_loss(model, batch: dict, cfg: Config):
    """Forward + loss for either model kind; returns (total, parts: loss terms and
    ray metrics, as tensors or floats)."""
    from ddfho.data import batch as keys
    from ddfho.model.losses import ddf_loss, sdf_loss

    if cfg.model.kind == "sdf":
        total, parts = sdf_loss(model(batch), batch)
        return total, {f"loss_{k}": v for k, v in parts.items() if k != "total"}
    if cfg.loss.symmetry:
        # one forward (through DDP's wrapper) for the batch rays and the mirrored pairs the loss weighs
        pred, sym = model(batch, pairs=True)
    else:
        pred, sym = model(batch), None
    total, parts = ddf_loss(pred, batch, cfg.loss, sym_pred=sym)
    with torch.no_grad():
        hit = batch[keys.RAYS_HIT] > 0.5
        acc = ((pred["vis_logit"] > 0) == hit).float().mean()
        l1 = ((pred["dist"] - batch[keys.RAYS_DIST]).abs() * hit).sum() / hit.sum().clamp_min(1) * 0.2
    return total, {**{f"loss_{k}": v for k, v in parts.items() if k != "total"}, "vis_acc": acc, "dist_l1_m": l1}


def _float(x) -> float:
    return float(x.detach()) if isinstance(x, torch.Tensor) else float(x)


def _without_budget(cfg: Config) -> dict:
    """The config less train.compile (it changes how, not what, is computed) and less
    train.max_steps when the learning rate is constant: such a resumed run may be given a
    longer (or shorter) budget, since nothing else depends on it. A decaying schedule is
    planned over the budget, so there the budget must stay."""
    d = cfg.to_dict()
    d["train"].pop("compile", None)  # how the same function is run, not what is learned
    if cfg.train.lr_schedule == "constant":
        d["train"] = {k: v for k, v in d["train"].items() if k != "max_steps"}
    return d


def lr_factor(step: int, total: int, schedule: str = "constant", warmup: int = 0, final: float = 0.0) -> float:
    """The learning rate of step ``step`` (0-based: the step about to be taken) as a fraction of ``train.lr``.

    Warm-up: ``(step + 1) / warmup`` for the first ``warmup`` steps; then ``schedule``
    "constant" (1), "cosine" (``final + (1 - final) (1 + cos(pi p)) / 2``) or "linear"
    (``1 - (1 - final) p``), with ``p`` going from 0 after the warm-up to 1 at the last
    step ``total - 1``.
    """
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    if schedule == "constant":
        return 1.0
    p = min(1.0, max(0.0, (step - warmup) / max(1, total - 1 - warmup)))
    if schedule == "cosine":
        return final + (1.0 - final) * 0.5 * (1.0 + math.cos(math.pi * p))
    if schedule == "linear":
        return 1.0 - (1.0 - final) * p
    raise DdfhoError(f"train.lr_schedule must be constant, cosine or linear, got {schedule!r}")


# ----------------------------------------------------------------------------- the run
class Trainer:
    def __init__(self, cfg: Config, data_dir: str | Path, out_dir: str | Path, *, resume: bool = False,
                 device: str = "auto", progress: bool = True, data_kind: str = "auto", hand=None,
                 init: str | Path | None = None):
        self.cfg = cfg
        self.init = init
        self.out = Path(out_dir)
        self.device = pick_device(device)
        self.dist = _setup_distributed(self.device)
        # one-process runs only: the ranks of a distributed run could stop at different steps and hang
        self.stop = StopRequest("stopping after this step and writing last.pt", enabled=self.dist.world == 1)
        if self.device.type == "cuda":
            self.device = torch.device("cuda", self.dist.local_rank)
            torch.cuda.set_device(self.device)
        self.progress = progress and self.dist.main
        self.ckpt_dir = self.out / "checkpoints"
        last = self.ckpt_dir / "last.pt"
        self._lock = hold_folder_lock(self.out, "training run") if self.dist.main else None
        try:
            self._setup(cfg, data_dir, last, resume=resume, data_kind=data_kind, hand=hand)
        except BaseException:
            self.release()
            raise

    def release(self) -> None:
        """Give up the run folder's lock (done by :meth:`run` when it ends)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _setup(self, cfg: Config, data_dir, last: Path, *, resume: bool, data_kind: str, hand) -> None:
        self.resume_data = None
        if resume:
            self.resume_data = read_checkpoint(last)
            stored = config_of(self.resume_data, last)
            if _without_budget(stored) != _without_budget(cfg):
                raise DdfhoError(f"{last} was trained with another config; resume with the same --config "
                                 f"(saved in {self.out / 'config.yaml'})")
        elif last.exists():
            raise DdfhoError(f"{self.out} already holds a run; pass --resume to continue it or choose another --out")

        from ddfho.data.factory import build_dataset
        from ddfho.model.factory import build_model

        torch.manual_seed(cfg.train.seed)
        np.random.seed(cfg.train.seed % 2**32)
        sdf = cfg.model.kind == "sdf"
        self.train_set = build_dataset(data_dir, "train", cfg, train=True, kind=data_kind, hand=hand,
                                       seed=cfg.train.seed, sdf=sdf)
        if len(self.train_set) == 0:
            raise DdfhoError(f"{data_dir} has no training samples")
        self.val_set = None
        if cfg.train.val_samples:
            try:
                self.val_set = build_dataset(data_dir, "val", cfg, train=False, kind=data_kind, hand=hand, sdf=sdf)
            except DdfhoError:
                self.val_set = None
            if self.val_set is not None and len(self.val_set) == 0:
                self.val_set = None
        if self.val_set is not None:  # fail now, not at the first validation after hours of training
            for i in range(min(len(self.val_set), cfg.train.val_samples)):
                self.val_set[i]
        self.model = build_model(cfg).to(self.device)
        if cfg.train.compile and hasattr(self.model, "compile_geometry"):
            self.model.compile_geometry()  # compiled at the first step (tens of seconds), eager if that fails
        #: samples the warm-start model had seen (ddfho.checkpoint.samples_seen); kept on resume
        self.init_samples_seen = 0
        if self.init is not None and self.resume_data is None:
            self._warm_start(Path(self.init))
        elif self.resume_data is not None:
            self.init_samples_seen = int(self.resume_data["extra"].get("init_samples_seen", 0))
            self.init = self.init or self.resume_data["extra"].get("init")
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay)
        self.amp = cfg.train.amp and self.device.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp)
        self.step, self.epoch = 0, 0
        self.best = math.inf
        self.ema = None
        if cfg.train.ema_decay:
            from ddfho.model.ema import WeightAverage

            self.ema = WeightAverage(self.model, cfg.train.ema_decay)
        if self.resume_data is not None:
            load_weights(self.model, self.resume_data, last)
            self.optimizer.load_state_dict(self.resume_data["optimizer"])
            if "scaler" in self.resume_data:
                self.scaler.load_state_dict(self.resume_data["scaler"])
            self.step, self.epoch = self.resume_data["step"], self.resume_data["epoch"]
            self.best = self.resume_data["extra"].get("best", math.inf)
            if self.ema is not None:
                self.ema.load_state_dict(self.resume_data["extra"]["ema"])
            set_rng_state(self.resume_data["rng"])
        if self.dist.world > 1:
            from torch.nn.parallel import DistributedDataParallel

            self.model = DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        per_rank = math.ceil(len(self.train_set) / self.dist.world)
        self.steps_per_epoch = math.ceil(per_rank / cfg.train.batch_size)
        self.epoch_start = 0  # the step the current epoch began at
        if self.resume_data is not None:
            extra = self.resume_data["extra"]
            before = extra.get("train_samples", len(self.train_set))
            self.epoch_start = int(extra.get("epoch_start", self.epoch * self.steps_per_epoch))
            if before != len(self.train_set):  # the split grew (a render resumed beside the run)
                log.warning("the train split has %d samples, %d when %s was written: going on with a new epoch",
                            len(self.train_set), before, last)
                self.epoch += int(self.step > self.epoch_start)  # the part-done epoch ends here
                self.epoch_start = self.step
        total = cfg.train.epochs * self.steps_per_epoch
        self.total_steps = min(total, cfg.train.max_steps) if cfg.train.max_steps else total

    def _warm_start(self, path: Path) -> None:
        """Start from the weights of checkpoint ``path`` (an exported model, float16 or not, or a
        run's checkpoint) whose parameters fit this model; the optimiser, step and schedule
        start afresh. Settings that change no parameter (e.g. ``model.rfa_segment``) may differ."""
        from ddfho.checkpoint import samples_seen

        data = read_checkpoint(path)
        load_weights(self.model, data, path)  # copies into the float32 parameters
        self.init_samples_seen = samples_seen(data)

    # ------------------------------------------------------------------ logging
    def _csv_rows_until(self, step: int) -> None:
        """On resume, drop rows logged after the checkpoint (they will be redone)."""
        path = self.out / "metrics.csv"
        if not path.exists():
            return
        with open(path, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= step]
        with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, CSV_FIELDS)
            w.writeheader()
            w.writerows(rows)

    def _log(self, row: dict) -> None:
        if not self.dist.main:
            return
        path = self.out / "metrics.csv"
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, CSV_FIELDS, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in CSV_FIELDS})

    def _save(self, name: str, weights: str = "raw") -> None:
        """Write a checkpoint; ``weights`` "ema" stores the weight average as its model."""
        if not self.dist.main:
            return
        extra = {"best": self.best, "weights": weights, "epoch_start": self.epoch_start,
                 "train_samples": len(self.train_set)}
        if self.init is not None:
            extra["init"] = str(self.init)
            extra["init_samples_seen"] = self.init_samples_seen
        if self.ema is not None:
            extra["ema"] = self.ema.state_dict()

        def write():
            save_checkpoint(self.ckpt_dir / name, model=self.model, cfg=self.cfg, step=self.step, epoch=self.epoch,
                            optimizer=self.optimizer, scaler=self.scaler if self.amp else None, extra=extra)

        if weights == "ema":
            with self.ema.applied(self.model):
                write()
        else:
            write()

    # ------------------------------------------------------------------ loops
    def _loader(self, dataset, sampler) -> DataLoader:
        from ddfho.data.items import collate

        return DataLoader(dataset, batch_size=self.cfg.train.batch_size,
                          sampler=sampler, num_workers=self.cfg.train.num_workers, collate_fn=collate,
                          persistent_workers=False, pin_memory=self.device.type == "cuda",
                          worker_init_fn=ignore_stop_signals if self.stop.handled else None)

    @torch.no_grad()
    def validate(self) -> dict | None:
        if self.val_set is None:
            return None
        from ddfho.data import batch as keys

        self.model.eval()
        n = min(len(self.val_set), self.cfg.train.val_samples)
        sampler = list(range(n))
        sums: dict[str, float] = {}
        count = 0
        for batch in self._loader(self.val_set, sampler):
            batch = to_device(batch, self.device)
            with torch.autocast(self.device.type, enabled=self.amp):
                loss, parts = compute_loss(self.model, batch, self.cfg)
            b = batch[keys.IMAGE].shape[0]
            for k, v in {"loss": _float(loss), **parts}.items():
                sums[k] = sums.get(k, 0.0) + _float(v) * b
            count += b
        self.model.train()
        return {k: v / count for k, v in sums.items()}

    def run(self) -> dict:
        """Train to the configured steps, or until SIGTERM/SIGINT (then last.pt is written at
        the step in progress and ``stopped_by`` names the signal)."""
        with self.stop:
            try:
                return self._run()
            finally:
                self.release()

    def _run(self) -> dict:
        cfg = self.cfg
        if self.dist.main:
            self.ckpt_dir.mkdir(parents=True, exist_ok=True)
            import yaml

            with atomic_path(self.out / "config.yaml") as tmp:
                tmp.write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
            # a fresh run drops the rows of an earlier start that died before its first checkpoint
            self._csv_rows_until(self.step if self.resume_data is not None else 0)
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=self.total_steps, initial=self.step, unit="step", desc=f"train {cfg.name}",
                       dynamic_ncols=True)
        self.model.train()
        start = time.perf_counter()
        while self.step < self.total_steps:
            start_in_epoch = (self.step - self.epoch_start) * cfg.train.batch_size
            sampler = EpochSampler(len(self.train_set), cfg.train.seed, self.epoch, self.dist.rank, self.dist.world,
                                   start=start_in_epoch)
            self.train_set.set_epoch(self.epoch)
            for batch in self._loader(self.train_set, sampler):
                batch = to_device(batch, self.device)
                with torch.autocast(self.device.type, enabled=self.amp):
                    loss, parts = compute_loss(self.model, batch, cfg)
                factor = lr_factor(self.step, self.total_steps, cfg.train.lr_schedule, cfg.train.warmup_steps,
                                   cfg.train.lr_final)
                for group in self.optimizer.param_groups:
                    group["lr"] = cfg.train.lr * factor
                self.optimizer.zero_grad(set_to_none=True)
                self.scaler.scale(loss).backward()
                if cfg.train.grad_clip:
                    self.scaler.unscale_(self.optimizer)
                    torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.train.grad_clip)
                self.scaler.step(self.optimizer)
                self.scaler.update()
                if self.ema is not None:
                    self.ema.update(self.model)
                self.step += 1
                if not torch.isfinite(loss):
                    raise DdfhoError(f"the loss became {float(loss)} at step {self.step}; lower train.lr or check "
                                     "the data (the last checkpoint is kept)")
                self._log({"step": self.step, "epoch": self.epoch, "split": "train", "loss": _float(loss),
                           **{k: _float(v) for k, v in parts.items()},
                           "lr": self.optimizer.param_groups[0]["lr"], "seconds": time.perf_counter() - start})
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{_float(loss):.4f}")
                if self.step % cfg.train.validate_every == 0 or self.step == self.total_steps:
                    val = self.validate()
                    if val is not None:
                        self._log({"step": self.step, "epoch": self.epoch, "split": "val", **val,
                                   "seconds": time.perf_counter() - start})
                        scores = [("raw", val["loss"])]
                        if self.ema is not None:
                            with self.ema.applied(self.model):
                                val_ema = self.validate()
                            self._log({"step": self.step, "epoch": self.epoch, "split": "val_ema", **val_ema,
                                       "seconds": time.perf_counter() - start})
                            scores.append(("ema", val_ema["loss"]))
                        weights, loss_ = min(scores, key=lambda x: x[1])
                        if loss_ < self.best:
                            self.best = loss_
                            self._save("best.pt", weights)
                if self.step % cfg.train.checkpoint_every == 0:
                    self._save("last.pt")
                if self.step >= self.total_steps or self.stop.signal is not None:
                    break
            if self.stop.signal is not None:
                break
            if self.step >= self.epoch_start + self.steps_per_epoch:
                self.epoch, self.epoch_start = self.epoch + 1, self.epoch_start + self.steps_per_epoch
        self._save("last.pt")
        if bar is not None:
            bar.close()
        if self.dist.main:
            plot_curves(self.out / "metrics.csv", self.out / "curves.png")
        return {"steps": self.step, "epochs": self.epoch, "best_val_loss": self.best,
                "seconds": time.perf_counter() - start, "checkpoint": str(self.ckpt_dir / "last.pt"),
                "stopped_by": self.stop.signal}


def training_time(csv_path: Path, until_step: int | None = None) -> tuple[float, int]:
    """(wall seconds, sittings) a run's metrics.csv records up to ``until_step``.

    The seconds column counts from the start of each sitting (a resume starts it again
    at 0), so the total is the sum of each sitting's last value; steps an interrupted
    sitting did after its last checkpoint were dropped on resume and are not counted.
    """
    with open(csv_path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["split"] == "train"
                and (until_step is None or int(r["step"]) <= until_step)]
    total, sittings, last = 0.0, 0, None
    for r in rows:
        t = float(r["seconds"])
        if last is None or t < last:  # a new sitting
            total += last or 0.0
            sittings += 1
        last = t
    return total + (last or 0.0), sittings


def plot_curves(csv_path: Path, png_path: Path) -> None:
    """Training and validation loss against step, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not Path(csv_path).exists():
        return
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    for split, style in (("train", "-"), ("val", "o-")):
        pts = [(int(r["step"]), float(r["loss"])) for r in rows if r["split"] == split and r["loss"]]
        if pts:
            ax.plot(*zip(*pts), style, label=split, markersize=3)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(png_path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def train(cfg: Config, data_dir, out_dir, **kwargs) -> dict:
    return Trainer(cfg, data_dir, out_dir, **kwargs).run()
