"""The calibrated visibility threshold: scored on analytic shapes, stored in and read from the checkpoint."""

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from ddfho.calibration import (
    DEFAULT_THRESHOLD,
    best_threshold,
    calibrate,
    ray_surface_distance,
    score_thresholds,
    store_calibration,
    summarise,
    threshold_for,
    thresholds_of,
)
from ddfho.checkpoint import export_model, load_model, read_checkpoint, save_checkpoint
from ddfho.cli import main
from ddfho.config import load_config
from ddfho.ddf import RayCaster, grid_query_rays
from ddfho.metrics import sample_surface
from ddfho.recon.reconstruct import Reconstructor

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    from ddfho.model.factory import build_model

    cfg = load_config(ROOT / "configs" / "test.yaml")
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ck") / "last.pt"
    save_checkpoint(path, model=build_model(cfg), cfg=cfg, step=3, epoch=0)
    return path


def test_reconstruction_reads_the_threshold_from_the_checkpoint(tiny_checkpoint, tmp_path, capsys):
    model, cfg = load_model(tiny_checkpoint)
    assert model.visibility_thresholds == {}
    assert Reconstructor(model, cfg, quality="draft").points_threshold == DEFAULT_THRESHOLD  # none stored
    main(["model", "info", str(tiny_checkpoint)])
    assert "visibility threshold: 0.8 (the default; not calibrated" in capsys.readouterr().out

    # a shipped (float16) model with a calibration stored: everything else stays as it was
    shipped = export_model(tiny_checkpoint, tmp_path / "shipped.pt", info={"recipe": "test"})
    record = {"visibility_threshold": {"draft": 0.93, "normal": 0.9}, "criterion": "highest mean points F@5mm",
              "split": "val", "data": "somewhere", "samples": 7}
    before = read_checkpoint(shipped)
    store_calibration(shipped, record)
    after = read_checkpoint(shipped)
    assert after["extra"]["calibration"] == record
    assert after["extra"]["exported"]["recipe"] == "test" and after["extra"]["exported"]["dtype"] == "float16"
    assert all(v.dtype == torch.float16 for v in after["model"].values() if v.is_floating_point())
    assert all(torch.equal(before["model"][k], after["model"][k]) for k in before["model"])
    assert {k: before[k] for k in before if k != "extra"}.keys() == {k: after[k] for k in after if k != "extra"}.keys()

    model, cfg = load_model(shipped)
    assert model.visibility_thresholds == {"draft": 0.93, "normal": 0.9}
    rec = Reconstructor(model, cfg, quality="draft")
    assert rec.points_threshold == 0.93  # the point cloud's; the coarse pass and the mesh keep 0.8
    assert rec.threshold == DEFAULT_THRESHOLD
    assert Reconstructor(model, cfg, quality="normal").points_threshold == 0.9
    assert Reconstructor(model, cfg, quality="high").points_threshold == 0.9  # the nearest level calibrated
    explicit = Reconstructor(model, cfg, quality="draft", threshold=0.6)  # an explicit one wins, for both
    assert explicit.points_threshold == explicit.threshold == 0.6
    # the point cloud keeps the hits above the calibrated threshold
    from types import SimpleNamespace

    rng = np.random.default_rng(0)
    o = rng.normal(0, 0.01, (400, 3))
    grids = SimpleNamespace(origins=o, directions=np.tile([0.0, 0.0, 1.0], (400, 1)))
    vis = np.where(np.arange(400) < 300, 0.95, 0.9)
    assert len(rec._points(grids, vis, np.zeros(400))) == 300
    assert len(explicit._points(grids, vis, np.zeros(400))) == 400
    main(["model", "info", str(shipped)])
    out = capsys.readouterr().out
    assert "visibility threshold: draft 0.93, normal 0.9 (7 samples), the point cloud's (calibrated on the val " \
           "split of somewhere" in out
    record["samples"] = {"draft": 7, "normal": 3}
    store_calibration(shipped, record)
    main(["model", "info", str(shipped)])
    assert "draft 0.93 (7 samples), normal 0.9 (3 samples), the point cloud's" in capsys.readouterr().out


def test_threshold_rules():
    assert thresholds_of(None) == {} and thresholds_of({"calibration": {}}) == {}
    assert thresholds_of({"calibration": {"visibility_threshold": {"draft": "0.9", "other": 1}}}) == {"draft": 0.9}
    assert threshold_for({}, "normal") == DEFAULT_THRESHOLD
    assert threshold_for({"draft": 0.9}, "high") == 0.9
    assert threshold_for({"draft": 0.9, "high": 0.95}, "normal") == 0.95  # equally near: the finer level


def test_ray_surface_distance_on_a_sphere():
    from ddfho.ddf.sampling import near_miss_rays

    rng = np.random.default_rng(0)
    n = 2000
    nrm = rng.standard_normal((n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    offsets = rng.uniform(0.0, 0.1, n)
    o, d = near_miss_rays(rng, 0.3 * nrm, nrm, offsets)
    got = ray_surface_distance(o, d, trimesh.creation.icosphere(subdivisions=5, radius=0.3), limit=0.05)
    inside = offsets < 0.048
    assert np.isfinite(got[inside]).all() and not np.isfinite(got[offsets > 0.052]).any()
    assert np.abs(got[inside] - offsets[inside]).max() < 0.003  # 0.6 mm


def test_a_halo_of_sure_near_misses_is_cut_by_the_chosen_threshold():
    """Predictions built from the truth: hits at 0.97, near misses (within 1 cm) at 0.86
    with points on their closest approach, the rest 0.1. The F-score peaks above 0.86."""
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    rays = grid_query_rays(12, 48)
    o, d = rays.origins.astype(np.float64), rays.dirs.astype(np.float64)
    hit, dist = RayCaster(ball).cast(o, d)
    near = np.zeros(len(o), bool)
    near[~hit] = np.isfinite(ray_surface_distance(o[~hit], d[~hit], ball))
    assert near.sum() > 0.2 * hit.sum()
    vis = np.where(hit, 0.97, np.where(near, 0.86, 0.1))
    pred_dist = np.where(hit, dist, -np.einsum("ij,ij->i", o, d))  # the closest approach to the centre
    n2h = np.diag([0.2, 0.2, 0.2, 1.0])  # normalised -> metres
    gt = sample_surface(ball.vertices * 0.2, ball.faces, n=12000, seed=0)
    scores = score_thresholds(o, d, vis, pred_dist, hit, near, n2h, gt)
    assert scores["0.8"]["false_near"] == near.sum() and scores["0.9"]["false_near"] == 0
    assert scores["0.9"]["true"] == hit.sum() and scores["0.99"]["true"] == 0
    assert scores["0.9"]["f@5mm"] > 0.95 > scores["0.8"]["precision@5mm"]
    table = summarise([{"category": "ball", "draft": scores}], "draft")
    assert 0.86 < best_threshold(table) < 0.97
    assert table["0.8"]["false_per_true_1cm"] == pytest.approx(near.sum() / hit.sum())


@pytest.mark.slow
def test_calibrate_command_end_to_end(tiny_checkpoint, tmp_path):
    """ddfho calibrate on a tiny rendered dataset: a threshold is chosen, stored, shown and used."""
    from ddfho.synth.runner import run_synth
    from ddfho.synth.settings import SynthSettings

    root = tmp_path / "ds"
    run_synth(root, SynthSettings(seed=21, width=64, height=64, focal=120.0, samples=2, rays=2000,
                                  grasps_per_object=1), num=1, progress=False)
    out = tmp_path / "calibrated.pt"
    assert main(["calibrate", "--checkpoint", str(tiny_checkpoint), "--data", str(root), "--split", "train",
                 "-o", str(out), "--work", str(tmp_path / "work"), "--quiet"]) == 0
    record = read_checkpoint(out)["extra"]["calibration"]
    assert set(record["visibility_threshold"]) == {"draft"} and record["samples"] == 1
    assert record["indices"] == [0]  # which samples, so two calibrations are compared only on the same ones
    model, cfg = load_model(out)
    assert Reconstructor(model, cfg, quality="draft").points_threshold == record["visibility_threshold"]["draft"]
    again = calibrate(tiny_checkpoint, root, split="train", work=tmp_path / "work", progress=False)  # resumed rows
    assert again["tables"] == record["tables"]
