"""Blender hand armature <-> MANO pose, in plain numpy (runs inside Blender, no torch).

The inputs are the numbers a Blender armature exposes, so the add-on reads them and
calls these functions; nothing here imports ``bpy``.

Blender's chain
    Bone ``j`` has a rest matrix ``B_j`` (``bone.matrix_local``, armature space: the
    head is its origin, +Y points head -> tail, the roll turns it about Y) and a pose
    matrix ``L_j`` (``pose_bone.matrix_basis``, in that rest frame).  The posed
    armature-space matrix is ``P_j = P_parent B_parent^-1 B_j L_j`` (``P_root = B_root
    L_root``), and a rest point bound to bone ``j`` moves by ``D_j = P_j B_j^-1``.

MANO's chain (:mod:`ddfho.hand.kinematics`)
    ``G_j = G_parent [R_j | J_j - J_parent]``, camera frame ``= G + transl``.

Matching them
    With ``S`` the rigid map hand frame -> armature space (a Procrustes fit of the rest
    bone heads to the template joints; identity for ddfho's own rig) and ``A`` the
    rigid map armature space -> OpenCV camera frame (armature ``matrix_world``, then
    the camera's world->camera), the rotation parts satisfy::

        R_j    = S^T  B_j Q_j B_j^T  S             (j = 1..15)
        R_root = A B_root Q_root B_root^T S

    (``Q`` the rotation of ``L``).  Conjugating by each bone's own rest orientation is
    what makes any bone roll work.  The translation puts the posed root joint where
    the posed root bone's head is: ``transl = A head_root - J_0``, because MANO turns
    about the rest root joint ``J_0``.
"""

from __future__ import annotations

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.geometry.blender_camera import finite_array, opencv_from_blender_matrix_world
# Re-exported: the add-on and its tests call them as armature_pose.<name>.
from ddfho.geometry.rotations_numpy import (  # noqa: F401
    axis_angle_to_matrix, axis_angle_to_quaternion, matrix_to_axis_angle, matrix_to_quaternion,
    quaternion_to_axis_angle, quaternion_to_matrix)
from ddfho.hand import skeleton
from ddfho.hand.template_skeleton import rest_extended_joints

#: Bone of each of the 16 MANO joints, in MANO order (the SMPL-H / SMPL-X add-on names).
MANO_BONE_NAMES: tuple[str, ...] = skeleton.BLENDER_BONE_NAMES
#: Fingertip bones, in extended joint order (thumb, index, middle, ring, pinky).
TIP_BONE_NAMES: tuple[str, ...] = tuple(f"right_{f}_tip" for f in skeleton.FINGERS)
#: Every bone of ddfho's hand rig: 16 MANO bones, then the 5 tip bones.
RIG_BONE_NAMES: tuple[str, ...] = MANO_BONE_NAMES + TIP_BONE_NAMES
ROOT_BONE: str = MANO_BONE_NAMES[0]

_TIP_LENGTH = 0.01  # m, how far a tip bone reaches past the fingertip
_SCALE_TOLERANCE = 0.01
_IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


# ---------------------------------------------------------------- rig layout

def _dorsal(joint: int) -> np.ndarray:
    """Back-of-hand direction near a joint (the rig's bone Z axes point there)."""
    thumb = joint in skeleton.FINGER_JOINTS["thumb"] or joint == skeleton.TIP_IDS["thumb"]
    return np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0) if thumb else np.array([0.0, 1.0, 0.0])


def bone_specs(joints21=None) -> list[dict]:
    """Bones of ddfho's hand rig, parents before children.

    Args:
        joints21: (21, 3) extended rest joints, hand frame (= armature space), metres;
            default :func:`~ddfho.hand.template_skeleton.rest_extended_joints`.
    Returns:
        One dict per name of :data:`RIG_BONE_NAMES`: ``name``, ``parent`` (name, None
        for the root), ``head`` and ``tail`` (3,) armature space, metres, and ``up``
        (3,) a direction for the bone's Z axis (``EditBone.align_roll``).  MANO joint
        ``j``'s bone runs from joint ``j`` to its first child (the wrist to middle1,
        a finger's last joint to its tip); a tip bone starts at the tip and reaches
        1 cm further along the last finger bone.
    """
    joints = rest_extended_joints() if joints21 is None else finite_array(joints21, "joints21", (21, 3))
    tip_of = {skeleton.FINGER_JOINTS[f][2]: skeleton.TIP_IDS[f] for f in skeleton.FINGERS}
    kids = skeleton.children()
    specs = []
    for j, name in enumerate(MANO_BONE_NAMES):
        child = skeleton.FINGER_JOINTS["middle"][0] if j == 0 else (kids[j][0] if kids[j] else tip_of[j])
        parent = skeleton.PARENTS[j]
        specs.append(dict(name=name, parent=MANO_BONE_NAMES[parent] if parent >= 0 else None,
                          head=joints[j].copy(), tail=joints[child].copy(), up=_dorsal(j)))
    for name, finger in zip(TIP_BONE_NAMES, skeleton.FINGERS):
        tip, last = skeleton.TIP_IDS[finger], skeleton.FINGER_JOINTS[finger][2]
        d = joints[tip] - joints[last]
        specs.append(dict(name=name, parent=MANO_BONE_NAMES[last], head=joints[tip].copy(),
                          tail=joints[tip] + _TIP_LENGTH * d / np.linalg.norm(d), up=_dorsal(tip)))
    return specs


