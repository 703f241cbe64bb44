"""``ddfho.reconstruct``: image + camera + posed hand -> the held object as a mesh.

Interactive runs are modal: :meth:`invoke` checks the inputs, starts the worker and
returns at once; a timer polls the worker, shows progress in the panel and the status
bar, and Esc (or the panel's Cancel) stops it.  Success adds one object in one undo
step; failure or cancel reports and leaves the scene as it was.  Without a window
(``blender -b``) the same job runs blocking in :meth:`execute`.
"""

from __future__ import annotations

import os
import time

import bpy
from ddfho.errors import DdfhoError

from .job import ReconstructionJob, gather_inputs, insert_result
from .preferences import worker_settings

#: The running job (one at a time); module-level so the Cancel button can reach it.
_ACTIVE: dict = {}


def _status(context):
    return context.window_manager.ddfho_status


def _redraw(context) -> None:
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


class DDFHO_OT_reconstruct(bpy.types.Operator):
    """Reconstruct the object the hand holds in the reference image"""

    bl_idname = "ddfho.reconstruct"
    bl_label = "Reconstruct Object"
    bl_options = {"REGISTER", "UNDO"}

    _timer = None
    _job: ReconstructionJob | None = None

    @classmethod
    def poll(cls, context):
        return "job" not in _ACTIVE and context.scene is not None

    def _prepare(self, context) -> ReconstructionJob | None:
        props = context.scene.ddfho
        settings = worker_settings(context, props.checkpoint)
        try:
            if settings.checkpoint and not os.path.isfile(settings.checkpoint):
                raise DdfhoError(f"the checkpoint {settings.checkpoint} does not exist; set the DDF-HO panel's "
                                 "Checkpoint (or the add-on preference) to a trained .pt file, or clear it for "
                                 "the default model")
            inputs = gather_inputs(context, props)
        except DdfhoError as exc:
            self.report({"ERROR"}, str(exc))
            return None
        return ReconstructionJob(inputs, settings)

    def _finish(self, context, job: ReconstructionJob) -> set[str]:
        """Insert the result (or report why not); returns the operator's result."""
        status = _status(context)
        try:
            if job.cancelled:
                status.message = "cancelled"
                self.report({"WARNING"}, "DDF-HO: reconstruction cancelled; the scene is unchanged")
                return {"CANCELLED"}
            if job.error is not None:
                status.message = job.error
                self.report({"ERROR"}, f"DDF-HO: {job.error}")
                return {"CANCELLED"}
            try:
                vertices, faces = job.mesh()
            except DdfhoError as exc:
                status.message = str(exc)
                self.report({"ERROR"}, f"DDF-HO: {exc}")
                return {"CANCELLED"}
            obj = insert_result(context, job.inputs.name, vertices, faces)
            status.message = f"added '{obj.name}' ({len(vertices)} vertices)"
            self.report({"INFO"}, f"DDF-HO: {status.message}")
            return {"FINISHED"}
        finally:
            job.close()
            status.running = False
            status.cancel_requested = False
            _ACTIVE.pop("job", None)

    # ------------------------------------------------------------- headless
    def execute(self, context):
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        _ACTIVE["job"] = job
        _status(context).running = True
        job.start()
        job.wait(on_event=lambda j, e: print(f"DDF-HO: {e['type']} {j.stage} {j.fraction:.0%}") if e["type"] == "progress" else None)
        return self._finish(context, job)

    # ------------------------------------------------------------- interactive
    def invoke(self, context, event):
        if context.window is None:  # no event loop to poll from
            return self.execute(context)
        t0 = time.monotonic()
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        _ACTIVE["job"] = job
        status = _status(context)
        status.running, status.progress, status.stage, status.message = True, 0.0, "starting", ""
        status.cancel_requested = False
        job.start()
        self._job = job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        job.invoke_seconds = time.monotonic() - t0
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        status = _status(context)
        if event.type == "ESC" or status.cancel_requested:
            job.cancel()
            status.stage = "cancelling"
        if event.type != "TIMER" and not job.done:
            return {"PASS_THROUGH"}
        job.poll()
        status.progress, status.stage = job.fraction, job.stage
        context.window_manager.progress_update(int(100 * job.fraction))
        if context.workspace is not None:
            context.workspace.status_text_set(f"DDF-HO: {job.stage} {job.fraction:.0%} (Esc to cancel)")
        _redraw(context)
        if not job.done:
            return {"PASS_THROUGH"}
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        return self._finish(context, job)


class DDFHO_OT_cancel(bpy.types.Operator):
    """Stop the running reconstruction"""

    bl_idname = "ddfho.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, context):
        return "job" in _ACTIVE

    def execute(self, context):
        _status(context).cancel_requested = True
        job = _ACTIVE.get("job")
        if job is not None:
            job.cancel()
        return {"FINISHED"}


_CLASSES = (DDFHO_OT_reconstruct, DDFHO_OT_cancel)


def register() -> None:
    for cls in _CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    job = _ACTIVE.pop("job", None)
    if job is not None:
        job.close()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
