"""The shipped default model and sample inputs, as a new user first meets them:
``ddfho reconstruct --example NAME`` with no checkpoint, the worker (and so the
Blender add-on) with no checkpoint, and ``ddfho model info``.

The bounds are modest on purpose: they catch a missing, damaged or wrong model (an
untrained one scores about 0 at 10 mm), not a few points of accuracy, which
docs/BENCHMARKS.md measures on the whole test split.
"""

import json
import subprocess
import sys

import numpy as np
import trimesh

from ddfho.cli import main
from ddfho.default_model import default_checkpoint
from ddfho.examples import example, list_examples
from ddfho.metrics import evaluate_points, sample_surface

SHIPPED_EXAMPLES = ["bottle", "camera", "can", "knife"]
#: Draft-quality mesh F@10mm of the shipped model (224,000 samples seen in the long run,
#: 2026-12-24), Poisson meshing: bottle 0.72, camera 0.60, can 0.87, knife 0.56 (mean 0.69; the
#: models of 163,352 and 134,856 samples seen score the same mean on these four); the
#: model of 94,672 samples seen: 0.65, 0.58, 0.86, 0.46 (mean 0.64, below the mean bound); the
#: step-6,600 model: 0.64, 0.52, 0.90, 0.44; the step-4,400 model: 0.64, 0.51, 0.88, 0.48; the
#: first default model (step 1,400, its depth fusion) scored 0.22, 0.31, 0.63, 0.09 (mean
#: 0.31) and fails both bounds. A stand-in that
#: puts a hand-sized blob in the hand's domain (tests/fixed_models.py) scores at most 0.17
#: on one and 0.09 on average.
CAN_F10_BOUND = 0.72
MEAN_F10_BOUND = 0.66


def _scores(mesh_path, name):
    pred = trimesh.load(mesh_path, force="mesh")
    gt = trimesh.load(example(name).ground_truth, force="mesh")
    assert len(pred.faces) > 100, f"{name}: {len(pred.faces)} faces"
    return evaluate_points(sample_surface(pred.vertices, pred.faces, n=10000, seed=0),
                           sample_surface(gt.vertices, gt.faces, n=10000, seed=0))


def test_the_default_model_and_the_examples_ship():
    ck = default_checkpoint()
    assert ck is not None, "core/ddfho/models/default.pt is missing"
    assert ck.stat().st_size < 30e6
    assert list_examples() == SHIPPED_EXAMPLES
    for name in SHIPPED_EXAMPLES:
        assert example(name).info["split"] == "test"  # never seen in training


def test_reconstruct_an_example_with_the_default_model(tmp_path):
    out = tmp_path / "can.glb"
    subprocess.run([sys.executable, "-m", "ddfho.cli", "reconstruct", "--example", "can", "--quality", "draft",
                    "-o", str(out), "--quiet"], check=True, timeout=300)
    scores = _scores(out, "can")  # both in the camera frame
    assert scores["f@10mm"] > CAN_F10_BOUND, scores


def test_every_example_gives_a_mesh_near_its_true_object(tmp_path):
    from ddfho.recon.photo import reconstruct_photo

    f10 = {}
    for name in SHIPPED_EXAMPLES:
        ex = example(name)
        mesh = reconstruct_photo(ex.image, ex.hand, ex.camera, None, tmp_path / f"{name}.ply", quality="draft",
                                 progress=False)
        f10[name] = _scores(mesh, name)["f@10mm"]
    assert np.mean(list(f10.values())) > MEAN_F10_BOUND, f10


def test_the_worker_uses_the_default_model_when_given_no_checkpoint(tmp_path):
    from ddfho.worker.client import WorkerClient

    ex = example("can")
    camera = json.loads(ex.camera.read_text())
    request = {"image": str(ex.image), "K": camera["K"], "image_size": [camera["width"], camera["height"]],
               "hand": json.loads(ex.hand.read_text()), "checkpoint": None, "quality": "draft", "device": "cpu",
               "output": str(tmp_path / "mesh.npz"), "export": str(tmp_path / "can.ply")}
    final = WorkerClient(sys.executable, request).start().wait(300)
    assert final is not None and final["type"] == "result", final
    with np.load(tmp_path / "mesh.npz") as mesh:
        assert len(mesh["faces"]) > 100
    assert _scores(tmp_path / "can.ply", "can")["f@10mm"] > CAN_F10_BOUND


def test_model_info_tells_how_the_default_model_was_trained(capsys):
    assert main(["model", "info"]) == 0
    out = capsys.readouterr().out
    assert "default.pt" in out and "model: ddf, resnet18" in out
    assert "command: ddfho train --config configs/cpu.yaml" in out
    assert "data: ddfho synth" in out and "train_seconds:" in out
    assert "samples seen" in out  # the campaign's budget is stated in samples seen
