"""The hand model interface shared by the open template and official MANO files.

``HandModel`` holds a rest mesh, skinning weights, a joint definition and optional
shape/pose blend shapes, and poses them with :mod:`ddfho.hand.kinematics`.  Both
:func:`ddfho.hand.open_hand` (ddfho's own asset, always available) and
:func:`ddfho.hand.mano.load_mano` (a licensed ``MANO_RIGHT.pkl`` the user owns)
return one, so everything downstream is agnostic of where the hand came from.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ddfho.errors import DdfhoError
from ddfho.geometry.rotations import axis_angle_to_matrix
from ddfho.hand import kinematics, skeleton


@dataclass
class HandOutput:
    """A posed hand, batch size B, world frame (= camera frame when posed in one), metres.

    vertices: (B, V, 3) or None when not requested.
    joints: (B, 16, 3) MANO joint order.
    extended_joints: (B, 21, 3) MANO joints then tips (thumb, index, middle, ring, pinky).
    keypoints: (B, 21, 3) OpenPose / MediaPipe order.
    transforms: (B, 16, 4, 4) joint-to-world transforms.
    """

    vertices: torch.Tensor | None
    joints: torch.Tensor
    extended_joints: torch.Tensor
    keypoints: torch.Tensor
    transforms: torch.Tensor


def _batched(x, name: str, dim: int, like: torch.Tensor) -> torch.Tensor:
    """``x`` as a finite (b, dim) tensor on ``like``'s device; None gives zeros (1, dim)."""
    if x is None:
        return like.new_zeros(1, dim)
    try:
        t = torch.as_tensor(x, dtype=like.dtype, device=like.device)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise DdfhoError(f"{name} is not an array of numbers ({exc})") from None
    given = tuple(t.shape)
    if t.dim() == 1:
        t = t[None]
    if t.dim() != 2 or t.shape[1] != dim:
        hint = ""
        if name == "pose" and t.shape[-1] == 48:
            hint = " (a 48-D MANO pose: pass its first 3 values as global_orient and the rest as pose)"
        raise DdfhoError(f"{name} has shape {given}, expected (B, {dim}) or ({dim},){hint}")
    if not torch.isfinite(t).all():
        raise DdfhoError(f"{name} contains NaN or infinite values; pass finite numbers")
    return t


