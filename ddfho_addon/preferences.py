"""Add-on preferences: which Python runs the worker, which checkpoint, which device.

Empty fields mean "automatic": the worker interpreter is found by
:func:`ddfho.worker.client.find_worker_python` (for example the ``.venv`` that
``make setup`` built and registered) and the checkpoint is the bundled default model.
"""


from dataclasses import dataclass

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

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
    idle_timeout_s: float = 600.0  # a warm worker stops after this long without a request
    start_at_once: bool = False  # start the worker when the add-on is enabled, not at the first run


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
    idle_timeout_s: FloatProperty(
        name="Keep Worker For", default=600.0, min=10.0, soft_max=7200.0, unit="TIME_ABSOLUTE",
        description="Keep the worker (and its loaded model) this long after a reconstruction, so the next one "
                    "starts at once; then stop it to free its memory (seconds)")
    start_at_once: BoolProperty(
        name="Start Worker at Once", default=False,
        description="Start the worker (and import torch) when the add-on is enabled, so even the first "
                    "reconstruction does not wait for it")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "worker_python")
        layout.prop(self, "checkpoint")
        row = layout.row()
        row.prop(self, "device")
        row.prop(self, "stall_timeout_s")
        row = layout.row()
        row.prop(self, "idle_timeout_s")
        row.prop(self, "start_at_once")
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
                                  device=prefs.device, stall_timeout_s=prefs.stall_timeout_s,
                                  idle_timeout_s=prefs.idle_timeout_s, start_at_once=prefs.start_at_once)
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


def _start_worker_at_once():
    """Timer callback after registration: start the warm worker if the preference says so."""
    settings = worker_settings(bpy.context)
    if settings.start_at_once:
        from .worker_launch import resolve_python, shared_pool

        from ddfho.errors import DdfhoError

        try:
            shared_pool(settings.idle_timeout_s).warm_up(resolve_python(settings.python))
        except (DdfhoError, OSError) as exc:  # the first reconstruction reports it again
            print(f"DDF-HO: the worker did not start: {exc}")
    return None  # run once


_CLASSES = (DDFHO_AP_preferences, DDFHO_OT_check_worker)


_register_classes, _unregister_classes = bpy.utils.register_classes_factory(_CLASSES)


def register() -> None:
    _register_classes()
    bpy.app.timers.register(_start_worker_at_once, first_interval=0.5)


def unregister() -> None:
    from .worker_launch import stop_worker

    if bpy.app.timers.is_registered(_start_worker_at_once):
        bpy.app.timers.unregister(_start_worker_at_once)
    stop_worker()  # the add-on is disabled (or Blender quits): no worker outlives it
    _unregister_classes()
