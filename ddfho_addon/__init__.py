"""DDF-HO for Blender: reconstruct the object a posed hand holds in a reference photo.

A thin adapter over the ``ddfho`` library: it gathers the image, the camera and the
hand armature's pose from the scene, sends them to a worker process (``ddfho worker``,
which has torch and never imports bpy), and puts the returned mesh into the scene as
one undo step.  Only numpy-only parts of ``ddfho`` are imported here, so the add-on
registers in a Blender without torch.

Modules: :mod:`.preferences` (worker interpreter, checkpoint, device),
:mod:`.properties` (per-scene inputs), :mod:`.armature` (building and reading the hand
rig), :mod:`.operators_hand`, :mod:`.operators_reference`,
:mod:`.operators_reconstruct`, :mod:`.operators_detect` (Detect Hand), :mod:`.job` (one reconstruction), :mod:`.panel`,
:mod:`.batch` (headless).
"""

from . import (operators_detect, operators_hand, operators_reconstruct, operators_reference, panel, preferences,
               properties)

_MODULES = (preferences, properties, operators_hand, operators_detect, operators_reference, operators_reconstruct,
            panel)


def register() -> None:
    for module in _MODULES:
        module.register()


def unregister() -> None:
    for module in reversed(_MODULES):
        module.unregister()
