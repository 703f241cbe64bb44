"""Fit ddfho's hand (differentiable forward kinematics, :mod:`ddfho.hand`) to 21 detected
landmarks.

1. **Rigid start**: the root-relative keypoints of a relaxed hand are rotated onto the
   detector's root-relative 3-D landmarks (Kabsch / Umeyama without scale, on the palm
   keypoints, which articulation moves least); the translation then follows in closed
   form from the 2-D keypoints and K (linear least squares on the projection equations).
2. **Refinement** of global rotation, 45-D articulation and translation (Adam, then
   L-BFGS) minimising
   - a robust (Geman-McClure) confidence-weighted 2-D reprojection term,
   - a root-relative 3-D term against the detector's 3-D landmarks,
   - a pose prior (squared distance to the relaxed pose),
   - joint limits (squared excess over per-joint flexion/spread/twist ranges).

Residuals are made unitless (2-D by the hand's size in pixels, 3-D by the hand's
length) so the weights do not depend on the photo's resolution.  Left hands are
fitted as the mirror-image right hand (:mod:`ddfho.hand.mirror`) and mirrored back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ddfho.errors import DdfhoError
from ddfho.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from ddfho.hand import skeleton
from ddfho.hand.mirror import left_to_right_pose, mirror_points
from ddfho.hand.presets import preset_pose
from ddfho.hand.template_skeleton import bone_direction

#: Keypoints (21-keypoint order) of the palm, used for the rigid start: wrist, thumb
#: CMC, and the four finger MCPs.
PALM = (0, 1, 5, 9, 13, 17)
HAND_LENGTH = 0.18  # metres, wrist to middle tip: the 3-D residuals' unit

#: Loss weights (unitless residuals).
W_2D, W_PRIOR, W_LIMITS = 1.0, 2e-5, 1.0
#: Default weight of the root-relative 3-D term.  0: on our renders MediaPipe's world
#: landmarks are 30-80 mm off root-relative and any weight made the fit worse (the first
#: 20 right hands found in data/synth4k: mean root-relative keypoint error 42 mm at 0,
#: 48 mm at 0.03); they still give the rigid start.  Callers with reliable 3-D points
#: pass ``weight_3d``.
W_3D = 0.0
STARTS = 4  # rigid starts refined side by side
MIN_DEPTH = 0.05  # metres: a fitted hand nearer the camera than this is a failed fit
GM_SIGMA = 0.05  # Geman-McClure scale, in hand sizes (about 5 px on a 100 px hand)
GM_SIGMA_START = 0.5  # its start: the refinement narrows it (graduated non-convexity)


@dataclass
class HandFit:
    """A fitted hand, the camera frame (OpenCV), metres, radians.

    global_orient (3,), pose (45,), transl (3,): the pose of the ``side`` hand (for a
    left hand: MANO's left-hand convention via :func:`ddfho.hand.mirror.left_to_right_pose`).
    keypoints_3d (21, 3), keypoints_2d (21, 2) pixels: the fitted hand's keypoints.
    reprojection_px: mean distance of keypoints_2d to the detected ones.
    """

    global_orient: np.ndarray
    pose: np.ndarray
    transl: np.ndarray
    side: str
    keypoints_3d: np.ndarray
    keypoints_2d: np.ndarray
    reprojection_px: float


def _limit_bases() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per articulated joint (15): a basis (3, 3) whose rows are its flexion, spread and
    twist axes, and the (lo, hi) ranges (15, 3) of the axis-angle in that basis, radians."""
    bases = np.zeros((15, 3, 3))
    lo = np.zeros((15, 3))
    hi = np.zeros((15, 3))
    palm = np.array([0.0, -1.0, 0.0])
    pad = np.array([0.0, -1.0, -1.0])
    for finger, joints in skeleton.FINGER_JOINTS.items():
        for k, j in enumerate(joints):
            d = bone_direction(finger, k)
            normal = pad if finger == "thumb" else palm
            normal = normal - d * (d @ normal)
            normal /= np.linalg.norm(normal)
            flex = np.cross(d, normal)
            flex /= np.linalg.norm(flex)
            bases[j - 1] = np.stack([flex, normal, d])
            if finger == "thumb":
                rng = ((-1.6, 1.6),) * 3 if k == 0 else ((-0.7, 1.6), (-0.5, 0.5), (-0.5, 0.5))
            elif k == 0:
                rng = ((-0.5, 1.9), (-0.45, 0.45), (-0.35, 0.35))
            else:
                rng = ((-0.15, 2.0), (-0.15, 0.15), (-0.2, 0.2))
            lo[j - 1], hi[j - 1] = np.array(rng).T
    f = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    return f(bases), f(lo), f(hi)


def limit_excess(pose: torch.Tensor) -> torch.Tensor:
    """Squared excess of a (B, 45) articulation over the joint ranges, (B,)."""
    bases, lo, hi = (t.to(pose) for t in _limit_bases())
    local = torch.einsum("jab,njb->nja", bases, pose.reshape(-1, 15, 3))
    return (torch.relu(lo - local) ** 2 + torch.relu(local - hi) ** 2).sum((1, 2))


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rotation R (3, 3) minimising sum |R src_i - dst_i|^2 for centred point sets."""
    a, b = src - src.mean(0), dst - dst.mean(0)
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _translation(points: np.ndarray, uv: np.ndarray, K: np.ndarray, w: np.ndarray) -> np.ndarray:
    """t (3,) with the points (N, 3) + t projecting best onto pixels uv (N, 2) (weights w)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    du, dv = uv[:, 0] - cx, uv[:, 1] - cy
    zeros, ones = np.zeros_like(du), np.ones_like(du)
    A = np.concatenate([np.stack([fx * ones, zeros, -du], 1), np.stack([zeros, fy * ones, -dv], 1)])
    b = np.concatenate([du * points[:, 2] - fx * points[:, 0], dv * points[:, 2] - fy * points[:, 1]])
    sw = np.sqrt(np.concatenate([w, w]))
    t, *_ = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)
    return t


