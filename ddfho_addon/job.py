"""One reconstruction, from the scene's inputs to a mesh object, without blocking Blender.

:func:`gather_inputs` reads and checks everything the worker needs and changes
nothing; :class:`ReconstructionJob` runs the worker (``ddfho worker``) in the
background and is polled; :func:`insert_result` adds the mesh to the scene — the only
function here that writes to the scene, called only after a successful run.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np
from ddfho.errors import DdfhoError
from ddfho.geometry.blender_camera import opencv_from_blender_matrix_world

from . import armature as hand_rig
from . import scene_camera
from .reference_image import panel_image, read_image_size
from .preferences import WorkerSettings
from .worker_launch import resolve_python, shared_pool

COLLECTION_NAME = "DDF-HO"
MATERIAL_NAME = "DDF-HO Object"


@dataclass
class JobInputs:
    """Everything one reconstruction needs, as plain values (frames: OpenCV camera).

    image_path: a readable image file; image_size: (W, H) px; K: (3, 3) for that size;
    hand: ``{global_orient (3,), pose (45,), transl (3,), side}`` in the camera frame;
    camera_world: (4, 4) the Blender camera's matrix_world, to place the result.
    """

    name: str
    image_path: str
    image_size: tuple[int, int]
    K: np.ndarray
    hand: dict
    camera_world: np.ndarray
    quality: str = "normal"
    temp_files: list[str] = field(default_factory=list)  # copies made for packed images


def _image_file(props) -> tuple[str, str, list[str]]:
    """(path, display name, temporary files) of the panel's reference image, as a file
    the worker can read."""
    path, img = panel_image(props)
    if img is None:
        return path, Path(path).stem, []
    path = bpy.path.abspath(img.filepath, library=img.library) if img.filepath else ""
    if img.packed_file is None and path and os.path.isfile(path):
        return path, Path(img.name).stem, []
    if not img.has_data and img.packed_file is None:
        raise DdfhoError(f"the image '{img.name}' has no pixels (its file is missing); reload it or choose a file")
    # Packed or generated: hand the worker a copy; save_copy leaves the data-block as it is.
    fd, tmp = tempfile.mkstemp(prefix="ddfho-ref-", suffix=".png")
    os.close(fd)
    img.save(filepath=tmp, save_copy=True)
    return tmp, Path(img.name).stem, [tmp]


def gather_inputs(context, props=None) -> JobInputs:
    """Read and check the panel's inputs; changes nothing in the scene.

    Raises:
        DdfhoError: a one-line message naming the missing or bad input and the fix.
    """
    scene = context.scene
    props = props if props is not None else scene.ddfho
    path, name, temps = _image_file(props)
    try:
        size = read_image_size(path)
        cam = scene_camera.find_camera(scene, props.camera)
        K = scene_camera.camera_intrinsics(scene, cam, size)
        arm = props.armature
        if arm is None:
            raise DdfhoError("no hand armature: pick one in the DDF-HO panel, or click Add Hand and pose it")
        hand = hand_rig.read_pose(arm, cam)  # checks the bones
    except Exception:
        for t in temps:
            os.unlink(t)
        raise
    return JobInputs(name=name or "object", image_path=path, image_size=size, K=K, hand=hand,
                     camera_world=scene_camera.camera_matrix_world(cam), quality=props.quality, temp_files=temps)


def _request(inputs: JobInputs, settings: WorkerSettings, output: str, export: str | None = None) -> dict:
    """The worker request (docs/worker.md); ``export`` also writes a mesh file (camera
    frame).  Numpy values are fine: the protocol encodes them."""
    return {"image": inputs.image_path, "K": inputs.K, "image_size": list(inputs.image_size), "hand": inputs.hand,
            "checkpoint": settings.checkpoint or None, "quality": inputs.quality, "device": settings.device,
            "output": output, "export": export}


class ReconstructionJob:
    """Runs one request in a worker process; :meth:`start` returns at once.

    Poll with :meth:`poll` (returns new events; each event gets an ``arrived`` time,
    ``time.monotonic()`` s); when :attr:`done`, :attr:`error` holds a one-line message
    or :meth:`mesh` returns the result.  :meth:`cancel` stops the worker.
    ``export_path``: also write the mesh there (any format ``ddfho reconstruct`` writes).
    The run goes to ``pool``'s warm worker (default: the add-on's), which keeps its
    model for the next job; :attr:`worker_pid` and :attr:`result` tell which served it.
    """

    def __init__(self, inputs: JobInputs, settings: WorkerSettings, export_path: str | None = None, pool=None):
        self.inputs = inputs
        self.pool = pool  # a WorkerPool; default the add-on's warm worker
        self.settings = settings
        self.export_path = export_path
        self.fraction = 0.0
        self.stage = "starting"
        self.error: str | None = None
        self.cancelled = False
        self.events: list[dict] = []
        self._client = None
        self._result: dict | None = None
        self._dir = tempfile.mkdtemp(prefix="ddfho-job-")
        self._closed = False
        self.invoke_seconds: float | None = None  # how long the operator's invoke took (measured, not asserted)

    # ---------------------------------------------------------------- running
    def start(self) -> None:
        """Find the interpreter and start the worker (both quick: no process is waited for).
        A failure to start ends the job with :attr:`error` set."""
        from ddfho.worker.client import WorkerClient

        try:
            python = resolve_python(self.settings.python)
        except DdfhoError as exc:
            self.error = str(exc)
            self._note({"type": "error", "message": self.error})
            return
        request = _request(self.inputs, self.settings, os.path.join(self._dir, "mesh.npz"), self.export_path)
        pool = self.pool if self.pool is not None else shared_pool(self.settings.idle_timeout_s)
        self._client = WorkerClient(python, request, stall_timeout_s=self.settings.stall_timeout_s, pool=pool).start()

    @property
    def worker_pid(self) -> int | None:
        return self._client.pid if self._client is not None else None

    @property
    def result(self) -> dict | None:
        """The worker's "result" event (``seconds``, ``model_loaded``, ...), once done."""
        return self._result

    @property
    def done(self) -> bool:
        return self.error is not None or self.cancelled or self._result is not None

    def poll(self) -> list[dict]:
        """New events since the last call (non-blocking)."""
        if self.done or self._client is None:
            return []
        new = [self._note(e) for e in self._client.poll()]
        for event in new:
            kind = event.get("type")
            if kind == "progress":
                self.fraction = float(event.get("fraction", self.fraction))
                self.stage = str(event.get("stage", self.stage))
            elif kind == "result":
                self._result = event
                self.fraction, self.stage = 1.0, "done"
            elif kind == "cancelled":
                self.cancelled = True
            elif kind == "error":
                self.error = str(event.get("message", "the worker failed"))
        return new

    def _note(self, event: dict) -> dict:
        event = dict(event, arrived=time.monotonic())
        self.events.append(event)
        return event

    def cancel(self) -> None:
        """Ask the worker to stop; :attr:`cancelled` becomes True once it has."""
        if self._client is not None:
            self._client.cancel()
        elif self.error is None:
            self.cancelled = True

    def wait(self, poll_s: float = 0.05, on_event=None) -> None:
        """Block until done (headless use); ``on_event(job, event)`` sees each event
        (e.g. :func:`print_progress`)."""
        while not self.done:
            for event in self.poll():
                if on_event is not None:
                    on_event(self, event)
            if not self.done:
                time.sleep(poll_s)

    # ---------------------------------------------------------------- result
    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3) world metres, faces (F, 3)) of the finished run."""
        if self._result is None:
            raise DdfhoError(self.error or "the reconstruction has not finished")
        path = self._result.get("mesh") or os.path.join(self._dir, "mesh.npz")
        try:
            with np.load(path) as data:
                v_cam = np.asarray(data["vertices"], dtype=np.float64)
                faces = np.asarray(data["faces"], dtype=np.int64)
        except (OSError, KeyError, ValueError) as exc:
            raise DdfhoError(f"the worker's mesh {path} is unreadable ({exc})") from None
        R, t = opencv_from_blender_matrix_world(self.inputs.camera_world)
        return (v_cam - t) @ R, faces  # x_world = R^T (x_cam - t)

    def close(self) -> None:
        """Stop a running worker and remove temporary files."""
        if self._closed:
            return
        self._closed = True
        if self._client is not None and not self.done:
            self._client.cancel()
        shutil.rmtree(self._dir, ignore_errors=True)
        for t in self.inputs.temp_files:
            if os.path.exists(t):
                os.unlink(t)


def print_progress(prefix: str):
    """An ``on_event`` for :meth:`ReconstructionJob.wait` that prints the stage and
    percentage at every further 10 % (headless runs)."""
    shown = [-1]

    def show(job: ReconstructionJob, event: dict) -> None:
        if event["type"] == "progress" and int(10 * job.fraction) > shown[0]:
            shown[0] = int(10 * job.fraction)
            print(f"{prefix}{job.stage} {job.fraction:.0%}", flush=True)

    return show


def _material():
    mat = bpy.data.materials.get(MATERIAL_NAME)
    if mat is None:
        mat = bpy.data.materials.new(MATERIAL_NAME)
        mat.diffuse_color = (0.85, 0.55, 0.25, 1.0)
        if mat.node_tree is None:  # Blender < 5 makes node trees only on request
            mat.use_nodes = True
        bsdf = mat.node_tree.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = (0.85, 0.55, 0.25, 1.0)
            bsdf.inputs["Roughness"].default_value = 0.6
    return mat


def result_collection(scene):
    """The scene's "DDF-HO" collection (created when missing)."""
    coll = bpy.data.collections.get(COLLECTION_NAME)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION_NAME)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def insert_result(context, name: str, vertices_world: np.ndarray, faces: np.ndarray, collection=None):
    """Add the mesh as an object named ``name`` (origin at its centre) and return it."""
    centre = vertices_world.mean(axis=0) if len(vertices_world) else np.zeros(3)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata((vertices_world - centre).tolist(), [], np.asarray(faces).tolist())
    mesh.validate()
    mesh.materials.append(_material())
    obj = bpy.data.objects.new(name, mesh)
    obj.location = centre.tolist()
    (collection or result_collection(context.scene)).objects.link(obj)
    for other in context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj
