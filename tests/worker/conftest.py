"""A tiny checkpoint (configs/test.yaml), a synthetic photo and request, and fake
interpreters, shared by the worker tests."""

import os
import stat
from pathlib import Path

import numpy as np
import pytest

from tests.fixed_models import fixed_checkpoint

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("checkpoints")
    corrupt = root / "corrupt.pt"
    corrupt.write_bytes(b"\x00 not a checkpoint")
    return {"good": fixed_checkpoint(root / "good.pt", depth=0.85), "empty": fixed_checkpoint(root / "empty.pt", hit=False),
            "corrupt": corrupt, "missing": root / "missing.pt"}


@pytest.fixture(scope="session")
def photo(tmp_path_factory):
    """A 128 x 96 noise image; the hand 0.5 m in front of the camera."""
    from PIL import Image

    path = tmp_path_factory.mktemp("photo") / "photo.png"
    pixels = (np.random.default_rng(0).random((96, 128, 3)) * 255).astype(np.uint8)
    Image.fromarray(pixels).save(path)
    return path


@pytest.fixture()
def make_request(tmp_path, checkpoints, photo):
    def make(checkpoint="good", **overrides) -> dict:
        request = {
            "image": str(photo), "K": [[120.0, 0.0, 64.0], [0.0, 120.0, 48.0], [0.0, 0.0, 1.0]], "image_size": [128, 96],
            "hand": {"global_orient": [np.pi, 0.0, 0.0], "pose": [0.0] * 45, "transl": [0.0, 0.0, 0.5],
                     "side": "right"},
            "checkpoint": str(checkpoints[checkpoint]), "quality": "draft", "device": "cpu",
            "output": str(tmp_path / "out" / "mesh.npz"),
        }
        request.update(overrides)
        return request

    return make


@pytest.fixture(scope="session")
def domain_ball():
    """domain_ball(hand) -> (centre (3,), radius) of the hand's reconstruction domain in
    the OpenCV camera frame, metres, from the library's inputs (configs/test.yaml)."""
    from ddfho.config import load_config
    from ddfho.data import batch as keys
    from ddfho.recon.inputs import inference_item

    cfg = load_config(ROOT / "configs" / "test.yaml")

    def ball(hand: dict):
        K = np.array([[120.0, 0, 64], [0, 120.0, 48], [0, 0, 1]])  # the domain does not depend on K
        item, _ = inference_item(np.zeros((96, 128, 3), np.uint8), K, dict(hand), cfg)
        n2c = item[keys.NORM_TO_CAM].double().numpy()
        return n2c[:3, 3], float(np.linalg.norm(n2c[:3, 0]))

    return ball


@pytest.fixture()
def fake_python(tmp_path):
    """fake_python(body) -> path of an executable shell script standing in for python."""

    def make(body: str, name: str = "python") -> str:
        path = tmp_path / "fake" / name
        path.parent.mkdir(exist_ok=True)
        path.write_text("#!/bin/sh\n" + body + "\n")
        path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        return str(path)

    make.folder = tmp_path / "fake"
    make.folder.mkdir(exist_ok=True)
    return make


@pytest.fixture(autouse=True)
def _isolated_config(tmp_path, monkeypatch):
    """Never read or write the user's worker registration."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.delenv("DDFHO_WORKER_PYTHON", raising=False)
    os.environ.pop("PYTHONHOME", None)
