"""MANO-compatible right hand: kinematic tree, forward kinematics, open skinned
template, pose presets, an optional loader for official MANO files, and left-hand
mirroring.  Conventions: ``docs/conventions.md``."""

from ddfho.hand.model import HandModel, HandOutput
from ddfho.hand.open_template import open_hand
from ddfho.hand.presets import PRESETS, preset_pose

__all__ = ["HandModel", "HandOutput", "open_hand", "PRESETS", "preset_pose", "load_hand"]


def load_hand(mano_path=None, **kwargs) -> HandModel:
    """The open hand, or the official MANO model when ``mano_path`` is given."""
    if mano_path is None:
        return open_hand(**kwargs)
    from ddfho.hand.mano import load_mano

    return load_mano(mano_path, **kwargs)
