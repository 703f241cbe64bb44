"""A tiny rendered dataset and the test config, shared by the training tests."""

import pytest

from ddfho.config import load_config
from ddfho.synth.runner import run_synth
from ddfho.synth.settings import SynthSettings


@pytest.fixture(scope="session")
def train_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("train") / "ds"
    settings = SynthSettings(seed=21, width=64, height=64, focal=120.0, samples=2, rays=4000, grasps_per_object=1)
    run_synth(root, settings, num=4, progress=False)
    return root


@pytest.fixture()
def test_cfg():
    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "test.yaml")
    cfg.train.max_steps = 4
    cfg.train.checkpoint_every = 2
    cfg.train.batch_size = 2
    cfg.data.rays_per_object = 256
    cfg.data.sym_pairs_per_object = 32
    return cfg
