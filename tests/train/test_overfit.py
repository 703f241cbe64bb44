"""Both methods can fit a handful of objects: trained on 8 rendered samples, each
reconstructs those samples with F@10mm >= 0.8 (slow: several minutes on 2 cores;
`make test-slow`, which CI runs)."""

from pathlib import Path

import pytest

from ddfho.config import load_config
from ddfho.evaluate import evaluate
from ddfho.synth.runner import run_synth
from ddfho.synth.settings import SynthSettings
from ddfho.train import train

pytestmark = [pytest.mark.slow, pytest.mark.bpy]

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "overfit8.yaml"


@pytest.fixture(scope="module")
def eight_samples(tmp_path_factory):
    root = tmp_path_factory.mktemp("overfit") / "ds"
    settings = SynthSettings(seed=11, width=128, height=128, focal=240.0, samples=4, rays=20000,
                             grasps_per_object=1)
    run_synth(root, settings, num=8, progress=False)
    return root


@pytest.mark.parametrize("kind, steps", [("ddf", 700), ("sdf", 300)])
def test_overfits_eight_samples(eight_samples, tmp_path, kind, steps):
    cfg = load_config(CONFIG)
    cfg.model.kind, cfg.train.max_steps, cfg.train.checkpoint_every = kind, steps, 1000
    train(cfg, eight_samples, tmp_path / "run", progress=False)
    result = evaluate(tmp_path / "run" / "checkpoints" / "last.pt", eight_samples, tmp_path / "eval", split="train",
                      quality="draft", progress=False)
    overall = result["summary"]["mesh"]["overall"]
    assert result["samples"] == 8
    assert overall["f@10mm"] >= 0.8, overall
