"""Rotations, hand frame and normalised frame."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from ddfho.errors import DdfhoError
from ddfho.geometry import rotations_numpy as nrot
from ddfho.geometry import (
    CENTER_OFFSET,
    NORMALISED_SCALE,
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    hand_to_normalised,
    hand_to_normalised_directions,
    hand_to_normalised_distance,
    hand_to_world,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    normalised_center,
    normalised_to_hand,
    normalised_to_hand_distance,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
    transform_directions,
    transform_points,
    world_to_hand,
)

D = torch.float64


def _axis_angles(gen, n, max_angle=math.pi - 1e-3):
    axis = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen, dtype=D), dim=-1)
    angle = torch.rand(n, 1, generator=gen, dtype=D) * max_angle
    return axis * angle


def test_axis_angle_matches_scipy_and_round_trips():
    gen = torch.Generator().manual_seed(0)
    aa = torch.cat([
        _axis_angles(gen, 200),
        _axis_angles(gen, 20, 1e-3),  # Taylor branch region
        torch.tensor([[1e-9, 0, 0], [0, 0, 0], [0, 0.009, 0.001]], dtype=D),
    ])
    R = axis_angle_to_matrix(aa)
    ref = torch.from_numpy(Rotation.from_rotvec(aa.numpy()).as_matrix())
    assert torch.allclose(R, ref, atol=1e-12)
    assert torch.allclose(matrix_to_axis_angle(R), aa, atol=1e-9)
    q = axis_angle_to_quaternion(aa)
    assert torch.allclose(quaternion_to_matrix(q), R, atol=1e-12)
    assert torch.allclose(quaternion_to_axis_angle(q), aa, atol=1e-10)
    assert torch.allclose(matrix_to_quaternion(R), q, atol=1e-10)
    # float32 stays accurate too (stable formulas, no 1 - cos cancellation)
    R32 = axis_angle_to_matrix(aa.float())
    assert torch.allclose(R32.double(), R, atol=1e-6)


def test_matrix_to_axis_angle_near_pi():
    gen = torch.Generator().manual_seed(1)
    axis = torch.nn.functional.normalize(torch.randn(50, 3, generator=gen, dtype=D), dim=-1)
    for angle in (math.pi, math.pi - 1e-7, math.pi - 1e-4):
        R = axis_angle_to_matrix(axis * angle)
        aa = matrix_to_axis_angle(R)
        assert torch.allclose(aa.norm(dim=-1), torch.full((50,), angle, dtype=D), atol=1e-7)
        assert torch.allclose(axis_angle_to_matrix(aa), R, atol=1e-9)


def test_axis_angle_gradient_finite_at_zero():
    zero = torch.zeros(3, dtype=D, requires_grad=True)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (zero,))
    R = axis_angle_to_matrix(zero)
    (R * torch.randn(3, 3, dtype=D)).sum().backward()
    assert torch.isfinite(zero.grad).all()
    # dR/daa at 0 is skew: d/daa_x R[2, 1] = 1
    x = torch.zeros(3, dtype=D, requires_grad=True)
    axis_angle_to_matrix(x)[2, 1].backward()
    assert torch.allclose(x.grad, torch.tensor([1.0, 0, 0], dtype=D))
    for v in ([1e-5, 0, 0], [0.3, -0.2, 0.9], [0.005, 0.006, 0.0]):
        assert torch.autograd.gradcheck(axis_angle_to_matrix, (torch.tensor(v, dtype=D, requires_grad=True),))
    q = torch.tensor([1.0, 0, 0, 0], dtype=D, requires_grad=True)
    quaternion_to_axis_angle(q).sum().backward()
    assert torch.isfinite(q.grad).all()


def test_hand_to_world_is_mano_global_transform():
    gen = torch.Generator().manual_seed(2)
    B, N = 4, 30
    go = _axis_angles(gen, B)
    transl = torch.randn(B, 3, generator=gen, dtype=D)
    j0 = torch.randn(B, 3, generator=gen, dtype=D) * 0.1
    x = torch.randn(B, N, 3, generator=gen, dtype=D) * 0.1
    T = hand_to_world(go, transl, j0)
    assert T.shape == (B, 4, 4)
    Rg = axis_angle_to_matrix(go)
    expected = ((x - j0[:, None]) @ Rg.transpose(-1, -2)) + j0[:, None] + transl[:, None]
    xw = transform_points(T, x)
    assert torch.allclose(xw, expected, atol=1e-12)
    assert torch.allclose(transform_points(world_to_hand(go, transl, j0), xw), x, atol=1e-12)
    d = torch.nn.functional.normalize(torch.randn(B, N, 3, generator=gen, dtype=D), dim=-1)
    dw = transform_directions(T, d)
    assert torch.allclose(dw, d @ Rg.transpose(-1, -2), atol=1e-12)
    assert torch.allclose(dw.norm(dim=-1), torch.ones(B, N, dtype=D))
    with pytest.raises(DdfhoError, match="points axis"):
        transform_points(T[0], x[0, 0])


def test_normalised_frame_round_trip_and_values():
    gen = torch.Generator().manual_seed(3)
    B, N = 3, 40
    mcp = torch.randn(B, 3, generator=gen, dtype=D) * 0.05
    c = normalised_center(mcp)
    assert torch.allclose(c, mcp + torch.tensor(CENTER_OFFSET, dtype=D))
    x = torch.randn(B, N, 3, generator=gen, dtype=D) * 0.1
    xn = hand_to_normalised(x, c)
    assert torch.allclose(normalised_to_hand(xn, c), x, atol=1e-14)
    # the index MCP sits at (0, 0.08 / 0.2, 0) = (0, 0.4, 0) in the normalised frame
    assert torch.allclose(hand_to_normalised(mcp[:, None], c)[:, 0], torch.tensor([0.0, 0.4, 0.0], dtype=D).expand(B, 3))
    # distances scale by 1 / 0.2, directions are unchanged and unit
    dh = (x[:, 1] - x[:, 0]).norm(dim=-1)
    dn = (xn[:, 1] - xn[:, 0]).norm(dim=-1)
    assert torch.allclose(hand_to_normalised_distance(dh), dn) and NORMALISED_SCALE == 0.2
    assert torch.allclose(normalised_to_hand_distance(dn), dh)
    d = torch.randn(B, N, 3, generator=gen, dtype=D)
    dn_dir = hand_to_normalised_directions(d)
    assert torch.allclose(dn_dir.norm(dim=-1), torch.ones(B, N, dtype=D))
    assert torch.allclose(torch.linalg.cross(dn_dir, d).norm(dim=-1), torch.zeros(B, N, dtype=D), atol=1e-12)
    # a ray point maps consistently: P + s d  ->  P_n + (s / 0.2) d
    s = torch.rand(B, N, generator=gen, dtype=D)
    pts = x + s[..., None] * dn_dir
    assert torch.allclose(hand_to_normalised(pts, c), xn + hand_to_normalised_distance(s)[..., None] * dn_dir, atol=1e-12)


def test_numpy_rotations_match_the_torch_ones():
    """The torch-free single-rotation twin (used inside Blender and by the dataset
    readers) agrees with the batched torch functions, near zero and at pi included."""
    rng = np.random.default_rng(0)
    for aa in [*rng.normal(size=(20, 3)), np.zeros(3), np.array([np.pi, 0, 0]), np.array([0, 1e-9, 0]),
               np.array([3e-5, -2e-5, 1e-5])]:
        mat = nrot.axis_angle_to_matrix(aa)
        np.testing.assert_allclose(mat, axis_angle_to_matrix(torch.as_tensor(aa)).numpy(), atol=1e-12)
        q = nrot.matrix_to_quaternion(mat)
        np.testing.assert_allclose(q, matrix_to_quaternion(torch.as_tensor(mat)).numpy(), atol=1e-12)
        np.testing.assert_allclose(nrot.quaternion_to_matrix(q), mat, atol=1e-12)
        np.testing.assert_allclose(nrot.quaternion_to_matrix(nrot.axis_angle_to_quaternion(aa)), mat, atol=1e-12)
        np.testing.assert_allclose(nrot.axis_angle_to_matrix(nrot.matrix_to_axis_angle(mat)), mat, atol=1e-12)
        if np.linalg.norm(aa) < np.pi - 1e-6:
            np.testing.assert_allclose(nrot.matrix_to_axis_angle(mat), aa, atol=1e-12)
            np.testing.assert_allclose(nrot.quaternion_to_axis_angle(q),
                                       quaternion_to_axis_angle(torch.as_tensor(q)).numpy(), atol=1e-12)
    with pytest.raises(DdfhoError, match="zero length"):
        nrot.quaternion_to_matrix(np.zeros(4))
