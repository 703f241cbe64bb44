"""``ddfho.reconstruct``: image + camera + posed hand -> the held object as a mesh.

Interactive runs are modal: :meth:`invoke` checks the inputs, starts the worker and
returns at once; a timer polls the worker (:func:`update_status`: progress in the
panel and the status bar), and Esc (or the panel's Cancel) stops it.  Success adds
one object in one undo step (:func:`finish_job`); failure or cancel reports and leaves
the scene as it was.  Without a window (``blender -b``) the same job runs blocking in
:meth:`execute`.  The three steps are module functions so tests drive them directly.
"""

from __future__ import annotations

import os
import time

import bpy
from ddfho.errors import DdfhoError

from .job import ReconstructionJob, gather_inputs, insert_result, print_progress
from .preferences import worker_settings

#: The running job (one at a time); module-level so the Cancel button can reach it.
_ACTIVE: dict = {}


def _status(context):
    return context.window_manager.ddfho_status


def prepare_job(context) -> ReconstructionJob:
    """Check the panel's inputs and start a job (returns at once; changes no scene data).

    Raises:
        DdfhoError: a one-line message about the first bad input.
    """
    props = context.scene.ddfho
    settings = worker_settings(context, props.checkpoint)
    if settings.checkpoint and not os.path.isfile(settings.checkpoint):
        raise DdfhoError(f"the checkpoint {settings.checkpoint} does not exist; set the DDF-HO panel's Checkpoint "
                         "(or the add-on preference) to a trained .pt file, or clear it for the default model")
    t0 = time.monotonic()
    job = ReconstructionJob(gather_inputs(context, props), settings)
    job.start()
    job.invoke_seconds = time.monotonic() - t0
    status = _status(context)
    status.running, status.progress, status.stage, status.message = True, 0.0, "starting", ""
    status.cancel_requested = False
    _ACTIVE["job"] = job
    return job


def update_status(context, job: ReconstructionJob) -> bool:
    """Poll the worker and show its progress; True once the job is over."""
    status = _status(context)
    if status.cancel_requested and not job.cancelled:
        job.cancel()
        status.stage = "cancelling"
    job.poll()
    status.progress = job.fraction
    status.stage = job.stage
    if context.workspace is not None:
        context.workspace.status_text_set(None if job.done else
                                          f"DDF-HO: {job.stage} {job.fraction:.0%} (Esc to cancel)")
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()
    return job.done


def finish_job(context, job: ReconstructionJob) -> tuple[set[str], str, str]:
    """Insert the result (the one scene change) or explain why not.

    Returns:
        (operator result, report level, message).
    """
    status = _status(context)
    try:
        if job.cancelled:
            outcome = {"CANCELLED"}, "WARNING", "reconstruction cancelled; the scene is unchanged"
        elif job.error is not None:
            outcome = {"CANCELLED"}, "ERROR", job.error
        else:
            try:
                vertices, faces = job.mesh()
            except DdfhoError as exc:
                outcome = {"CANCELLED"}, "ERROR", str(exc)
            else:
                obj = insert_result(context, job.inputs.name, vertices, faces)
                colours = result_colours(job, len(vertices))
                if colours is not None:
                    show_vertex_colours(obj, colours)
                outcome = {"FINISHED"}, "INFO", f"added '{obj.name}' ({len(vertices)} vertices)"
    finally:
        job.close()
        status.running = False
        status.cancel_requested = False
        _ACTIVE.pop("job", None)
    status.message = outcome[2]
    return outcome


#: The material of a result with vertex colours: they feed the base colour.
COLOUR_MATERIAL_NAME = "DDF-HO photo colours"


def result_colours(job: ReconstructionJob, n_vertices: int):
    """(V, 4) uint8 vertex colours the worker stored beside the mesh ("colours" in its
    .npz, from the photo), or None when it stored none (or not one per vertex)."""
    import numpy as np

    path = (job.result or {}).get("mesh")
    if not path or not os.path.isfile(path):
        return None
    try:
        with np.load(path) as data:
            if "colours" not in data.files:
                return None
            colours = np.asarray(data["colours"], dtype=np.uint8)
    except (OSError, ValueError):
        return None
    return colours if colours.shape[:1] == (n_vertices,) and colours.ndim == 2 else None


def show_vertex_colours(obj, colours) -> None:
    """Store ``colours`` (V, 3|4 uint8) as the mesh's colour attribute "Col" and give
    the object a material whose base colour reads it (a Color Attribute node), so the
    viewport's material and rendered views show the photo's colours."""
    import numpy as np

    mesh = obj.data
    rgba = np.ones((len(colours), 4), dtype=np.float32)
    rgba[:, : min(4, colours.shape[1])] = colours[:, :4] / 255.0
    attr = mesh.color_attributes.new("Col", "BYTE_COLOR", "POINT")
    attr.data.foreach_set("color_srgb", rgba.ravel())
    mesh.color_attributes.active_color = attr
    mat = bpy.data.materials.get(COLOUR_MATERIAL_NAME)
    if mat is None:
        mat = bpy.data.materials.new(COLOUR_MATERIAL_NAME)
        if mat.node_tree is None:  # Blender < 5 makes node trees only on request
            mat.use_nodes = True
        nodes = mat.node_tree.nodes
        bsdf = nodes.get("Principled BSDF")
        node = nodes.new("ShaderNodeVertexColor")
        node.layer_name = "Col"
        node.location = (-300, 300)
        if bsdf is not None:
            mat.node_tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
            bsdf.inputs["Roughness"].default_value = 0.6
    mesh.materials.clear()
    mesh.materials.append(mat)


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

    def _start(self, context) -> ReconstructionJob | None:
        try:
            return prepare_job(context)
        except DdfhoError as exc:
            self.report({"ERROR"}, f"DDF-HO: {exc}")
            return None

    def _end(self, context, job) -> set[str]:
        result, level, message = finish_job(context, job)
        self.report({level}, f"DDF-HO: {message}")
        return result

    def execute(self, context):  # blocking: background mode and scripts
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        job.wait(on_event=print_progress("DDF-HO: "))
        return self._end(context, job)

    def invoke(self, context, event):
        if context.window is None:  # no event loop to poll from
            return self.execute(context)
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        self._job = job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            _status(context).cancel_requested = True
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        done = update_status(context, self._job)
        context.window_manager.progress_update(int(100 * self._job.fraction))
        if not done:
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        context.window_manager.progress_end()
        return self._end(context, self._job)

    def cancel(self, context):  # Blender ends the modal (file load, quit)
        if self._job is not None:
            self._job.cancel()
            finish_job(context, self._job)


class DDFHO_OT_cancel(bpy.types.Operator):
    """Stop the running reconstruction"""

    bl_idname = "ddfho.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, context):
        return "job" in _ACTIVE

    def execute(self, context):
        _status(context).cancel_requested = True
        return {"FINISHED"}


_CLASSES = (DDFHO_OT_reconstruct, DDFHO_OT_cancel)


register, _unregister_classes = bpy.utils.register_classes_factory(_CLASSES)


def unregister() -> None:
    job = _ACTIVE.pop("job", None)
    if job is not None:
        job.close()
    _unregister_classes()
