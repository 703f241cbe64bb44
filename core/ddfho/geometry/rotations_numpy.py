"""Rotation conversions for single rotations in plain numpy (no torch).

The torch-free twin of :mod:`ddfho.geometry.rotations` (same conventions: axis-angle
(3,) radians, matrices acting on column vectors, quaternions (4,) in **w, x, y, z**
order), for the code that runs inside Blender, where torch is not installed (the
armature <-> pose conversion) and for the dataset readers' per-sample numpy work.
Batched or differentiable work uses :mod:`ddfho.geometry.rotations`;
``tests/geometry`` checks that the two agree.
"""

from __future__ import annotations

import numpy as np

from ddfho.errors import DdfhoError


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def axis_angle_to_matrix(aa) -> np.ndarray:
    """Rodrigues: axis-angle (3,) radians -> rotation matrix (3, 3)."""
    aa = np.asarray(aa, dtype=np.float64)
    theta2 = float(aa @ aa)
    if theta2 < 1e-16:  # series: exact to double precision at this size
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = np.sqrt(theta2)
        a, b = np.sin(theta) / theta, 2.0 * np.sin(0.5 * theta) ** 2 / theta2  # no 1 - cos cancellation
    k = _skew(aa)
    return np.eye(3) + a * k + b * (k @ k)


def quaternion_to_matrix(q) -> np.ndarray:
    """Quaternion (4,) w, x, y, z (any non-zero length) -> rotation matrix (3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise DdfhoError(f"quaternion {q.tolist()} has zero length or is not finite; give a unit rotation")
    w, x, y, z = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(m) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion (4,) w, x, y, z with w >= 0 (Shepperd)."""
    r = np.asarray(m, dtype=np.float64)
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [s / 4, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4]
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quaternion_to_axis_angle(q) -> np.ndarray:
    """Quaternion (4,) w, x, y, z -> axis-angle (3,), angle in [0, pi]."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    v = q[1:]
    n = np.linalg.norm(v)
    if n < 1e-12:  # angle ~ 2 n / w; w ~ 1 here
        return 2.0 * v / q[0]
    return v * (2.0 * np.arctan2(n, q[0]) / n)


def axis_angle_to_quaternion(aa) -> np.ndarray:
    """Axis-angle (3,) radians -> unit quaternion (4,) w, x, y, z."""
    aa = np.asarray(aa, dtype=np.float64)
    theta = np.linalg.norm(aa)
    half = 0.5 - theta * theta / 48.0 if theta < 1e-6 else np.sin(theta / 2) / theta
    return np.concatenate([[np.cos(theta / 2)], aa * half])


def matrix_to_axis_angle(m) -> np.ndarray:
    """Rotation matrix (3, 3) -> axis-angle (3,), angle in [0, pi]."""
    return quaternion_to_axis_angle(matrix_to_quaternion(m))
