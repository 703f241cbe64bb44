"""The SDF baseline's meshing grid: the zero level set where it should be, and the
model queried only within its domain ball (where it was trained)."""

import numpy as np
import torch

from ddfho.config import load_config
from ddfho.recon.reconstruct import Reconstructor
from tests.fixed_models import ROOT


class SphereSDF(torch.nn.Module):
    """Stands in for a trained SDF model: the exact SDF of a sphere at the origin
    (normalised units), recording every point it is asked about."""

    def __init__(self, radius: float):
        super().__init__()
        self.radius = radius
        self.asked = []

    def query(self, pyramid, batch, points):  # points (1, N, 3)
        self.asked.append(points[0].clone())
        return {"sdf": points.norm(dim=-1) - self.radius}


def _surface(radius):
    cfg = load_config(ROOT / "configs" / "test.yaml", ["model.kind=sdf"])
    model = SphereSDF(radius)
    points = Reconstructor(model, cfg, quality="draft", chunk=5000)._sdf_points(None, None, None)
    return points, torch.cat(model.asked).norm(dim=-1).numpy()


def test_the_zero_level_set_is_found_on_the_surface():
    points, _ = _surface(0.5)
    r = np.linalg.norm(points, axis=1)
    assert len(points) > 1000 and np.abs(r - 0.5).max() < 0.01  # a voxel is 2/63 = 0.032


def test_only_the_domain_ball_is_queried_and_a_surface_it_cuts_is_closed_there():
    points, asked = _surface(1.3)  # the "object" fills the whole ball
    voxel = 2.0 / 63
    assert asked.max() <= 1.0 + 2 * voxel + 1e-6
    assert 0.5 < len(asked) / 64**3 < 0.6  # the ball's share of the cube (0.52) plus a voxel's shell
    r = np.linalg.norm(points, axis=1)
    assert len(points) > 1000 and r.max() <= 1.0 + 2 * voxel and r.min() > 1.0 - voxel  # the ball's own surface
