"""Fixtures for the data tests: a small config, a tiny rendered synthetic dataset."""

import pytest

from ddfho.config import Config


def small_config(**data):
    cfg = Config()
    cfg.data.image_size = 64
    cfg.data.rays_per_object = 1000
    cfg.data.sym_pairs_per_object = 64
    cfg.model.sdf_points_per_object = 512
    for k, v in data.items():
        setattr(cfg.data, k, v)
    return cfg


@pytest.fixture
def cfg():
    return small_config()


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory):
    from ddfho.synth.runner import run_synth
    from ddfho.synth.settings import SynthSettings

    root = tmp_path_factory.mktemp("data-synth") / "ds"
    s = SynthSettings(width=64, height=64, focal=120.0, samples=2, rays=4000, mirrored_pairs=256, seed=5)
    report = run_synth(root, s, num=3, progress=False)
    assert report.made
    return root
