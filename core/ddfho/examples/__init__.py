"""Sample inputs shipped with ddfho: test-split photos of the synthetic dataset with
their hand pose, camera and ground-truth object, for ``ddfho reconstruct --example``.

One folder per example (``core/ddfho/examples/<name>/``)::

    rgb.png       the photo
    hand.json     MANO pose in the OpenCV camera frame (docs/conventions.md)
    camera.json   {"K": 3x3, "width", "height"}
    object.ply    the true object, camera frame, metres (compare with `--frame camera` output)
    info.json     where it came from: dataset seed, sample index, split, category, instance
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError

EXAMPLES_DIR = Path(__file__).resolve().parent
FILES = ("rgb.png", "hand.json", "camera.json", "object.ply", "info.json")


@dataclass(frozen=True)
class Example:
    name: str
    image: Path
    hand: Path
    camera: Path
    ground_truth: Path
    info: dict


def list_examples(root: Path = EXAMPLES_DIR) -> list[str]:
    """Names of the complete examples under ``root``."""
    return sorted(p.name for p in Path(root).iterdir() if p.is_dir() and all((p / f).is_file() for f in FILES))


def example(name_or_path: str | Path, root: Path = EXAMPLES_DIR) -> Example:
    """A shipped example by name, or an example folder by path.

    Raises:
        DdfhoError: naming the available examples when there is no such one.
    """
    folder = Path(name_or_path)
    if not (folder.is_dir() and (folder / "rgb.png").is_file()):
        folder = Path(root) / str(name_or_path)
    missing = [f for f in FILES if not (folder / f).is_file()]
    if missing:
        names = ", ".join(list_examples(root)) or "none are installed"
        raise DdfhoError(f"no example '{name_or_path}' (available: {names})")
    return Example(folder.name, folder / "rgb.png", folder / "hand.json", folder / "camera.json",
                   folder / "object.ply", json.loads((folder / "info.json").read_text()))


def export_example(dataset: Path, index: int, name: str, root: Path = EXAMPLES_DIR) -> Path:
    """Write sample ``index`` of a ddfho synthetic dataset as example ``name`` (atomically)."""
    import trimesh

    from ddfho.data.sample_format import read_json, sample_name
    from ddfho.io_utils import write_mesh

    dataset = Path(dataset)
    folder = dataset / "samples" / sample_name(index)
    meta = read_json(folder / "meta.json")
    target = Path(root) / name
    if target.exists():
        raise DdfhoError(f"example {target} exists; remove it first")
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=root))
    try:
        shutil.copyfile(folder / "rgb.png", tmp / "rgb.png")
        hand = {k: meta["hand"][k] for k in ("global_orient", "pose", "transl", "side")}
        (tmp / "hand.json").write_text(json.dumps(hand, indent=1) + "\n")
        cam = meta["camera"]
        (tmp / "camera.json").write_text(json.dumps({"K": cam["K"], "width": cam["width"],
                                                     "height": cam["height"]}, indent=1) + "\n")
        obj = meta["object"]
        mesh = trimesh.load(dataset / obj["mesh"], force="mesh", process=False)
        T = np.asarray(obj["object_to_camera"], dtype=np.float64)
        write_mesh(tmp / "object.ply", mesh.vertices @ T[:3, :3].T + T[:3, 3], mesh.faces)
        info = {"dataset_seed": read_json(dataset / "dataset.json")["settings"]["seed"], "index": index,
                "split": meta["split"], "category": obj["category"], "instance": obj["instance_id"]}
        (tmp / "info.json").write_text(json.dumps(info, indent=1) + "\n")
        tmp.rename(target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target