def _project(points: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    z = points[..., 2:].clamp_min(1e-3)
    return (points[..., :2] / z) * torch.stack([K[0, 0], K[1, 1]]) + torch.stack([K[0, 2], K[1, 2]])


def fit_hand(keypoints_2d, K, world=None, side: str = "right", confidence=None, hand=None,
             iterations: int = 150, weight_3d: float = W_3D) -> HandFit:
    """Fit the hand to detected keypoints.

    Args:
        keypoints_2d: (21, 2) pixels, 21-keypoint order, of a ``side`` hand.
        K: (3, 3) intrinsics (pixels, OpenCV).
        world: (21, 3) 3-D keypoints in camera axes, metres, any origin (the detector's
            world landmarks), or None to fit to the 2-D points alone.
        side: "right" | "left".
        confidence: (21,) weights in [0, 1] of the 2-D points (default all 1).
        hand: a :class:`ddfho.hand.HandModel` (default: the open hand, float64).
        iterations: Adam steps of the refinement (an L-BFGS polish follows).
        weight_3d: weight of the root-relative 3-D term (:data:`W_3D`).
    Returns:
        :class:`HandFit`.
    """
    if side not in ("right", "left"):
        raise DdfhoError(f"side must be 'right' or 'left', got {side!r}")
    uv = np.asarray(keypoints_2d, dtype=np.float64).reshape(-1, 2)
    K = np.asarray(K, dtype=np.float64)
    if uv.shape != (skeleton.NUM_KEYPOINTS, 2) or not np.isfinite(uv).all():
        raise DdfhoError(f"keypoints_2d must be 21 finite (u, v) pairs, got shape {uv.shape}")
    w = np.ones(len(uv)) if confidence is None else np.clip(np.asarray(confidence, dtype=np.float64), 0.0, 1.0)
    xyz = None if world is None else np.asarray(world, dtype=np.float64).reshape(-1, 3)
    if side == "left":  # fit the mirror-image right hand: reflect the pixel plane about cx
        uv = np.stack([2 * K[0, 2] - uv[:, 0], uv[:, 1]], 1)
        xyz = None if xyz is None else mirror_points(xyz)
    if hand is None:
        from ddfho.hand import open_hand

        hand = open_hand(dtype=torch.float64)
    dt = hand.v_template.dtype
    Kt = torch.as_tensor(K, dtype=dt)
    uvt = torch.as_tensor(uv, dtype=dt)
    wt = torch.as_tensor(w, dtype=dt)
    size_px = float(np.linalg.norm(uv.max(0) - uv.min(0)))
    if size_px < 1.0:
        raise DdfhoError("the keypoints are all at one pixel: no hand pose can be fitted to them")

    # 1. rigid starts: the 3-D landmarks' palm (Kabsch) and the best rotations for the 2-D points
    pose0 = torch.as_tensor(preset_pose("relaxed"), dtype=dt)
    with torch.no_grad():
        rest = hand(pose=pose0, vertices=False).keypoints[0].numpy()
    rots = []
    if xyz is not None:
        R = _kabsch(rest[list(PALM)] - rest[0], xyz[list(PALM)] - xyz[0])
        if _translation((rest - rest[0]) @ R.T, uv, K, w)[2] > MIN_DEPTH:
            rots.append(R)  # else the 3-D landmarks disagree with the 2-D ones
    rots += _rotations_from_2d(rest, uv, K, w, keep=STARTS - len(rots))
    if not rots:
        raise DdfhoError("the keypoints give a hand behind or at the camera; check K (or --focal) and the keypoints")
    go0 = matrix_to_axis_angle(torch.as_tensor(np.stack(rots), dtype=dt))
    with torch.no_grad():
        posed = hand(global_orient=go0, pose=pose0, vertices=False).keypoints.numpy()
    t0 = np.stack([_translation(p, uv, K, w) for p in posed])

    # 2. refinement of all starts at once, then an L-BFGS polish of the best
    go = go0.clone().requires_grad_(True)
    pose = pose0.expand(len(rots), -1).clone().requires_grad_(True)
    tr = torch.as_tensor(t0, dtype=dt).requires_grad_(True)
    rel = None if xyz is None else torch.as_tensor(xyz - xyz[0], dtype=dt)

    def losses(go, pose, tr, sigma=GM_SIGMA):
        """(B,) loss of each start; ``sigma``: the Geman-McClure scale (hand sizes)."""
        kp = hand(global_orient=go, pose=pose, transl=tr, vertices=False).keypoints
        r2 = (((_project(kp, Kt) - uvt) / size_px) ** 2).sum(-1)
        loss = W_2D * (wt * sigma ** 2 * r2 / (r2 + sigma ** 2)).sum(-1) / wt.sum().clamp_min(1e-6)
        if rel is not None and weight_3d > 0:
            loss = loss + weight_3d * ((((kp - kp[:, :1]) - rel) / HAND_LENGTH) ** 2).sum(-1).mean(-1)
        behind = torch.relu(MIN_DEPTH - tr[:, 2]) ** 2
        return loss + W_PRIOR * ((pose - pose0) ** 2).sum(-1) + W_LIMITS * limit_excess(pose) + behind

    opt = torch.optim.Adam([{"params": [go, tr], "lr": 0.01}, {"params": [pose], "lr": 0.02}])
    for step in range(iterations):
        # Geman-McClure is redescending: points far off at the start pull only with a
        # wide scale, so it narrows from GM_SIGMA_START to GM_SIGMA over the first 2/3
        sigma = GM_SIGMA_START * (GM_SIGMA / GM_SIGMA_START) ** min(1.0, 1.5 * step / max(iterations - 1, 1))
        opt.zero_grad()
        losses(go, pose, tr, sigma).sum().backward()
        opt.step()
    with torch.no_grad():
        best = int(torch.argmin(losses(go, pose, tr)))
    go, pose, tr = (x.detach()[best:best + 1].clone().requires_grad_(True) for x in (go, pose, tr))
    lbfgs = torch.optim.LBFGS([go, pose, tr], lr=1.0, max_iter=100, line_search_fn="strong_wolfe",
                              tolerance_grad=1e-12, tolerance_change=1e-14)

    def closure():
        lbfgs.zero_grad()
        loss = losses(go, pose, tr).sum()
        loss.backward()
        return loss

    lbfgs.step(closure)
    go, pose, tr = go[0], pose[0], tr[0]

    with torch.no_grad():
        kp = hand(global_orient=go, pose=pose, transl=tr, vertices=False).keypoints[0]
        kp2 = _project(kp, Kt).numpy()
    err = float(np.linalg.norm(kp2 - uv, axis=1).mean())
    g, p, t = (x.detach().numpy().astype(np.float64) for x in (go, pose, tr))
    kp3 = kp.numpy().astype(np.float64)
    if side == "left":
        g, p, t = left_to_right_pose(g, p, t)
        kp3 = mirror_points(kp3)
        kp2 = np.stack([2 * K[0, 2] - kp2[:, 0], kp2[:, 1]], 1)
    return HandFit(g, p, t, side, kp3, kp2, err)


def _rotations_from_2d(rest: np.ndarray, uv: np.ndarray, K: np.ndarray, w: np.ndarray, keep: int) -> list:
    """Root rotations for 2-D keypoints alone: the ``keep`` best (by reprojection error
    after the closed-form translation) of a fixed set of random rotations, no two alike."""
    rng = np.random.default_rng(0)
    cands = axis_angle_to_matrix(torch.as_tensor(rng.normal(size=(512, 3)) * 1.5)).numpy()
    scored = []
    for R in cands:
        pts = (rest - rest[0]) @ R.T
        t = _translation(pts, uv, K, w)
        if t[2] <= MIN_DEPTH:
            continue
        p = pts + t
        proj = p[:, :2] / p[:, 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
        scored.append((float((w * np.linalg.norm(proj - uv, axis=1)).sum()), R))
    scored.sort(key=lambda x: x[0])
    out: list = []
    for _, R in scored:
        if len(out) >= keep:
            break
        if all(np.arccos(np.clip((np.trace(R.T @ Q) - 1) / 2, -1, 1)) > 0.5 for Q in out):
            out.append(R)
    return out
