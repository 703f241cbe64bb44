"""MANO-compatible right hand: kinematic tree, forward kinematics, open skinned
template, pose presets, an optional loader for official MANO files, and left-hand
mirroring.  Conventions: ``docs/conventions.md``.

The package's names are imported lazily, so that the numpy-only modules
(:mod:`~ddfho.hand.skeleton`, :mod:`~ddfho.hand.template_skeleton`,
:mod:`~ddfho.hand.presets`, :mod:`~ddfho.hand.armature_pose`) work inside Blender,
where torch is not installed.
"""

import importlib

_LAZY = {
    "HandModel": "ddfho.hand.model",
    "HandOutput": "ddfho.hand.model",
    "open_hand": "ddfho.hand.open_template",
    "PRESETS": "ddfho.hand.presets",
    "preset_pose": "ddfho.hand.presets",
}

__all__ = [*_LAZY, "load_hand"]


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'ddfho.hand' has no attribute '{name}'")


def load_hand(mano_path=None, **kwargs):
    """The open hand, or the official MANO model when ``mano_path`` is given."""
    if mano_path is None:
        from ddfho.hand.open_template import open_hand

        return open_hand(**kwargs)
    from ddfho.hand.mano import load_mano

    return load_mano(mano_path, **kwargs)
