"""`ddfho rays DIR`: more ray kinds for a synthetic dataset's cached rays, from its stored objects (no render).

The dataset here is written by hand in the synthetic format's layout (dataset.json, splits/, objects/,
samples/<id>/{meta.json, rays.npz}) with the fields the command reads; no Blender is needed for it.
"""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from ddfho.cli import main
from ddfho.config import Config
from ddfho.ddf.dataset_rays import parse_additions, sample_object_normalised, update_dataset_rays
from ddfho.ddf.ground_truth import ground_truth_arrays, kind_counts
from ddfho.ddf.rayset import KIND_NAMES, KIND_NEAR_MISS, KIND_TEST_LIKE, ORIGINAL_KINDS
from ddfho.errors import DdfhoError


def _rigid(angle, axis, t):
    T = trimesh.transformations.rotation_matrix(angle, axis)
    T[:3, 3] = t
    return T


def _write_dataset(root: Path, n: int = 2) -> Path:
    (root / "objects").mkdir(parents=True)
    (root / "splits").mkdir()
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=24)
    mesh.export(root / "objects" / "can-0.ply")
    (root / "dataset.json").write_text(json.dumps({"format_version": 1, "settings": {"seed": 7}}))
    (root / "splits" / "train.txt").write_text("".join(f"{i:07d}\n" for i in range(n - 1)))
    (root / "splits" / "val.txt").write_text(f"{n - 1:07d}\n")
    (root / "splits" / "test.txt").write_text("")
    for i in range(n):
        o2h = _rigid(0.3 + i, [0.2, 1.0, 0.1], [0.01 * i, -0.07, 0.02])
        h2n = np.diag([5.0, 5.0, 5.0, 1.0])
        h2n[:3, 3] = [0.0, 0.4, -0.1]
        meta = {"index": i, "object": {"mesh": "objects/can-0.ply", "object_to_hand": o2h.tolist()},
                "normalised_frame": {"hand_to_normalised": h2n.tolist(), "scale": 0.2}}
        folder = root / "samples" / f"{i:07d}"
        folder.mkdir(parents=True)
        (folder / "meta.json").write_text(json.dumps(meta))
        mesh_n = sample_object_normalised(root, meta)
        arrays = ground_truth_arrays(mesh_n, np.random.default_rng(i), 2000, plane=None)
        with open(folder / "rays.npz", "wb") as fh:
            np.savez_compressed(fh, **arrays, sym_a_origins=np.zeros((16, 3), np.float32))
    return root


def _load(root, i):
    with np.load(root / "samples" / f"{i:07d}" / "rays.npz") as z:
        return {k: z[k] for k in z.files}


def test_adds_kinds_keeps_stored_rays_and_resumes(tmp_path):
    root = _write_dataset(tmp_path / "ds")
    before = [_load(root, i) for i in range(2)]
    report = update_dataset_rays(root, {"near_miss": 500, "test_like": 300})
    assert sorted(report.updated) == [0, 1] and report.already_done == 0
    assert report.hit_rate["near_miss"] < 0.05  # a convex can: near misses miss
    for i in range(2):
        after = _load(root, i)
        assert kind_counts(after) == {**kind_counts(before[i]), "near_miss": 500, "test_like": 300}
        for k in before[i]:  # the stored rays first, bit for bit; other keys untouched
            assert np.array_equal(after[k][: len(before[i][k])], before[i][k]), k
        new = np.isin(after["kind"], [KIND_NEAR_MISS, KIND_TEST_LIKE])
        assert not new[:2000].any() and new[2000:].all()
        assert (after["dist"][~after["hit"]] == 0).all()
        # the new ground truth is the object's, in the sample's normalised frame
        mesh_n = sample_object_normalised(root, json.loads((root / "samples" / f"{i:07d}" / "meta.json").read_text()))
        hit = trimesh.ray.ray_triangle.RayMeshIntersector(mesh_n).intersects_any(
            after["origins"][new][:200].astype(np.float64), after["dirs"][new][:200].astype(np.float64))
        assert (hit == after["hit"][new][:200]).mean() > 0.99
    # a rerun finds the work done and leaves the files alone
    mtimes = [(root / "samples" / f"{i:07d}" / "rays.npz").stat().st_mtime_ns for i in range(2)]
    again = update_dataset_rays(root, {"near_miss": 500, "test_like": 300})
    assert again.updated == [] and again.already_done == 2
    assert mtimes == [(root / "samples" / f"{i:07d}" / "rays.npz").stat().st_mtime_ns for i in range(2)]
    # redo draws the same rays again (seeded by dataset seed, sample and kind); a split limits the samples
    first = _load(root, 1)
    redo = update_dataset_rays(root, {"test_like": 300}, splits=["val"], redo=True)
    assert redo.updated == [1]
    assert np.array_equal(np.sort(_load(root, 1)["origins"], axis=0), np.sort(first["origins"], axis=0))


