"""The open hand comes from one shipped file on every machine."""

import numpy as np
import pytest
import torch

from ddfho.errors import DdfhoError
from ddfho.hand import open_hand, rig_asset


def test_open_hand_is_the_shipped_rig_asset(hand64):
    asset = rig_asset.load_rig_asset()
    np.testing.assert_array_equal(hand64.v_template.numpy(), asset["vertices"].astype(np.float64))
    np.testing.assert_array_equal(hand64.faces.numpy(), asset["faces"])
    np.testing.assert_array_equal(hand64.weights.numpy(), asset["weights"].astype(np.float64))
    joints = torch.cat([hand64.j_template, hand64.tip_rest]).numpy()
    np.testing.assert_array_equal(joints, asset["joints"])
    assert hand64.v_template.dtype == torch.float64 and open_hand().v_template.dtype == torch.float32


def test_damaged_rig_asset_gives_one_line_error(tmp_path):
    bad = tmp_path / "open_hand_rig.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(DdfhoError, match="cannot read the hand rig asset .*reinstall ddfho") as info:
        rig_asset.load_rig_asset(bad)
    assert "\n" not in str(info.value)
