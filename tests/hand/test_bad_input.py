"""Wrong shapes and NaNs give one clear DdfhoError, not a traceback from torch."""

import math

import pytest
import torch

from ddfho.errors import DdfhoError
from ddfho.hand import preset_pose


@pytest.mark.parametrize("kwargs, message", [
    ({"pose": torch.zeros(44)}, r"pose has shape \(44,\), expected \(B, 45\)"),
    ({"pose": torch.zeros(2, 48)}, "global_orient"),
    ({"global_orient": torch.zeros(4)}, "global_orient has shape"),
    ({"transl": torch.zeros(2, 2, 3)}, "transl has shape"),
    ({"pose": torch.full((45,), math.nan)}, "NaN"),
    ({"transl": torch.tensor([0.0, math.inf, 0.0])}, "NaN or infinite"),
    ({"pose": torch.zeros(3, 45), "transl": torch.zeros(2, 3)}, "batch size"),
    ({"betas": torch.zeros(10)}, "no shape space"),
])
def test_bad_pose_inputs(hand32, kwargs, message):
    with pytest.raises(DdfhoError, match=message):
        hand32(**kwargs)


def test_lists_and_arrays_are_accepted(hand32):
    out = hand32(pose=list(preset_pose("fist")), transl=[0.0, 0.0, 0.5])
    assert out.vertices.shape == (1, len(hand32.v_template), 3)
    assert out.vertices.dtype == torch.float32


def test_unknown_preset():
    with pytest.raises(DdfhoError, match="choose one of: flat, relaxed, fist"):
        preset_pose("thumbs_up")
