"""Make one synthetic sample: object, grasp, placement, render, ground-truth rays."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from ddfho import __version__
from ddfho.data.sample_format import FORMAT_VERSION, write_sample
from ddfho.errors import DdfhoError
from ddfho.geometry.camera import project
from ddfho.synth.placement import place_pair, push_into_frame, visible_ratio_estimate
from ddfho.synth.plan import plan_sample, sample_rng
from ddfho.synth.settings import SynthSettings


#: Tries at a new grasp, and at a new placement per grasp, before a sample is given up.
GRASP_TRIES = 4
PLACEMENT_TRIES = 8


class SampleFailed(RuntimeError):
    """This sample index could not be made (its reason is the message); others go on."""


class ObjectRefused(SampleFailed):
    """The sample's user mesh cannot be used (unreadable, no triangles, flat, ...): every
    sample of that object fails with this one message, reported once per object."""

    def __init__(self, message: str, object_file: str):
        super().__init__(message)
        self.object_file = object_file


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if hasattr(x, "__dataclass_fields__"):
        import dataclasses

        return _jsonable(dataclasses.asdict(x))
    if isinstance(x, Path):
        return str(x)
    return x


class SampleMaker:
    """Everything one process needs to make samples of a dataset (built once per worker)."""

    def __init__(self, root: Path, settings: SynthSettings, device: str = "auto"):
        from ddfho.grasp import GraspSynthesizer
        from ddfho.hand import load_hand
        from ddfho.shapes import ObjectSource

        self.root = Path(root)
        self.settings = settings
        self.device = device
        self.hand = load_hand(None if settings.hand_model == "open" else settings.hand_model)
        self.synth = GraspSynthesizer(self.hand)
        self.source = (ObjectSource.from_directory(settings.objects_dir, up=settings.up, scale=settings.object_scale)
                       if settings.objects_dir else ObjectSource(settings.categories))
        self.num_files = len(self.source.files) or None
        self._object_cache: dict[int, tuple] = {}
        self._refused: dict[int, ObjectRefused] = {}
        #: object index -> {"file", "status": "kept" | "rebuilt" | "refused", "reason"} (user folders)
        self.outcomes: dict[int, dict] = {}
        self.backgrounds = None
        if settings.backgrounds_dir:
            from ddfho.render.appearance import list_background_images

            self.backgrounds = list_background_images(settings.backgrounds_dir)

    def plan(self, index: int):
        s = self.settings
        return plan_sample(index, s.grasps_per_object, len(s.categories), self.num_files)

    # --------------------------------------------------------------- objects
    def _object(self, object_index: int):
        """(ObjectMesh, trimesh, ObjectSDF, relative mesh path), cached per process."""
        from ddfho.grasp import ObjectSDF
        from ddfho.shapes import save_object

        if object_index in self._refused:  # tried once: the same reason, without reading it again
            raise self._refused[object_index]
        if object_index not in self._object_cache:
            if len(self._object_cache) > 8:
                self._object_cache.clear()
            try:
                obj = self.source.get(object_index, self.settings.seed)
            except DdfhoError as exc:  # e.g. an unreadable user mesh: skip its samples
                if self.source.is_procedural:
                    raise SampleFailed(str(exc)) from None
                file = str(self.source.files[object_index % len(self.source.files)])
                self.outcomes[object_index] = {"file": file, "status": "refused", "reason": str(exc)}
                self._refused[object_index] = ObjectRefused(str(exc), file)
                raise self._refused[object_index] from None
            if not self.source.is_procedural:
                self.outcomes[object_index] = {"file": obj.source, "status": "rebuilt" if obj.rebuilt else "kept",
                                               "reason": obj.rebuilt}
            mesh = obj.to_trimesh()
            rel = Path("objects") / f"{obj.instance_id}.ply"
            if not (self.root / rel).exists():
                save_object(obj, self.root / rel)
            self._object_cache[object_index] = (obj, mesh, ObjectSDF(mesh), rel)
        return self._object_cache[object_index]

    def outcome(self, index: int) -> dict | None:
        """What happened to sample ``index``'s user mesh (None: procedural, or not loaded)."""
        return self.outcomes.get(self.plan(index).object_index)

    # --------------------------------------------------------------- one sample
    def make(self, index: int) -> dict:
        """Build sample ``index`` and return its arrays and metadata (nothing written)."""
        s = self.settings
        t0 = time.perf_counter()
        plan = self.plan(index)
        obj, mesh, sdf, rel = self._object(plan.object_index)
        t_obj = time.perf_counter()
        g_rng = sample_rng(s.seed, index, "grasp")
        p_rng = sample_rng(s.seed, index, "placement")
        grasp = None
        for _ in range(GRASP_TRIES):
            grasp = self.synth.grasp(mesh, g_rng, category=obj.category, sdf=sdf)
            if grasp.success:
                break
        if grasp is None or not grasp.success:
            raise SampleFailed(f"no grasp of {obj.instance_id} met the contact/penetration bounds")
        t_grasp = time.perf_counter()

        f = lambda x: torch.as_tensor(np.asarray(x), dtype=self.hand.v_template.dtype)  # noqa: E731
        wrist = self.hand.j_template[0].numpy().astype(np.float64)
        K = s.K
        placement = hand_out = hand_cam = obj_cam = None
        for _ in range(PLACEMENT_TRIES):
            placement = place_pair(obj.vertices, grasp.global_orient, grasp.transl, wrist, K, s.width, s.height, p_rng)
            with torch.no_grad():
                hand_out = self.hand(f(placement.global_orient), f(grasp.pose), f(placement.transl))
            shift = push_into_frame(hand_out.vertices[0].numpy().astype(np.float64), K, s.width, s.height)
            if shift is None:
                continue  # the whole hand does not fit the frame from here
            if shift.any():  # move the pair back until the whole hand is in the frame
                placement.object_to_camera[:3, 3] += shift
                placement.transl = placement.transl + shift
                with torch.no_grad():
                    hand_out = self.hand(f(placement.global_orient), f(grasp.pose), f(placement.transl))
            hand_cam = trimesh.Trimesh(hand_out.vertices[0].numpy().astype(np.float64), self.hand.faces.numpy(),
                                       process=False)
            T = placement.object_to_camera
            obj_cam = trimesh.Trimesh(obj.vertices @ T[:3, :3].T + T[:3, 3], obj.faces, process=False)
            if visible_ratio_estimate(hand_cam, obj_cam, K, s.width, s.height) >= s.min_visible_ratio + 0.05:
                break
        else:
            raise SampleFailed(f"the hand hides too much of {obj.instance_id} in every placement tried")
        t_place = time.perf_counter()

        from ddfho.render import render_sample, sample_appearance

        appearance = sample_appearance(sample_rng(s.seed, index, "appearance"), self.backgrounds)
        # denoised: a detector trained on photos finds many more of the hands (docs/render.md)
        result = render_sample((hand_cam.vertices, hand_cam.faces), (obj_cam.vertices, obj_cam.faces), K,
                               s.width, s.height, appearance=appearance, samples=s.samples, device=self.device,
                               object_surface=obj.surface,
                               denoise=True)
        if result.visible_object_ratio < s.min_visible_ratio:
            raise SampleFailed(f"visible object ratio {result.visible_object_ratio:.2f} < {s.min_visible_ratio}")
        t_render = time.perf_counter()

        rays, ray_meta = self._rays(index, obj, grasp)
        t_rays = time.perf_counter()

        kp3 = hand_out.keypoints[0].numpy().astype(np.float64)
        kp2 = project(torch.as_tensor(kp3), torch.as_tensor(K)).numpy()
        T = placement.object_to_camera
        meta = {
            "format_version": FORMAT_VERSION,
            "ddfho_version": __version__,
            "index": index,
            "split": plan.split,
            "seed": s.seed,
            "camera": {"K": K, "R": np.eye(3), "t": np.zeros(3), "width": s.width, "height": s.height},
            "hand": {
                "side": "right",
                "model": self.hand.name,
                "global_orient": placement.global_orient,
                "pose": grasp.pose,
                "transl": placement.transl,
                "joints_3d": hand_out.joints[0].numpy(),
                "keypoints_3d": kp3,
                "keypoints_2d": kp2,
            },
            "object": {
                "instance_id": obj.instance_id,
                "category": obj.category,
                "source": obj.source,
                "mesh": str(rel),
                "rebuilt": obj.rebuilt,
                "look": obj.surface.kind if obj.surface is not None else "procedural",
                "file_to_object": obj.file_to_object,  # user file -> this mesh (None: procedural)
                "object_to_camera": T,
                "object_to_hand": ray_meta["object_to_hand"],
                "extents": obj.extents,
                "symmetry": None if obj.symmetry is None else {
                    "normal": obj.symmetry.normal, "offset": obj.symmetry.offset,
                    "chamfer": obj.symmetry.chamfer, "symmetric": obj.symmetry.symmetric},
            },
            "grasp": grasp.to_dict(),
            "visible_object_ratio": result.visible_object_ratio,
            "rays": ray_meta["summary"],
            "normalised_frame": {"hand_to_normalised": ray_meta["hand_to_normalised"], "scale": 0.2},
            "appearance": appearance.to_dict(),
            "render": {"device": result.device, "samples": s.samples, "seconds": result.seconds},
            "timings": {"object": t_obj - t0, "grasp": t_grasp - t_obj, "placement": t_place - t_grasp,
                        "render": t_render - t_place, "rays": t_rays - t_render},
        }
        return {"rgb": result.rgb, "segm": result.segm, "depth": result.depth, "meta": _jsonable(meta), "rays": rays}

    def _rays(self, index: int, obj, grasp) -> tuple[dict, dict]:
        """Ground-truth rays in the hand's normalised frame (the domain depends on the hand only)."""
        from scipy.spatial.transform import Rotation

        from ddfho.ddf import object_to_normalised, plane_in_frame
        from ddfho.ddf.ground_truth import ground_truth_arrays

        s = self.settings
        rng = sample_rng(s.seed, index, "rays")
        wrist = self.hand.j_template[0].numpy().astype(np.float64)
        R = Rotation.from_rotvec(grasp.global_orient).as_matrix()
        # x_obj = R (x_h - j0) + j0 + t   =>   x_h = R^T (x_obj - j0 - t) + j0
        obj_to_hand = _rigid(R.T, wrist - R.T @ (wrist + grasp.transl))
        verts_h = obj.vertices @ obj_to_hand[:3, :3].T + obj_to_hand[:3, 3]
        index_mcp = self.hand.j_template[1].numpy().astype(np.float64)
        mesh_n, h2n = object_to_normalised(verts_h, obj.faces, index_mcp)
        plane = None
        if obj.symmetry is not None and obj.symmetry.symmetric:
            plane = plane_in_frame(obj.symmetry.normal, obj.symmetry.offset, h2n @ obj_to_hand)
        out = ground_truth_arrays(mesh_n, rng, s.rays, plane, s.mirrored_pairs)
        summary = {"count": len(out["origins"]), "hit_rate": float(out["hit"].mean()), "domain_radius": 1.0,
                   "mirrored_pairs": len(out.get("sym_a_origins", ()))}
        if summary["mirrored_pairs"]:
            summary["symmetry_plane_normalised"] = {"normal": plane[0], "offset": plane[1]}
        return out, {"object_to_hand": obj_to_hand, "hand_to_normalised": h2n, "summary": summary}

    def write(self, index: int) -> Path:
        data = self.make(index)
        return write_sample(self.root, index, **data)
