"""Grasp synthesis: a hand pose that holds a given object.

An "approach and close" search in the spirit of GraspIt's auto-grasp, vectorised in
torch:

1. **Plan** a hand placement for a grasp type that suits the object (``wrap``: the
   palm on the object and the knuckle line along its long axis, fingers wrapping the
   cross-section; ``pinch``: a thin part near an edge held between the thumb and the
   index/middle pads, the palm beyond the edge).
2. **Approach**: slide the open hand along the approach direction until it just
   touches (grid SDF, every hand vertex at least ``clearance`` outside).
3. **Close** each finger along its own flexion path until its skin reaches the
   surface (first contact, refined by bisection), all paths evaluated in one batch.
4. **Measure** contacts and penetration with the accurate SDF, and accept the grasp
   only when the thumb and at least two other fingers touch (within
   ``contact_tol``) and no vertex is deeper than ``max_penetration`` inside;
   otherwise retry with a new random plan.

The returned pose places the hand in the **object frame** (metres).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch
import trimesh

from ddfho.errors import DdfhoError
from ddfho.geometry.rotations import matrix_to_axis_angle
from ddfho.grasp.hand_regions import HandRegions, hand_regions
from ddfho.grasp.sdf import ObjectSDF
from ddfho.hand import skeleton
from ddfho.hand.model import HandModel
from ddfho.hand.presets import PRESET_ANGLES, FingerAngles, HandAngles, ThumbAngles, angles_to_pose

GRASP_TYPES = ("wrap", "pinch")

#: Probability of each grasp type per object category (others: DEFAULT_GRASP_MIX).
CATEGORY_GRASP_MIX: dict[str, dict[str, float]] = {
    "bottle": {"wrap": 1.0},
    "can": {"wrap": 1.0},
    "jar": {"wrap": 0.8, "pinch": 0.2},
    "camera": {"wrap": 0.7, "pinch": 0.3},
    "bowl": {"pinch": 0.7, "wrap": 0.3},
    "cellphone": {"pinch": 0.6, "wrap": 0.4},
    "knife": {"pinch": 0.6, "wrap": 0.4},
    "remote": {"wrap": 0.6, "pinch": 0.4},
}
DEFAULT_GRASP_MIX = {"wrap": 0.6, "pinch": 0.4}


def _fingers(flex, spread=(0.0, 0.0, 0.0, 0.0)) -> dict[str, FingerAngles]:
    names = ("index", "middle", "ring", "pinky")
    if isinstance(flex[0], (int, float)):
        flex = (flex,) * 4
    return {n: FingerAngles(tuple(flex[i]), spread[i]) for i, n in enumerate(names)}


@dataclass(frozen=True)
class GraspPlanShape:
    """Open (pre-shape) and fully closed hand of one grasp type, and which fingers close."""

    open: HandAngles
    closed: HandAngles
    closing: tuple[str, ...]


_TUCKED = {"ring": FingerAngles((60.0, 70.0, 40.0)), "pinky": FingerAngles((65.0, 75.0, 45.0))}

PLAN_SHAPES: dict[str, GraspPlanShape] = {
    # flat open hand so the palm can reach the object; fingers and thumb wrap around
    "wrap": GraspPlanShape(
        open=HandAngles(_fingers((0.0, 0.0, 0.0), (4, 0, -3, -6)), ThumbAngles(-30.0, (0.0, -10.0, 0.0))),
        closed=HandAngles(_fingers((95.0, 110.0, 75.0), (4, 0, -3, -6)), ThumbAngles(90.0, (10.0, 45.0, 50.0))),
        closing=("thumb", "index", "middle", "ring", "pinky"),
    ),
    # thumb against index and middle pads (the tripod preset closes them to touching)
    "pinch": GraspPlanShape(
        open=HandAngles({"index": FingerAngles((25.0, 25.0, 10.0), -3.0), "middle": FingerAngles((28.0, 28.0, 12.0), 3.0),
                         **_TUCKED}, ThumbAngles(55.0, (-8.0, -3.0, 0.0))),
        closed=PRESET_ANGLES["tripod"],
        closing=("thumb", "index", "middle"),
    ),
}


@dataclass
class Grasp:
    """A hand pose holding an object, in the object's frame, with its quality figures.

    global_orient (3,), pose (45,), transl (3,): float64, the hand model's convention.
    contact_mm: per finger, signed distance (mm) of its closest skin point to the
        surface (negative: that finger penetrates).
    """

    global_orient: np.ndarray
    pose: np.ndarray
    transl: np.ndarray
    grasp_type: str
    contact_mm: dict[str, float]
    fingers_in_contact: list[str]
    max_penetration_mm: float
    penetrating_vertices: int
    palm_distance_mm: float
    attempts: int
    success: bool
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k in ("global_orient", "pose", "transl"):
            d[k] = [float(x) for x in d[k]]
        return d


@dataclass
class _Placement:
    rotation: np.ndarray  # (3, 3) hand -> object
    translation: np.ndarray  # (3,) so that x_obj = R x_hand + t (the wrist is the rotation centre)
    approach: np.ndarray  # (3,) unit: direction in which the hand moves toward the object


def _rotation_from_two(a_src, b_src, a_dst, b_dst) -> np.ndarray:
    """Rotation taking orthonormalised frame (a_src, b_src) onto (a_dst, b_dst)."""
    def frame(a, b):
        a = a / np.linalg.norm(a)
        b = b - a * (a @ b)
        b = b / np.linalg.norm(b)
        return np.stack([a, b, np.cross(a, b)], 1)

    return frame(a_dst, b_dst) @ frame(a_src, b_src).T


def _rotation_about(axis: np.ndarray, degrees: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(degrees)).as_matrix()


def _random_small_rotation(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(axis * np.radians(rng.uniform(0, max_deg))).as_matrix()


class GraspSynthesizer:
    """Finds grasps of objects for one hand model.

    Args:
        hand: the hand model (the open hand or MANO).
        contact_tol: a finger touches when its skin is within this distance (m).
        max_penetration: deepest allowed skin point inside the object (m).
        clearance: gap (m) the approach stops at and closing aims for.
        levels: closing steps per finger (then refined by bisection).
    """

    def __init__(self, hand: HandModel, contact_tol: float = 0.003, max_penetration: float = 0.003,
                 clearance: float = 0.0005, levels: int = 24):
        self.hand = hand
        self.regions: HandRegions = hand_regions(hand)
        self.contact_tol = contact_tol
        self.max_penetration = max_penetration
        self.clearance = clearance
        self.levels = levels
        self._dtype = hand.v_template.dtype
        self._shapes = {k: (torch.as_tensor(angles_to_pose(s.open), dtype=self._dtype),
                            torch.as_tensor(angles_to_pose(s.closed), dtype=self._dtype)) for k, s in PLAN_SHAPES.items()}

    # ------------------------------------------------------------------ posing
    def _pose_hand(self, rotation, translation, pose: torch.Tensor) -> torch.Tensor:
        """Vertices (B, V, 3) in the object frame for articulations (B, 45)."""
        go = matrix_to_axis_angle(torch.as_tensor(rotation, dtype=self._dtype))
        j0 = self.hand.j_template[0]
        # hand posing rotates about the rest wrist j0: x = R (x_h - j0) + j0 + transl
        transl = torch.as_tensor(translation, dtype=self._dtype) - j0 + torch.as_tensor(rotation, dtype=self._dtype) @ j0
        b = pose.shape[0]
        return self.hand(go.expand(b, 3), pose, transl.expand(b, 3)).vertices, go, transl

    def _anchor_to_translation(self, rotation, anchor_hand, target_obj) -> np.ndarray:
        return target_obj - rotation @ anchor_hand

    # ------------------------------------------------------------------ plans
    def _plan_wrap(self, mesh: trimesh.Trimesh, sdf: ObjectSDF, rng: np.random.Generator, axes, upright: bool):
        center = mesh.bounding_box.centroid
        a1 = axes[:, 0]
        extent = np.ptp(mesh.vertices @ a1)
        for _ in range(12):
            p = center + a1 * rng.uniform(-0.3, 0.3) * extent
            phi = rng.uniform(0, 2 * np.pi)
            u = np.cos(phi) * axes[:, 1] + np.sin(phi) * axes[:, 2]
            hits = [self._first_hit(mesh, p + s * u * 1.0, -s * u) for s in (1.0, -1.0)]
            if hits[0] is None or hits[1] is None:
                continue
            width = np.linalg.norm(hits[0] - hits[1])
            if not 0.01 <= width <= 0.11:
                continue
            knuckle = a1 if (upright and a1[2] >= 0) or (not upright and rng.random() < 0.5) else -a1
            if upright and a1[2] < 0:
                knuckle = -a1
            # hand +y (back of the hand) points away from the object, +z (thumb side) along the axis
            R = _rotation_from_two(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), u, knuckle)
            # roll about the approach axis keeps the palm tangent to the surface; tilt stays small
            R = R @ _rotation_about(np.array([0.0, 1.0, 0.0]), rng.uniform(-20, 20)) @ _random_small_rotation(rng, 4.0)
            t = self._anchor_to_translation(R, self.regions.palm_center, hits[0] + u * 0.015)
            return _Placement(R, t, -u)
        return None

    def _plan_pinch(self, mesh: trimesh.Trimesh, sdf: ObjectSDF, rng: np.random.Generator):
        points, faces = trimesh.sample.sample_surface(mesh, 96, seed=int(rng.integers(2**31)))
        normals = mesh.face_normals[faces]
        order = rng.permutation(len(points))
        open_pose = self._shapes["pinch"][0][None]
        kp = self.hand(pose=open_pose, vertices=False).keypoints[0].detach().cpu().numpy().astype(np.float64)
        thumb_tip, index_tip = kp[4], 0.5 * (kp[8] + kp[12])
        pinch_mid = 0.5 * (thumb_tip + index_tip)
        pinch_axis = index_tip - thumb_tip
        to_palm = self.regions.palm_center - pinch_mid
        for i in order:
            s, n = points[i], normals[i]
            inner = self._first_hit(mesh, s - n * 1e-4, -n)
            if inner is None:
                continue
            thickness = np.linalg.norm(inner - s)
            if not 0.002 <= thickness <= 0.035:
                continue
            mid = s - n * (thickness / 2)
            tangent = np.cross(n, rng.normal(size=3))
            tangent /= np.linalg.norm(tangent)
            best = None
            for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
                e = np.cos(ang) * tangent + np.sin(ang) * np.cross(n, tangent)
                exit_point = self._first_hit(mesh, mid, e)
                if exit_point is not None:
                    d = np.linalg.norm(exit_point - mid)
                    if best is None or d < best[0]:
                        best = (d, e)
            if best is None or not 0.002 <= best[0] <= 0.03:
                continue
            depth, e = best
            side = n if rng.random() < 0.5 else -n  # thumb on either face
            R = _rotation_from_two(pinch_axis, to_palm, -side, e) @ _random_small_rotation(rng, 10.0)
            target = mid + e * max(depth - rng.uniform(0.008, 0.014), 0.0)
            t = self._anchor_to_translation(R, pinch_mid, target)
            return _Placement(R, t, -e)
        return None

    @staticmethod
    def _first_hit(mesh: trimesh.Trimesh, origin, direction):
        loc, _, _ = mesh.ray.intersects_location(np.asarray(origin)[None], np.asarray(direction)[None], multiple_hits=False)
        return loc[0] if len(loc) else None

    # ------------------------------------------------------------------ search
    def _approach(self, sdf: ObjectSDF, placement: _Placement, open_pose: torch.Tensor) -> _Placement | None:
        """Slide along the approach direction to the last collision-free offset."""
        verts, _, _ = self._pose_hand(placement.rotation, placement.translation, open_pose[None])
        offsets = torch.linspace(-0.06, 0.06, 61, dtype=self._dtype)
        shift = offsets[:, None, None] * torch.as_tensor(placement.approach, dtype=self._dtype)
        d = sdf.grid((verts + shift).to(torch.float32)).amin(1)  # (offsets,)
        free = (d >= self.clearance).numpy()
        if not free.any():
            return None
        # the first collision beyond a free offset bounds the approach
        last_free = None
        for i in range(len(free)):
            if free[i]:
                last_free = i
            elif last_free is not None:
                break
        t = placement.translation + float(offsets[last_free]) * placement.approach
        return _Placement(placement.rotation, t, placement.approach)

    def _close(self, sdf: ObjectSDF, placement: _Placement, kind: str) -> torch.Tensor:
        open_pose, closed_pose = self._shapes[kind]
        closing = PLAN_SHAPES[kind].closing
        masks = {f: torch.zeros(45, dtype=self._dtype) for f in closing}
        for f in closing:
            for j in skeleton.FINGER_JOINTS[f]:
                masks[f][(j - 1) * 3:(j - 1) * 3 + 3] = 1.0
        delta = closed_pose - open_pose

        def poses(levels: dict[str, torch.Tensor]) -> torch.Tensor:
            out = open_pose.expand(len(next(iter(levels.values()))), 45).clone()
            for f, lv in levels.items():
                out = out + lv[:, None] * delta * masks[f]
            return out

        def finger_clearance(levels):
            verts, _, _ = self._pose_hand(placement.rotation, placement.translation, poses(levels))
            d = sdf.grid(verts.to(torch.float32))
            return {f: d[:, self.regions.fingers[f]].amin(1) for f in closing}

        grid = torch.linspace(0, 1, self.levels, dtype=self._dtype)
        clear = finger_clearance({f: grid for f in closing})
        lo, hi = {}, {}
        for f in closing:
            blocked = torch.nonzero(clear[f] < self.clearance)
            k = int(blocked[0]) if len(blocked) else None
            if k is None:
                lo[f], hi[f] = torch.tensor(1.0, dtype=self._dtype), None
            elif k == 0:
                lo[f], hi[f] = torch.tensor(0.0, dtype=self._dtype), None
            else:
                lo[f], hi[f] = grid[k - 1], grid[k]
        for _ in range(5):  # bisection between the last free and the first blocked level
            active = [f for f in closing if hi[f] is not None]
            if not active:
                break
            mid = {f: ((lo[f] + hi[f]) / 2 if hi[f] is not None else lo[f])[None] for f in closing}
            c = finger_clearance(mid)
            for f in active:
                if c[f][0] < self.clearance:
                    hi[f] = mid[f][0]
                else:
                    lo[f] = mid[f][0]
        # close onto the surface: the upper bracket touches, the lower is just short
        final = {f: (hi[f] if hi[f] is not None else lo[f])[None] for f in closing}
        return poses(final)[0]

    def _measure(self, sdf: ObjectSDF, placement: _Placement, pose: torch.Tensor, kind: str, attempts: int) -> Grasp:
        verts, go, transl = self._pose_hand(placement.rotation, placement.translation, pose[None])
        d = sdf.exact(verts[0].detach().cpu().numpy().astype(np.float64))
        contact = {f: float(d[self.regions.fingers[f]].min() * 1000) for f in skeleton.FINGERS}
        touching = [f for f in skeleton.FINGERS if contact[f] <= self.contact_tol * 1000]
        penetration = float(max(0.0, -d.min()) * 1000)
        deep = int((d < -self.max_penetration).sum())
        palm = float(d[self.regions.palm].min() * 1000)
        ok = ("thumb" in touching and len(touching) >= 3 and penetration <= self.max_penetration * 1000)
        return Grasp(go.detach().cpu().numpy().astype(np.float64), pose.detach().cpu().numpy().astype(np.float64),
                     transl.detach().cpu().numpy().astype(np.float64), kind, contact, touching, penetration,
                     int((d < 0).sum()), palm, attempts, ok, [f"{deep} vertices deeper than the limit"] if deep else [])

    def grasp(self, mesh: trimesh.Trimesh, rng: np.random.Generator, category: str | None = None,
              max_attempts: int = 12, upright: bool | None = None, sdf: ObjectSDF | None = None) -> Grasp:
        """Search a grasp of ``mesh`` (object frame, metres).

        Args:
            mesh: watertight object mesh.
            rng: randomness for plans (the result is deterministic for a given state).
            category: picks the grasp type mix (CATEGORY_GRASP_MIX).
            max_attempts: plans tried before giving up.
            upright: keep the thumb side toward +z of the object (default: for
                bottles, cans, jars, bowls).
        Returns:
            The first successful :class:`Grasp`; if none succeeds, the best attempt with
            ``success=False``.
        """
        if not mesh.is_watertight:
            raise DdfhoError("grasp synthesis needs a watertight object mesh; repair it first (ddfho.shapes)")
        sdf = sdf or ObjectSDF(mesh)
        mix = CATEGORY_GRASP_MIX.get(category or "", DEFAULT_GRASP_MIX)
        kinds, probs = zip(*mix.items())
        if upright is None:
            upright = category in ("bottle", "can", "jar", "bowl")
        pts = trimesh.sample.sample_surface(mesh, 4000, seed=int(rng.integers(2**31)))[0]
        _, vecs = np.linalg.eigh(np.cov((pts - pts.mean(0)).T))
        axes = vecs[:, ::-1]  # largest variance first
        best: Grasp | None = None
        with torch.no_grad():
            for attempt in range(1, max_attempts + 1):
                kind = str(rng.choice(kinds, p=np.asarray(probs) / sum(probs)))
                plan = (self._plan_wrap(mesh, sdf, rng, axes, upright) if kind == "wrap"
                        else self._plan_pinch(mesh, sdf, rng))
                if plan is None:
                    continue
                plan = self._approach(sdf, plan, self._shapes[kind][0])
                if plan is None:
                    continue
                pose = self._close(sdf, plan, kind)
                g = self._measure(sdf, plan, pose, kind, attempt)
                if g.success:
                    return g
                if best is None or len(g.fingers_in_contact) > len(best.fingers_in_contact):
                    best = g
        if best is None:
            raise DdfhoError("no grasp plan fits this object (is it larger than a hand can hold?)")
        return best
