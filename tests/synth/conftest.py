"""A tiny dataset rendered once for the synth tests (64x64, 2 Cycles samples, 4000 rays)."""

import pytest

from ddfho.synth.runner import run_synth
from ddfho.synth.settings import SynthSettings

FAST = dict(width=64, height=64, focal=120.0, samples=2, rays=4000, mirrored_pairs=256)


def fast_settings(**kw) -> SynthSettings:
    return SynthSettings(**{**FAST, **kw})


@pytest.fixture(name="fast_settings")
def fast_settings_fixture():
    """Factory of fast settings (keyword overrides)."""
    return fast_settings


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "ds"
    report = run_synth(root, fast_settings(seed=7), num=4, progress=False)
    return root, report
