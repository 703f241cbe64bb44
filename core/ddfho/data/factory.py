"""``build_dataset``: pick the reader for a dataset folder (``docs/datasets.md``)."""

from __future__ import annotations

from pathlib import Path

from ddfho.data.items import LAYOUTS_HELP
from ddfho.errors import DdfhoError

KINDS = ("synthetic", "obman", "ho3d", "mow")


def detect_layout(path) -> str:
    """"synthetic", "obman", "ho3d" or "mow" for a folder in one of the supported layouts."""
    from ddfho.data.ho3d import is_ho3d
    from ddfho.data.mow import is_mow
    from ddfho.data.obman import is_obman

    p = Path(path)
    if not p.is_dir():
        raise DdfhoError(f"dataset folder {p} does not exist; {LAYOUTS_HELP}")
    if (p / "dataset.json").is_file() and (p / "samples").is_dir():
        return "synthetic"
    if is_obman(p) or is_obman(p / "obman"):
        return "obman"
    if is_ho3d(p) or is_ho3d(p / "HO3D_v2"):
        return "ho3d"
    if is_mow(p) or is_mow(p / "mow"):
        return "mow"
    raise DdfhoError(f"{p} is in no known dataset layout; {LAYOUTS_HELP}")


def scoring_config(cfg):
    """A copy of ``cfg`` whose datasets read only the ray kinds every rendered sample
    stores (``data.ray_mix`` unset): evaluation and calibration score the model against
    the object's mesh, so a fresh render scores a model trained on the kinds that
    ``ddfho rays`` adds without running it first."""
    from ddfho.config import Config

    out = Config.from_dict(cfg.to_dict())
    out.data.ray_mix = None
    return out


def build_dataset(path, split: str, cfg, train: bool, kind: str = "auto", hand=None, **kwargs):
    """The dataset of ``split`` in the folder ``path``.

    Args:
        kind: "auto" (detect), "synthetic", "obman", "ho3d" or "mow".
        hand: hand model (default: the open hand; ObMan/HO3D/MOW poses are MANO's,
            pass ``ddfho.hand.load_hand(mano_path)``).
        kwargs: reader options (seed, sdf, shapenet_root, models_root, cache_dir, ...).
    """
    if kind == "auto":
        kind = detect_layout(path)
    if kind == "synthetic":
        from ddfho.data.synthetic import SyntheticDataset as cls
    elif kind == "obman":
        from ddfho.data.obman import ObManDataset as cls
    elif kind == "ho3d":
        from ddfho.data.ho3d import HO3DDataset as cls
    elif kind == "mow":
        from ddfho.data.mow import MOWDataset as cls
    else:
        raise DdfhoError(f"unknown dataset kind {kind!r}; use auto, {', '.join(KINDS)}")
    return cls(path, split, cfg, train, hand=hand, **kwargs)