def test_refuses_a_sample_whose_object_changed(tmp_path):
    root = _write_dataset(tmp_path / "ds", n=1)
    trimesh.creation.cylinder(radius=0.05, height=0.1, sections=24).export(root / "objects" / "can-0.ply")
    from ddfho.data.synthetic import _load_mesh

    _load_mesh.cache_clear()  # meshes are cached per process by path; this one was read when writing the dataset
    with pytest.raises(DdfhoError, match="do not fit its stored object"):
        update_dataset_rays(root, {"near_miss": 100})
    assert "near_miss" not in kind_counts(_load(root, 0))


def test_cli(tmp_path, capsys):
    root = _write_dataset(tmp_path / "ds", n=1)
    assert main(["rays", str(root), "--add", "near_miss=200", "--add", "offset_aimed=100", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "1 samples updated" in out and "near_miss" in out
    assert kind_counts(_load(root, 0))["offset_aimed"] == 100
    assert main(["rays", str(root), "--add", "near_miss", "--quiet"]) == 2
    assert "KIND=N" in capsys.readouterr().err
    assert main(["rays", str(tmp_path / "nowhere"), "--quiet"]) == 2
    with pytest.raises(DdfhoError, match="unknown ray kind"):
        parse_additions(["sphere_inward=10"])


def _scene_module():
    path = Path(__file__).resolve().parents[1] / "data" / "data_scene.py"
    spec = importlib.util.spec_from_file_location("data_scene", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_items_draw_the_configured_shares(hand32):
    """data.ray_mix sets the kinds of a training item's rays; without it the original kinds are drawn."""
    from ddfho.data import batch as B
    from ddfho.data.items import ItemBuilder, Record

    sc = _scene_module().make_scene(hand32)
    kind = np.array(list(ORIGINAL_KINDS) * 250 + [KIND_NEAR_MISS] * 400 + [KIND_TEST_LIKE] * 400, np.uint8)
    rng = np.random.default_rng(0)
    n = len(kind)
    rays = {"origins": rng.normal(size=(n, 3)).astype(np.float32), "dirs": np.tile([0, 0, 1.0], (n, 1)),
            "kind": kind, "hit": kind == KIND_TEST_LIKE, "dist": np.zeros(n, np.float32)}
    rays["origins"][:, 0] = kind  # tells the kind back from the item
    rec = Record(index=0, image=sc["image"], K=sc["K"], side="right", global_orient=sc["global_orient"],
                 pose=sc["pose"], transl=sc["transl"], mesh=sc["mesh"], object_to_camera=sc["object_to_camera"],
                 rays=rays)
    cfg = Config()
    cfg.data.image_size = 64
    cfg.data.rays_per_object = 200
    cfg.data.sym_pairs_per_object = 8
    item = ItemBuilder(cfg, hand=hand32).build(rec, np.random.default_rng(1), train=True)
    drawn = item[B.RAYS_O][:, 0].round().to(torch.int64).numpy()
    assert np.isin(drawn, ORIGINAL_KINDS).all()  # no mix: the original kinds only
    cfg.data.ray_mix = {"near_miss": 0.5, "test_like": 0.25, "tangent": 0.25}
    item = ItemBuilder(cfg, hand=hand32).build(rec, np.random.default_rng(1), train=True)
    drawn = item[B.RAYS_O][:, 0].round().to(torch.int64).numpy()
    assert np.bincount(drawn, minlength=len(KIND_NAMES)).tolist() == [0, 0, 50, 0, 0, 100, 0, 50]
    assert item[B.RAYS_HIT].sum() == 50
