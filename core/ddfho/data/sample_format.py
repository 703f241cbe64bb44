"""ddfho's synthetic dataset format: one folder per sample, written atomically.

Layout (``docs/dataset-format.md`` documents every field)::

    DIR/dataset.json              format version and the generation settings
    DIR/splits/{train,val,test}.txt   sample ids, one per line
    DIR/objects/<instance>.ply    object meshes, object frame, metres
    DIR/samples/<id>/rgb.png      (H, W, 3) uint8
    DIR/samples/<id>/segm.png     (H, W) uint8: 0 background, 1 hand, 2 object
    DIR/samples/<id>/depth.png    (H, W) uint16: z-depth in units of 0.1 mm, 0 = background
    DIR/samples/<id>/meta.json    camera, hand, object, grasp, appearance, render info
    DIR/samples/<id>/rays.npz     ground-truth DDF rays in the hand's normalised frame

A sample folder is first written as ``samples/.<id>.tmp-*`` and renamed into place in
one step, so a sample either exists whole or not at all; an interrupted run leaves
only temporary folders, which the next run removes.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.io_utils import atomic_path, default_mode

FORMAT_VERSION = 2  # 2: denoised renders, the whole hand in the frame, redder skin (docs/render.md)
SPLITS = ("train", "val", "test")
DEPTH_UNIT = 1e-4  # metres per depth.png step (0.1 mm)
SEGM_LABELS = {"background": 0, "hand": 1, "object": 2}


def sample_name(index: int) -> str:
    return f"{index:07d}"


def write_json(path: Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True))


def read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DdfhoError(f"{path} is missing; is this a ddfho synthetic dataset folder?") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DdfhoError(f"{path} is damaged ({exc}); re-render that sample (delete its folder and rerun)") from None


def encode_depth(depth: np.ndarray) -> np.ndarray:
    """Metres (H, W) float -> uint16 steps of DEPTH_UNIT (0 stays 0 = background)."""
    steps = np.round(np.asarray(depth, dtype=np.float64) / DEPTH_UNIT)
    return np.clip(steps, 0, 65535).astype(np.uint16)


def decode_depth(steps: np.ndarray) -> np.ndarray:
    return steps.astype(np.float32) * np.float32(DEPTH_UNIT)


def write_sample(root: Path, index: int, *, rgb: np.ndarray, segm: np.ndarray, depth: np.ndarray,
                 meta: dict, rays: dict[str, np.ndarray]) -> Path:
    """Write one sample folder atomically; returns its final path."""
    from PIL import Image

    samples = Path(root) / "samples"
    samples.mkdir(parents=True, exist_ok=True)
    final = samples / sample_name(index)
    tmp = Path(tempfile.mkdtemp(prefix=f".{sample_name(index)}.tmp-", dir=samples))
    try:
        os.chmod(tmp, default_mode(directory=True))
        Image.fromarray(np.asarray(rgb, dtype=np.uint8), "RGB").save(tmp / "rgb.png")
        Image.fromarray(np.asarray(segm, dtype=np.uint8), "L").save(tmp / "segm.png")
        Image.fromarray(encode_depth(depth)).save(tmp / "depth.png")
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True))
        with open(tmp / "rays.npz", "wb") as fh:
            np.savez_compressed(fh, **rays)
        try:
            os.rename(tmp, final)  # atomic; fails if the sample already exists
        except OSError as exc:
            if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):  # another process finished it first
                raise FileExistsError(errno.EEXIST, f"sample {index} already exists", str(final)) from None
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def remove_stale_temporaries(root: Path) -> int:
    """Delete half-written sample folders left by an interrupted run (returns how many).

    Only call this when no other process writes into ``root`` at the same time.
    """
    n = 0
    for p in (Path(root) / "samples").glob(".*.tmp-*"):
        shutil.rmtree(p, ignore_errors=True)
        n += 1
    return n


def finished_samples(root: Path) -> set[int]:
    """Ids of the complete sample folders under ``root``."""
    samples = Path(root) / "samples"
    if not samples.is_dir():
        return set()
    return {int(p.name) for p in samples.iterdir() if p.is_dir() and p.name.isdigit()}


@dataclass
class Sample:
    """One sample as arrays: rgb (H,W,3) uint8, segm (H,W) uint8, depth (H,W) float32 m,
    meta (dict, see docs/dataset-format.md), rays (dict of arrays)."""

    index: int
    rgb: np.ndarray
    segm: np.ndarray
    depth: np.ndarray
    meta: dict
    rays: dict[str, np.ndarray]


def read_sample(root: Path, index: int, *, images: bool = True, rays: bool = True) -> Sample:
    from PIL import Image

    folder = Path(root) / "samples" / sample_name(index)
    if not folder.is_dir():
        raise DdfhoError(f"sample {index} is not in {root} (no folder {folder})")
    meta = read_json(folder / "meta.json")
    rgb = segm = depth = None
    if images:
        rgb = np.asarray(Image.open(folder / "rgb.png").convert("RGB"))
        segm = np.asarray(Image.open(folder / "segm.png"))
        depth = decode_depth(np.asarray(Image.open(folder / "depth.png")))
    ray_data = {}
    if rays:
        with np.load(folder / "rays.npz") as data:
            ray_data = {k: data[k] for k in data.files}
    return Sample(index, rgb, segm, depth, meta, ray_data)


def read_split(root: Path, split: str) -> list[int]:
    if split not in SPLITS:
        raise DdfhoError(f"unknown split '{split}'; use one of {', '.join(SPLITS)}")
    path = Path(root) / "splits" / f"{split}.txt"
    if not path.is_file():
        raise DdfhoError(f"{path} is missing; run `ddfho synth --out {root}` to (re)write the split files")
    return [int(x) for x in path.read_text().split()]


def write_splits(root: Path, split_of: dict[int, str]) -> None:
    """Write the split files for the given finished samples (id -> split)."""
    for split in SPLITS:
        ids = sorted(i for i, s in split_of.items() if s == split)
        with atomic_path(Path(root) / "splits" / f"{split}.txt") as tmp:
            tmp.write_text("".join(f"{sample_name(i)}\n" for i in ids))
