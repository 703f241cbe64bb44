"""Rotation conversions: axis-angle, rotation matrix, unit quaternion.

* Axis-angle ``aa`` (..., 3): direction = rotation axis, norm = angle in radians
  (right-hand rule), as used by MANO's ``global_orient`` and pose.
* Rotation matrix (..., 3, 3) acts on column vectors: ``x' = R @ x``.
* Quaternions are (..., 4) in **w, x, y, z** order (Blender's order), unit norm.

All functions are batched over any leading dims and differentiable; the small-angle
branches use Taylor series selected with :func:`torch.where` so values *and*
gradients stay finite at zero rotation.
"""

from __future__ import annotations

import torch

from ddfho.geometry._checks import check_last

# Below this squared angle (rad^2) the Taylor branches are used. With terms up to
# theta^4 their truncation error at theta = 1e-2 is ~1e-16, so one threshold serves
# float32 and float64.
_SMALL_SQ = 1e-4


def skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrix: ``skew(v) @ x == cross(v, x)``. (..., 3) -> (..., 3, 3)."""
    check_last(v, "v", 3)
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        (torch.stack((o, -z, y), -1), torch.stack((z, o, -x), -1), torch.stack((-y, x, o), -1)),
        -2,
    )


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula. ``aa`` (..., 3) radians -> rotation matrix (..., 3, 3).

    ``R = I + A K + B K^2`` with ``K = skew(aa)``, ``A = sin(t)/t``,
    ``B = (1 - cos t)/t^2 = 2 sin^2(t/2)/t^2`` (the stable form); Taylor series
    near ``t = 0`` so the gradient at zero is finite (it is ``d R = skew(d aa)``).
    """
    check_last(aa, "axis-angle", 3)
    th2 = (aa * aa).sum(-1)
    small = th2 < _SMALL_SQ
    th = torch.sqrt(torch.where(small, torch.ones_like(th2), th2))
    a_big = torch.sin(th) / th
    b_big = 2.0 * torch.sin(0.5 * th) ** 2 / (th * th)
    a_small = 1.0 - th2 / 6.0 + th2 * th2 / 120.0
    b_small = 0.5 - th2 / 24.0 + th2 * th2 / 720.0
    a = torch.where(small, a_small, a_big)[..., None, None]
    b = torch.where(small, b_small, b_big)[..., None, None]
    k = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(k.shape)
    return eye + a * k + b * (k @ k)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (..., 4) [w, x, y, z] -> rotation matrix (..., 3, 3).

    The quaternion is normalised first, so any non-zero scale is accepted.
    """
    check_last(q, "quaternion", 4)
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    r = torch.stack(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ),
        -1,
    )
    return r.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix (..., 3, 3) -> unit quaternion (..., 4) [w, x, y, z], w >= 0.

    Shepperd's method: of the four algebraically equal formulas the one with the
    largest denominator is used, so it is accurate for every rotation, including
    angles near pi.
    """
    check_last(R, "rotation matrix", 3, 3)
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # 4*w^2, 4*x^2, 4*y^2, 4*z^2 (up to rounding)
    four_sq = torch.stack(
        (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), -1
    )
    # Candidate i is 4 * q * q_i, i.e. q scaled by 4 q_i: normalise after choosing.
    cands = torch.stack(
        (
            torch.stack((four_sq[..., 0], m21 - m12, m02 - m20, m10 - m01), -1),
            torch.stack((m21 - m12, four_sq[..., 1], m10 + m01, m02 + m20), -1),
            torch.stack((m02 - m20, m10 + m01, four_sq[..., 2], m12 + m21), -1),
            torch.stack((m10 - m01, m02 + m20, m12 + m21, four_sq[..., 3]), -1),
        ),
        -2,
    )  # (..., 4 candidates, 4)
    best = four_sq.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4)))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """Quaternion (..., 4) [w, x, y, z] -> axis-angle (..., 3), angle in [0, pi].

    ``q`` and ``-q`` give the same result (the shorter rotation is returned).
    """
    check_last(q, "quaternion", 4)
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[..., :1] < 0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    n2 = (v * v).sum(-1)
    small = n2 < _SMALL_SQ
    n = torch.sqrt(torch.where(small, torch.ones_like(n2), n2))
    factor_big = 2.0 * torch.atan2(n, w) / n
    # 2 atan(n / w) / n for small n, with w = sqrt(1 - n^2) > 0.99
    r2 = n2 / (w * w)
    factor_small = (2.0 / w) * (1.0 - r2 / 3.0 + r2 * r2 / 5.0)
    return v * torch.where(small, factor_small, factor_big)[..., None]


def axis_angle_to_quaternion(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle (..., 3) radians -> unit quaternion (..., 4) [w, x, y, z]."""
    check_last(aa, "axis-angle", 3)
    th2 = (aa * aa).sum(-1)
    small = th2 < _SMALL_SQ
    th = torch.sqrt(torch.where(small, torch.ones_like(th2), th2))
    s_big = torch.sin(0.5 * th) / th
    s_small = 0.5 - th2 / 48.0 + th2 * th2 / 3840.0
    s = torch.where(small, s_small, s_big)
    w = torch.where(small, 1.0 - th2 / 8.0 + th2 * th2 / 384.0, torch.cos(0.5 * th))
    return torch.cat((w[..., None], aa * s[..., None]), -1)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix (..., 3, 3) -> axis-angle (..., 3), angle in [0, pi].

    Goes through :func:`matrix_to_quaternion`, so it stays accurate near pi (where
    the axis of ``R - R^T`` vanishes). At exactly pi the sign of the axis is
    arbitrary (both describe the same rotation).
    """
    return quaternion_to_axis_angle(matrix_to_quaternion(R))