class HandModel(torch.nn.Module):
    """A skinned right hand with the MANO kinematic tree.

    Buffers (V vertices, F faces, S shape coefficients):
        v_template (V, 3) rest vertices, hand frame, metres.
        faces (F, 3) int64, outward winding.
        weights (V, 16) skinning weights.
        j_template (16, 3) rest joints for zero shape.
        j_shapedirs (16, 3, S) how the joints move with shape (J_regressor @ shapedirs).
        shapedirs (V, 3, S) shape blend shapes (S may be 0).
        posedirs (135, V*3) pose-corrective blend shapes, or an empty tensor.
        tip_rest (5, 3) fingertip rest positions (used when tip_vertex_ids is empty).
        tip_vertex_ids (5,) vertex ids of the fingertips (MANO), or empty.
        hands_components (C, 45) PCA basis of the articulation (MANO), or empty.
        hands_mean (45,) MANO's mean articulation (zeros for the open hand).
    """

    def __init__(self, *, v_template, faces, weights, j_template, name: str,
                 shapedirs=None, j_shapedirs=None, posedirs=None, tip_rest=None, tip_vertex_ids=None,
                 hands_components=None, hands_mean=None, dtype: torch.dtype = torch.float32):
        super().__init__()
        f = lambda x: torch.as_tensor(x, dtype=dtype)  # noqa: E731
        v = f(v_template)
        self.name = name
        self.register_buffer("v_template", v)
        self.register_buffer("faces", torch.as_tensor(faces, dtype=torch.int64))
        self.register_buffer("weights", f(weights))
        self.register_buffer("j_template", f(j_template))
        self.register_buffer("shapedirs", f(shapedirs) if shapedirs is not None else v.new_zeros(len(v), 3, 0))
        self.register_buffer("j_shapedirs", f(j_shapedirs) if j_shapedirs is not None else v.new_zeros(16, 3, 0))
        self.register_buffer("posedirs", f(posedirs) if posedirs is not None else v.new_zeros(0))
        self.register_buffer("tip_rest", f(tip_rest) if tip_rest is not None else v.new_zeros(0, 3))
        self.register_buffer("hands_components", f(hands_components) if hands_components is not None else v.new_zeros(0, 45))
        self.register_buffer("hands_mean", f(hands_mean).reshape(-1) if hands_mean is not None else v.new_zeros(45))
        ids = tip_vertex_ids if tip_vertex_ids is not None else []
        self.register_buffer("tip_vertex_ids", torch.as_tensor(ids, dtype=torch.int64))
        if len(self.tip_vertex_ids) != skeleton.NUM_TIPS and len(self.tip_rest) != skeleton.NUM_TIPS:
            raise DdfhoError(f"hand model '{name}' defines no fingertips; give 5 tip vertex ids or tip positions")

    @property
    def num_betas(self) -> int:
        return self.shapedirs.shape[-1]

    def pose_from_pca(self, coeffs, flat_hand_mean: bool = False) -> torch.Tensor:
        """45-D articulation (zero = flat hand) from MANO PCA coefficients.

        Args:
            coeffs: (B, n) or (n,) coefficients of the first n PCA components.
            flat_hand_mean: MANO's option of that name: when False (MANO's default)
                the coefficients are offsets from MANO's mean, relaxed hand.
        Returns:
            (B, 45) radians.
        """
        if len(self.hands_components) == 0:
            raise DdfhoError(f"hand model '{self.name}' has no PCA pose space; pass a 45-D pose "
                             "(PCA poses need an official MANO file)")
        c = torch.as_tensor(coeffs, dtype=self.v_template.dtype, device=self.v_template.device)
        c = c[None] if c.dim() == 1 else c
        n = c.shape[-1]
        if c.dim() != 2 or not 0 < n <= len(self.hands_components):
            raise DdfhoError(f"PCA coefficients have shape {tuple(c.shape)}; expected (B, n) with "
                             f"1 <= n <= {len(self.hands_components)}")
        pose = c @ self.hands_components[:n]
        return pose if flat_hand_mean else pose + self.hands_mean

    def rest_joints(self, betas: torch.Tensor | None = None) -> torch.Tensor:
        """Rest joints (B, 16, 3) for shape ``betas`` (B, S), or (1, 16, 3) without."""
        if betas is None or self.num_betas == 0:
            return self.j_template[None]
        return self.j_template[None] + torch.einsum("jcs,bs->bjc", self.j_shapedirs, betas)

    def forward(self, global_orient=None, pose=None, transl=None, betas=None, *, vertices: bool = True) -> HandOutput:
        """Pose the hand.

        Args:
            global_orient: (B, 3) or (3,) root axis-angle, radians (default zeros).
            pose: (B, 45) or (45,) articulation: 15 joints x axis-angle relative to the
                parent, zero = flat hand (default zeros).
            transl: (B, 3) or (3,) translation, metres (default zeros).
            betas: (B, S) shape coefficients, MANO only (default zeros).
            vertices: also skin the mesh (costlier than joints alone).
        Returns:
            :class:`HandOutput` with batch B.
        """
        like = self.v_template
        named = {"global_orient": (global_orient, 3), "pose": (pose, skeleton.POSE_DIM), "transl": (transl, 3)}
        if betas is not None and self.num_betas == 0:
            raise DdfhoError(f"hand model '{self.name}' has no shape space; drop betas (or load a MANO file)")
        if self.num_betas:
            named["betas"] = (betas, self.num_betas)
        ts = {k: _batched(x, k, dim, like) for k, (x, dim) in named.items()}
        batch = max(t.shape[0] for t in ts.values())
        for k, t in ts.items():
            if t.shape[0] not in (1, batch):
                raise DdfhoError(f"{k} has batch size {t.shape[0]} but another input has {batch}; "
                                 "give all pose inputs the same batch size (or 1)")
        ts = {k: t.expand(batch, t.shape[1]) for k, t in ts.items()}
        global_orient, pose, transl, betas = ts["global_orient"], ts["pose"], ts["transl"], ts.get("betas")

        rest_j = self.rest_joints(betas)
        world = kinematics.forward_kinematics(global_orient, pose, transl, rest_j)
        joints = world[..., :3, 3]
        verts = None
        if vertices or len(self.tip_vertex_ids):
            verts = self._skin(world, rest_j, pose, betas)
        if len(self.tip_vertex_ids):
            tips = verts[:, self.tip_vertex_ids]
        else:
            owners = [skeleton.EXTENDED_PARENTS[skeleton.TIP_IDS[f]] for f in skeleton.FINGERS]
            tips = kinematics.attached_points(world, rest_j, self.tip_rest, owners)
        extended = torch.cat([joints, tips], 1)
        keypoints = extended[:, list(skeleton.KEYPOINT_TO_EXTENDED)]
        return HandOutput(verts if vertices else None, joints, extended, keypoints, world)

    def _skin(self, world, rest_j, pose, betas) -> torch.Tensor:
        v = self.v_template[None]
        if betas is not None and self.num_betas:
            v = v + torch.einsum("vcs,bs->bvc", self.shapedirs, betas)
        if self.posedirs.numel():
            rots = axis_angle_to_matrix(pose.reshape(-1, 15, 3))
            feat = (rots - torch.eye(3, dtype=rots.dtype, device=rots.device)).reshape(pose.shape[0], -1)
            v = v + (feat @ self.posedirs).reshape(pose.shape[0], -1, 3)
        skin = kinematics.skinning_transforms(world, rest_j)
        return kinematics.linear_blend_skinning(v, self.weights, skin)
