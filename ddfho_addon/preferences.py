"""Add-on preferences: which Python runs the worker, which checkpoint, which device.

Empty fields mean "automatic": the worker interpreter is found by
:func:`ddfho.worker.client.find_worker_python` (for example the ``.venv`` that
``make setup`` built and registered) and the checkpoint is the bundled default model.
"""


from dataclasses import dataclass

import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

DEVICES = (("cpu", "CPU", "Run the model on the CPU"),
           ("cuda", "CUDA GPU", "Run the model on the first NVIDIA GPU (the worker's torch must have CUDA)"),
           ("auto", "Automatic", "CUDA when the worker's torch has it, else the CPU"))


@dataclass
class WorkerSettings:
    """Resolved settings for one run (plain values, so headless code can build them too)."""

    python: str  # worker interpreter ("" = find automatically)
    checkpoint: str  # "" = default model
    device: str = "cpu"
    stall_timeout_s: float = 120.0


class DDFHO_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    worker_python: StringProperty(
        name="Worker Python", subtype="FILE_PATH", default="",
        description="Python interpreter with ddfho and torch installed (for example the .venv/bin/python that "
                    "`make setup` built); empty: find one automatically")
    checkpoint: StringProperty(
        name="Checkpoint", subtype="FILE_PATH", default="",
        description="Trained DDF-HO checkpoint (.pt); empty: the default model bundled with ddfho")
    device: EnumProperty(name="Device", items=DEVICES, default="cpu")
    stall_timeout_s: FloatProperty(
        name="Worker Timeout", default=120.0, min=5.0, soft_max=1200.0, unit="TIME_ABSOLUTE",
        description="Stop the worker when it sends no progress for this long (seconds)")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "worker_python")
        layout.prop(self, "checkpoint")
        row = layout.row()
        row.prop(self, "device")
        row.prop(self, "stall_timeout_s")
        layout.operator("ddfho.check_worker", icon="CHECKMARK")


def addon_preferences(context):
    """The add-on's preferences, or None when the package was registered without
    being enabled as an add-on (e.g. ``ddfho_addon.register()`` in a script)."""
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon is not None else None


def worker_settings(context, checkpoint_override: str = "") -> WorkerSettings:
    """Settings for a run from the preferences (defaults when there are none)."""
    prefs = addon_preferences(context)
    if prefs is None:
        settings = WorkerSettings(python="", checkpoint="")
    else:
        settings = WorkerSettings(python=bpy.path.abspath(prefs.worker_python) if prefs.worker_python else "",
                                  checkpoint=bpy.path.abspath(prefs.checkpoint) if prefs.checkpoint else "",
                                  device=prefs.device, stall_timeout_s=prefs.stall_timeout_s)
    if checkpoint_override:
        settings.checkpoint = bpy.path.abspath(checkpoint_override)
    return settings


class DDFHO_OT_check_worker(bpy.types.Operator):
    """Check that the worker interpreter can run ddfho and torch"""

    bl_idname = "ddfho.check_worker"
    bl_label = "Check Worker"

    def execute(self, context):
        from .worker_launch import resolve_python

        from ddfho.errors import DdfhoError
        from ddfho.worker.client import check_worker_python

        try:
            python = resolve_python(worker_settings(context).python)
        except DdfhoError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        problem = check_worker_python(python)
        if problem:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        self.report({"INFO"}, f"worker OK: {python}")
        return {"FINISHED"}


_CLASSES = (DDFHO_AP_preferences, DDFHO_OT_check_worker)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
