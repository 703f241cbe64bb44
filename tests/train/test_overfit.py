"""Both methods can fit a handful of objects: trained on 8 rendered samples, each
reconstructs those samples with F@10mm >= 0.8 (slow: several minutes on 2 cores;
`make test-slow`, which CI runs)."""

import pytest

from ddfho.config import Config
from ddfho.evaluate import evaluate
from ddfho.synth.runner import run_synth
from ddfho.synth.settings import SynthSettings
from ddfho.train import train

pytestmark = [pytest.mark.slow, pytest.mark.bpy]

OVERFIT = {
    "model": {"encoder": "resnet18", "pyramid_levels": 3, "feature_dim": 32, "mlp_width": 128,
              "pe_freqs_origin": 6, "pe_freqs_dir": 3, "rfa_points": 4},
    "data": {"image_size": 64, "rays_per_object": 2048, "sym_pairs_per_object": 128, "crop_jitter": 0.0,
             "color_jitter": 0.0},
    "train": {"batch_size": 8, "lr": 1e-3, "epochs": 100000, "checkpoint_every": 1000, "validate_every": 100000,
              "val_samples": 0, "num_workers": 0, "amp": False},
}


@pytest.fixture(scope="module")
def eight_samples(tmp_path_factory):
    root = tmp_path_factory.mktemp("overfit") / "ds"
    settings = SynthSettings(seed=11, width=128, height=128, focal=240.0, samples=4, rays=20000,
                             grasps_per_object=1)
    run_synth(root, settings, num=8, progress=False)
    return root


@pytest.mark.parametrize("kind, steps", [("ddf", 700), ("sdf", 300)])
def test_overfits_eight_samples(eight_samples, tmp_path, kind, steps):
    d = {**OVERFIT, "name": f"overfit-{kind}", "model": {**OVERFIT["model"], "kind": kind},
         "train": {**OVERFIT["train"], "max_steps": steps}}
    cfg = Config.from_dict(d)
    train(cfg, eight_samples, tmp_path / "run", progress=False)
    result = evaluate(tmp_path / "run" / "checkpoints" / "last.pt", eight_samples, tmp_path / "eval", split="train",
                      quality="draft", progress=False)
    overall = result["summary"]["mesh"]["overall"]
    assert result["samples"] == 8
    assert overall["f@10mm"] >= 0.8, overall