# ---------------------------------------------------------------- checks and frames

def _polar(m3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotation (3, 3) to ``m3`` and its singular values (3,) (the scale)."""
    u, s, vt = np.linalg.svd(m3)
    return u @ vt, s


def _require_bones(mapping, what: str, names=MANO_BONE_NAMES) -> None:
    missing = [n for n in names if n not in mapping]
    if missing:
        raise DdfhoError(f"the hand armature has no bone(s) {', '.join(missing)} ({what}); "
                         "add them or rename the hand's bones to ddfho's names (right_wrist, right_index1, ...)")


def _rest_frames(rest_matrices) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per MANO bone: rest rotation (3, 3) and head (3,) in armature space."""
    _require_bones(rest_matrices, "rest matrices")
    out = {}
    for name in MANO_BONE_NAMES:
        m = finite_array(rest_matrices[name], f"rest matrix of {name}", (4, 4))
        out[name] = (_polar(m[:3, :3])[0], m[:3, 3])
    return out


def _template(template_joints, root_joint) -> tuple[np.ndarray, np.ndarray]:
    """The model's 16 rest joints (hand frame) and its root joint J_0 (3,)."""
    if template_joints is None:
        joints = rest_extended_joints()[: skeleton.NUM_JOINTS]
    else:
        t = np.asarray(template_joints, dtype=np.float64)
        if t.ndim != 2 or t.shape[0] not in (16, 21) or t.shape[1] != 3:
            raise DdfhoError(f"template_joints has shape {t.shape}, expected (16, 3) or (21, 3)")
        joints = finite_array(t[: skeleton.NUM_JOINTS], "template_joints", (16, 3))
    j0 = joints[0] if root_joint is None else finite_array(root_joint, "root_joint", (3,))
    return joints, j0


def rigid_fit(src, dst) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid map (Kabsch) ``dst ~ R src + t`` of point sets (N, 3) -> (R (3, 3), t (3,))."""
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cd - r @ cs


def _hand_to_armature(frames, template16: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid map (R_s, t_s) hand frame -> armature space fitted to the rest bone heads."""
    heads = np.stack([frames[n][1] for n in MANO_BONE_NAMES])
    size = lambda p: np.sqrt(((p - p.mean(0)) ** 2).sum(1).mean())  # noqa: E731
    ratio = size(heads) / size(template16)
    if not 0.5 < ratio < 2.0:
        raise DdfhoError(f"the armature's rest hand is {ratio:.3g} times the size of the hand model; "
                         "build the hand rig in metres (and apply its scale, Ctrl+A)")
    return rigid_fit(template16, heads)


def _armature_to_camera(armature_world, camera_world) -> tuple[np.ndarray, np.ndarray]:
    """Rigid map (R_a, t_a) armature space -> OpenCV camera frame."""
    m = finite_array(armature_world, "armature matrix_world", (4, 4))
    rot, scale = _polar(m[:3, :3])
    if np.linalg.det(m[:3, :3]) <= 0 or np.abs(scale - 1.0).max() > _SCALE_TOLERANCE:
        raise DdfhoError(f"the hand armature's object scale is {np.round(scale, 4).tolist()}, not 1; "
                         "apply it in Blender (Object > Apply > Scale, Ctrl+A)")
    r_cam, t_cam = opencv_from_blender_matrix_world(camera_world)
    return r_cam @ rot, r_cam @ m[:3, 3] + t_cam


def _pose_vector(x, name: str, dim: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1) if x is not None else np.zeros(dim)
    return finite_array(a, name, (dim,))


# ---------------------------------------------------------------- the conversion

def pose_from_armature(rest_matrices, local_rotations, root_location, armature_world, camera_world,
                       template_joints=None, root_joint=None, *, root_matrix=None) -> dict:
    """MANO pose of a Blender hand armature, in the OpenCV camera frame.

    Args:
        rest_matrices: bone name -> (4, 4) ``bone.matrix_local`` (rest, armature space);
            the 16 bones of :data:`MANO_BONE_NAMES` are required, others are ignored.
        local_rotations: bone name -> (4,) ``pose_bone.rotation_quaternion`` (w, x, y, z)
            in the bone's rest frame.
        root_location: (3,) the root pose bone's ``location`` (bone rest frame, metres).
        armature_world: (4, 4) armature object ``matrix_world`` (unit scale, 1 %).
        camera_world: (4, 4) camera object ``matrix_world`` (Blender camera axes).
        template_joints: (16, 3) or (21, 3) rest joints of the hand model the pose is
            for (hand frame, metres); default ddfho's open hand.  The rig's rest heads
            are rigidly fitted to them, so a rig in another frame (a body rig) works.
        root_joint: (3,) the model's rest root joint J_0; default ``template_joints[0]``.
        root_matrix: (4, 4) posed armature-space matrix of the root bone
            (``pose_bone.matrix``); give it when the root bone has a parent (a hand in a
            body rig) -- it then replaces ``B_root L_root`` and ``root_location``.
    Returns:
        ``dict(global_orient (3,), pose (45,), transl (3,))`` float64, radians and metres,
        as :class:`~ddfho.hand.model.HandModel` and ddfho's hand JSON take them.
    """
    frames = _rest_frames(rest_matrices)
    _require_bones(local_rotations, "pose rotations")
    template16, j0 = _template(template_joints, root_joint)
    r_s, _ = _hand_to_armature(frames, template16)
    r_a, t_a = _armature_to_camera(armature_world, camera_world)

    rb0, h0 = frames[ROOT_BONE]
    if root_matrix is None:
        q0 = quaternion_to_matrix(local_rotations[ROOT_BONE])
        p0_rot, p0_head = rb0 @ q0, h0 + rb0 @ finite_array(root_location, "root_location", (3,))
    else:
        m = finite_array(root_matrix, "root_matrix", (4, 4))
        p0_rot, p0_head = _polar(m[:3, :3])[0], m[:3, 3]
    global_rot = r_a @ p0_rot @ rb0.T @ r_s
    pose = np.zeros((skeleton.NUM_JOINTS - 1, 3))
    for j, name in enumerate(MANO_BONE_NAMES[1:], start=1):
        rb = frames[name][0]
        q = quaternion_to_matrix(local_rotations[name])
        pose[j - 1] = matrix_to_axis_angle(r_s.T @ rb @ q @ rb.T @ r_s)
    return dict(global_orient=matrix_to_axis_angle(global_rot), pose=pose.reshape(-1),
                transl=r_a @ p0_head + t_a - j0)


def finger_rotations(rest_matrices, pose, template_joints=None) -> dict[str, np.ndarray]:
    """Pose-bone quaternions (w, x, y, z) of the 15 finger bones for a 45-D articulation.

    They depend only on the rig's rest pose (not on where the armature or camera is),
    so presets can be applied without touching the root.  Tip bones present in
    ``rest_matrices`` get the identity.  Args as :func:`armature_from_pose`.
    """
    frames = _rest_frames(rest_matrices)
    template16, _ = _template(template_joints, None)
    r_s, _ = _hand_to_armature(frames, template16)
    aa = _pose_vector(pose, "pose", skeleton.POSE_DIM).reshape(-1, 3)
    out = {}
    for j, name in enumerate(MANO_BONE_NAMES[1:], start=1):
        rb = frames[name][0]
        out[name] = matrix_to_quaternion(rb.T @ r_s @ axis_angle_to_matrix(aa[j - 1]) @ r_s.T @ rb)
    out.update({n: _IDENTITY_QUAT.copy() for n in TIP_BONE_NAMES if n in rest_matrices})
    return out


def armature_from_pose(rest_matrices, global_orient, pose, transl, armature_world, camera_world,
                       template_joints=None, root_joint=None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Pose-bone values that put a Blender hand armature in a MANO pose (inverse of
    :func:`pose_from_armature`).

    Args:
        rest_matrices, armature_world, camera_world, template_joints, root_joint: as
            :func:`pose_from_armature`.
        global_orient: (3,) axis-angle, pose: (45,) axis-angle, transl: (3,) metres;
            OpenCV camera frame (None gives zeros).
    Returns:
        ``(local_rotations, root_location)``: bone name -> (4,) quaternion (w, x, y, z)
        for the 16 MANO bones and every tip bone in ``rest_matrices`` (identity), and
        the root pose bone's location (3,) in its rest frame, metres (for a root bone
        without a parent).
    """
    frames = _rest_frames(rest_matrices)
    template16, j0 = _template(template_joints, root_joint)
    r_s, _ = _hand_to_armature(frames, template16)
    r_a, t_a = _armature_to_camera(armature_world, camera_world)
    go = _pose_vector(global_orient, "global_orient", 3)
    tr = _pose_vector(transl, "transl", 3)

    out = finger_rotations(rest_matrices, pose, template_joints)
    rb0, h0 = frames[ROOT_BONE]
    out[ROOT_BONE] = matrix_to_quaternion(rb0.T @ r_a.T @ axis_angle_to_matrix(go) @ r_s.T @ rb0)
    head = r_a.T @ (tr + j0 - t_a)
    return out, rb0.T @ (head - h0)
