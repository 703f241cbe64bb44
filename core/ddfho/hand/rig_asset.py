"""The open hand's shipped rig asset: mesh, skin weights, joints (numpy only).

This file is the one source of the open hand: :func:`ddfho.hand.open_hand` (torch)
and the Blender add-on (no torch) both read it, so every machine poses, renders and
rigs the same hand.  It is built from the procedural template
(:func:`ddfho.hand.open_template.build_from_source`), whose output differs slightly
between CPUs; a test checks that the asset is still the surface the builder makes.
After changing the template, regenerate it with::

    python -m ddfho.hand.rig_asset --write

Regenerating changes the hand every model was trained with; retrain or re-render after.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError

#: The shipped snapshot (package data).
RIG_ASSET_PATH = Path(__file__).with_name("data") / "open_hand_rig.npz"
REGENERATE = "python -m ddfho.hand.rig_asset --write"
_KEYS = ("vertices", "faces", "weights", "joints")


def build_rig_asset() -> dict[str, np.ndarray]:
    """The open hand's rig data, built from source (needs scikit-image; about 3 s).

    Returns:
        ``vertices`` (V, 3) float32 rest vertices, hand frame, metres; ``faces`` (F, 3)
        int32; ``weights`` (V, 16) float32 skin weights over the MANO joints (rows sum
        to 1); ``joints`` (21, 3) float64 rest extended joints (16 MANO joints, then
        the 5 tips), hand frame, metres.
    """
    from ddfho.hand.open_template import build_from_source

    built = build_from_source()
    return {
        "vertices": built["verts"].astype(np.float32),
        "faces": built["faces"].astype(np.int32),
        "weights": built["weights"].astype(np.float32),
        "joints": np.asarray(built["joints"], dtype=np.float64),
    }


def write_rig_asset(path: str | Path = RIG_ASSET_PATH) -> Path:
    """Write :func:`build_rig_asset` to ``path`` (compressed npz); returns the path."""
    from ddfho.io_utils import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **build_rig_asset())
    return path


def load_rig_asset(path: str | Path = RIG_ASSET_PATH) -> dict[str, np.ndarray]:
    """Read the rig asset (numpy only; arrays as in :func:`build_rig_asset`)."""
    try:
        with np.load(path) as data:
            return {k: data[k] for k in _KEYS}
    except (OSError, KeyError, ValueError) as exc:
        raise DdfhoError(f"cannot read the hand rig asset {path} ({exc}); reinstall ddfho or run "
                         f"`{REGENERATE}`") from None


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"regenerate {RIG_ASSET_PATH.name}")
    args = parser.parse_args(argv)
    if not args.write:
        parser.error("nothing to do; pass --write to regenerate the asset")
    print(write_rig_asset())


if __name__ == "__main__":
    main()
