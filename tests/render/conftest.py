"""Fixtures for the render tests."""

import numpy as np
import pytest


@pytest.fixture(scope="session")
def K128():
    return np.array([[220.0, 0.0, 63.5], [0.0, 220.0, 63.5], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="session")
def posed_hand():
    """The open hand, slightly curled, palm towards the camera, centred at z = 0.5 m
    (camera frame); returns (vertices, faces)."""
    import torch

    from ddfho.hand import open_hand, preset_pose

    hand = open_hand(torch.float64)
    pose = torch.as_tensor(preset_pose("relaxed"), dtype=torch.float64).reshape(1, 45)
    # palm (hand -y) towards the camera (camera -z): rotate +90 deg about x
    go = torch.tensor([[np.pi / 2, 0.0, 0.0]], dtype=torch.float64)
    out = hand(pose=pose, global_orient=go, transl=torch.zeros(1, 3, dtype=torch.float64))
    v = out.vertices[0].numpy()
    v = v - 0.5 * (v.min(0) + v.max(0)) + np.array([-0.03, 0.0, 0.5])
    return v, hand.faces.numpy()
