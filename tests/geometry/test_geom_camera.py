"""Camera: projection, pixel-centre convention, grid_sample coordinates, extrinsics."""

import math

import pytest
import torch
import torch.nn.functional as F

from ddfho.errors import DdfhoError
from ddfho.geometry import (
    Camera,
    backproject,
    camera_center,
    camera_to_world,
    grid_to_pixel,
    in_image,
    intrinsics,
    invert_transform,
    make_transform,
    pixel_to_grid,
    project,
    split_transform,
    world_to_camera,
)
from ddfho.geometry.rotations import axis_angle_to_matrix

D = torch.float64


def _rand_rotation(gen, *shape):
    aa = torch.randn(*shape, 3, generator=gen, dtype=D)
    return axis_angle_to_matrix(aa)


def test_intrinsics_layout_and_projection_value():
    K = intrinsics(500.0, 450.0, 159.5, 119.5)
    assert K.shape == (3, 3)
    assert torch.equal(K, torch.tensor([[500.0, 0, 159.5], [0, 450.0, 119.5], [0, 0, 1]], dtype=K.dtype))
    # A point on the optical axis lands on the principal point; x right / y down.
    p = torch.tensor([[0.0, 0.0, 2.0], [0.1, 0.2, 2.0]])
    uv, z = project(p, K, return_depth=True)
    assert torch.allclose(uv[0], torch.tensor([159.5, 119.5]))
    assert torch.allclose(uv[1], torch.tensor([159.5 + 500 * 0.05, 119.5 + 450 * 0.1]))
    assert torch.equal(z, p[:, 2])
    # batched intrinsics
    Kb = intrinsics(torch.tensor([1.0, 2.0]), 3.0, 4.0, 5.0)
    assert Kb.shape == (2, 3, 3) and Kb[1, 0, 0] == 2.0


def test_project_backproject_round_trip_batched():
    gen = torch.Generator().manual_seed(0)
    B, N = 3, 50
    K = torch.stack([intrinsics(400.0 + 50 * i, 410.0 + 40 * i, 120.0 + i, 130.0 - i) for i in range(B)]).to(D)
    pts = torch.randn(B, N, 3, generator=gen, dtype=D) * 0.3
    pts[..., 2] = pts[..., 2].abs() + 0.2
    uv, z = project(pts, K[:, None], return_depth=True)
    assert uv.shape == (B, N, 2) and z.shape == (B, N)
    back = backproject(uv, z, K[:, None])
    assert torch.allclose(back, pts, atol=1e-12)
    # and the other way: pixels -> 3-D -> pixels
    pix = torch.rand(B, N, 2, generator=gen, dtype=D) * 256 - 0.5
    depth = torch.rand(B, N, generator=gen, dtype=D) + 0.1
    assert torch.allclose(project(backproject(pix, depth, K[:, None]), K[:, None]), pix, atol=1e-9)


def test_pixel_grid_round_trip_and_edges():
    W, H = 7, 5
    pix = torch.rand(100, 2, dtype=D) * torch.tensor([W, H], dtype=D) - 0.5
    assert torch.allclose(grid_to_pixel(pixel_to_grid(pix, W, H), W, H), pix, atol=1e-12)
    corners = torch.tensor([[-0.5, -0.5], [W - 0.5, H - 0.5], [(W - 1) / 2, (H - 1) / 2]], dtype=D)
    g = pixel_to_grid(corners, W, H)
    assert torch.allclose(g, torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]], dtype=D))
    assert in_image(corners, W, H).tolist() == [True, False, True]


@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
def test_grid_sample_at_pixel_centres_returns_the_pixel(mode):
    """The feature sampler reads image[v, u] at integer pixel (u, v) (align_corners=False)."""
    W, H, C = 6, 4, 3
    img = torch.randn(1, C, H, W, dtype=D)
    v, u = torch.meshgrid(torch.arange(H, dtype=D), torch.arange(W, dtype=D), indexing="ij")
    pix = torch.stack((u, v), -1)  # (H, W, 2) as (u, v)
    grid = pixel_to_grid(pix, W, H)[None]
    out = F.grid_sample(img, grid, mode=mode, align_corners=False)
    assert torch.allclose(out, img, atol=1e-12)
    # a point between two pixel centres is their average (bilinear)
    mid = pixel_to_grid(torch.tensor([[[2.5, 1.0]]], dtype=D), W, H)[None]
    val = F.grid_sample(img, mid, mode="bilinear", align_corners=False)[0, :, 0, 0]
    assert torch.allclose(val, 0.5 * (img[0, :, 1, 2] + img[0, :, 1, 3]), atol=1e-12)


def test_projection_pixel_convention_with_centred_principal_point():
    """A centred principal point is ((W-1)/2, (H-1)/2): the optical axis hits the image centre."""
    W, H = 4, 2
    K = intrinsics(10.0, 10.0, (W - 1) / 2, (H - 1) / 2)
    uv = project(torch.tensor([0.0, 0.0, 1.0]), K)
    g = pixel_to_grid(uv, W, H)
    assert torch.allclose(g, torch.zeros(2))


def test_extrinsics_round_trip_and_camera():
    gen = torch.Generator().manual_seed(1)
    R = _rand_rotation(gen, 4)
    t = torch.randn(4, 3, generator=gen, dtype=D)
    x = torch.randn(4, 10, 3, generator=gen, dtype=D)
    xc = world_to_camera(x, R[:, None], t[:, None])
    assert torch.allclose(camera_to_world(xc, R[:, None], t[:, None]), x, atol=1e-12)
    T = make_transform(R, t)
    assert T.shape == (4, 4, 4)
    R2, t2 = split_transform(T)
    assert torch.equal(R2, R) and torch.equal(t2, t)
    Ti = invert_transform(T)
    assert torch.allclose(T @ Ti, torch.eye(4, dtype=D).expand(4, 4, 4), atol=1e-12)
    # the camera centre maps to the camera-frame origin
    C = camera_center(R, t)
    assert torch.allclose(world_to_camera(C, R, t), torch.zeros(4, 3, dtype=D), atol=1e-12)

    cam = Camera(intrinsics(300.0, 300.0, 99.5, 79.5).to(D), R[0], t[0], 200, 160)
    assert torch.allclose(cam.center, C[0])
    uv, z = cam.project(x[0], return_depth=True)
    assert torch.allclose(uv, project(xc[0], cam.K), atol=1e-12)
    assert torch.allclose(cam.extrinsic, T[0])
    assert cam.to(torch.float32).K.dtype == torch.float32


def test_bad_inputs_raise_ddfho_error():
    K = intrinsics(1.0, 1.0, 0.0, 0.0)
    with pytest.raises(DdfhoError, match="expected"):
        project(torch.zeros(5, 2), K)
    with pytest.raises(DdfhoError, match="K has shape"):
        project(torch.ones(5, 3), torch.eye(4))
    with pytest.raises(DdfhoError, match="NaN"):
        Camera(K, torch.eye(3), torch.tensor([0.0, math.nan, 0.0]), 10, 10)
    with pytest.raises(DdfhoError, match="not positive"):
        Camera(K, torch.eye(3), torch.zeros(3), 0, 10)


def test_geometry_never_imports_bpy():
    """The worker process uses ddfho.geometry without Blender."""
    import subprocess
    import sys

    code = "import sys, ddfho.geometry; assert 'bpy' not in sys.modules, 'bpy imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
