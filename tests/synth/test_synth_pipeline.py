"""`ddfho synth` end to end with real Blender: samples agree with their metadata,
runs resume, sharding does not change samples, nothing half-written survives."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
import trimesh

from ddfho.data.sample_format import finished_samples, read_sample, read_split
from ddfho.errors import DdfhoError
from ddfho.hand import open_hand
from ddfho.synth.runner import run_synth
from ddfho.synth.settings import SynthSettings
from tests.processes import group_ends

pytestmark = pytest.mark.bpy


def _pixel_rays(K, w, h):
    us, vs = np.meshgrid(np.arange(w), np.arange(h))
    d = np.stack([us.ravel(), vs.ravel(), np.ones(us.size)], 1) @ np.linalg.inv(K).T
    return np.zeros_like(d), d / np.linalg.norm(d, axis=1, keepdims=True)


def _first_hit_depth(mesh, origins, dirs):
    loc, ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    d = np.full(len(dirs), np.inf)
    d[ray] = np.linalg.norm(loc, axis=1)
    return d


def test_samples_are_complete_and_match_their_metadata(tiny_dataset):
    root, report = tiny_dataset
    assert not report.failed and len(report.made) == 4
    hand = open_hand(torch.float64)
    for i in sorted(finished_samples(root)):
        s = read_sample(root, i)
        m = s.meta
        K = np.array(m["camera"]["K"])
        h, w = s.segm.shape
        assert s.rgb.shape == (h, w, 3) and (h, w) == (m["camera"]["height"], m["camera"]["width"])
        # rebuild both meshes from the metadata alone and ray-cast their silhouettes
        f = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
        posed = hand(f(m["hand"]["global_orient"]), f(m["hand"]["pose"]), f(m["hand"]["transl"]))
        hand_mesh = trimesh.Trimesh(posed.vertices[0].numpy(), hand.faces.numpy(), process=False)
        obj = trimesh.load(root / m["object"]["mesh"], process=False)
        obj.apply_transform(np.array(m["object"]["object_to_camera"]))
        o, d = _pixel_rays(K, w, h)
        dh, do = _first_hit_depth(hand_mesh, o, d), _first_hit_depth(obj, o, d)
        label = np.where(np.isinf(np.minimum(dh, do)), 0, np.where(dh < do, 1, 2)).reshape(h, w)
        for k in (1, 2):
            inter = np.sum((label == k) & (s.segm == k))
            union = np.sum((label == k) | (s.segm == k))
            assert union == 0 or inter / union >= 0.9, (i, k, inter / max(union, 1))
        # keypoints: 2-D are the projection of 3-D, and the 3-D ones are the posed hand's
        kp3 = np.array(m["hand"]["keypoints_3d"])
        np.testing.assert_allclose(kp3, posed.keypoints[0].numpy(), atol=1e-6)
        proj = kp3 @ K.T
        np.testing.assert_allclose(proj[:, :2] / proj[:, 2:], np.array(m["hand"]["keypoints_2d"]), atol=1e-4)
        # depth on object pixels is the z of the object surface
        obj_px = (s.segm == 2).ravel()
        z = (do * d[:, 2])[obj_px & np.isfinite(do) & (label.ravel() == 2)]
        assert np.median(np.abs(s.depth.ravel()[obj_px & np.isfinite(do) & (label.ravel() == 2)] - z)) < 1e-3
        assert m["visible_object_ratio"] >= 0.4
        g = m["grasp"]
        assert g["success"] and "thumb" in g["fingers_in_contact"] and len(g["fingers_in_contact"]) >= 3
        assert g["max_penetration_mm"] <= 3.0
        rays = s.rays
        assert rays["origins"].shape == (4000, 3) and rays["hit"].dtype == bool
        np.testing.assert_allclose(np.linalg.norm(rays["dirs"], axis=1), 1.0, atol=1e-5)
        assert np.all(rays["dist"][~rays["hit"]] == 0)


def test_splits_hold_disjoint_object_instances(tiny_dataset):
    root, _ = tiny_dataset
    seen = {}
    for split in ("train", "val", "test"):
        for i in read_split(root, split):
            inst = read_sample(root, i, images=False, rays=False).meta["object"]["instance_id"]
            assert seen.setdefault(inst, split) == split
    assert sum(len(read_split(root, s)) for s in ("train", "val", "test")) == 4


def test_resume_skips_finished_samples_and_clears_half_written_ones(tiny_dataset, tmp_path, fast_settings):
    src, _ = tiny_dataset
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(src, root)
    stamps = {p: p.stat().st_mtime_ns for p in root.glob("samples/*/rgb.png")}
    stale = root / "samples" / ".0000004.tmp-crashed"
    stale.mkdir()
    (stale / "rgb.png").write_bytes(b"half")
    report = run_synth(root, fast_settings(seed=7), num=5, progress=False)
    assert report.already_done == 4 and report.made == [4]
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps  # not re-rendered
    assert not stale.exists()
    assert finished_samples(root) == {0, 1, 2, 3, 4}


def test_sharded_runs_make_the_same_samples(tiny_dataset, tmp_path, fast_settings):
    src, _ = tiny_dataset
    root = tmp_path / "sharded"
    for shard in ((1, 2), (0, 2)):
        run_synth(root, fast_settings(seed=7), num=4, shard=shard, progress=False)
    volatile = ("timings", "render")
    for i in range(4):
        a, b = read_sample(src, i), read_sample(root, i)
        assert {k: v for k, v in a.meta.items() if k not in volatile} == \
               {k: v for k, v in b.meta.items() if k not in volatile}
        for k in a.rays:
            np.testing.assert_array_equal(a.rays[k], b.rays[k])
        assert np.mean(a.segm == b.segm) > 0.99


def test_rendering_one_split_makes_exactly_that_splits_samples_of_the_full_dataset(tmp_path, fast_settings):
    settings = fast_settings(seed=3, categories=("can",), grasps_per_object=1)  # sample k = instance k
    full = run_synth(tmp_path / "full", settings, num=4, progress=False)
    only = run_synth(tmp_path / "test", settings, num=4, split="test", progress=False)
    assert only.requested == 1 and only.made == read_split(tmp_path / "full", "test") == [1]
    assert read_split(tmp_path / "test", "test") == [1] and not read_split(tmp_path / "test", "train")
    a, b = read_sample(tmp_path / "full", 1), read_sample(tmp_path / "test", 1)
    volatile = ("timings", "render")
    assert {k: v for k, v in a.meta.items() if k not in volatile} == \
           {k: v for k, v in b.meta.items() if k not in volatile}
    for k in a.rays:
        np.testing.assert_array_equal(a.rays[k], b.rays[k])
    assert len(full.made) == 4
    with pytest.raises(DdfhoError, match="--split nope"):
        run_synth(tmp_path / "test", settings, num=4, split="nope", progress=False)


def test_other_settings_into_the_same_folder_are_refused(tiny_dataset, fast_settings):
    root, _ = tiny_dataset
    with pytest.raises(DdfhoError, match="other settings"):
        run_synth(root, fast_settings(seed=8), num=4, progress=False)


def test_empty_background_folder_is_a_clear_error(tmp_path, fast_settings):
    (tmp_path / "bg").mkdir()
    with pytest.raises(DdfhoError, match="bg"):
        run_synth(tmp_path / "ds", fast_settings(backgrounds_dir=str(tmp_path / "bg")), num=1, progress=False)


def test_impossible_options():
    with pytest.raises(DdfhoError, match="categories"):
        SynthSettings(categories=("spoon",))
    with pytest.raises(DdfhoError, match="resolution"):
        SynthSettings(width=4, height=4)


def test_interrupted_cli_run_leaves_no_partial_sample_and_resumes(tmp_path):
    root = tmp_path / "ds"
    cmd = [sys.executable, "-m", "ddfho.cli", "synth", "--out", str(root), "--num", "3", "--seed", "3",
           "--resolution", "64", "--focal", "120", "--samples", "2", "--rays", "4000", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not finished_samples(root) and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "ddfho synth exited before it could be interrupted"
    os.killpg(proc.pid, signal.SIGKILL)  # as hard as a power cut
    proc.wait()
    done = finished_samples(root)
    assert done, "the run made no sample before it was killed"
    for i in done:
        assert {p.name for p in (root / "samples" / f"{i:07d}").iterdir()} == \
               {"rgb.png", "segm.png", "depth.png", "meta.json", "rays.npz"}
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert f"{len(done)} already done" in out.stdout
    assert finished_samples(root) == {0, 1, 2}
    assert not list((root / "samples").glob(".*"))
    json.loads((root / "dataset.json").read_text())


def test_sigterm_ends_a_worker_pool_render_cleanly_and_the_rerun_resumes(tmp_path):
    """`pkill ddfho synth` on a two-worker render: the workers go with it (no orphan, no
    traceback), the run says how to resume and exits 128+15, and the rerun finishes."""
    root = tmp_path / "ds"
    cmd = [sys.executable, "-m", "ddfho.cli", "synth", "--out", str(root), "--num", "6", "--seed", "3",
           "--resolution", "64", "--focal", "120", "--samples", "2", "--rays", "4000", "--quiet",
           "--workers", "2", "--grasps-per-object", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 180
    while time.time() < deadline and not finished_samples(root) and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "ddfho synth exited before it could be stopped"
    proc.send_signal(signal.SIGTERM)  # the main process only, as `pkill -f "ddfho synth"` does
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "rerun the same command to resume" in stdout
    assert "Traceback" not in stderr and "BrokenPipe" not in stderr, stderr
    assert group_ends(proc.pid, within=10), "a worker outlived the run"
    done = finished_samples(root)
    assert 0 < len(done) < 6
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert f"{len(done)} already done" in out.stdout
    assert finished_samples(root) == set(range(6))
    assert not list((root / "samples").glob(".*"))  # the dropped samples left nothing half-written



def test_preview_contact_sheet(tiny_dataset, tmp_path):
    from PIL import Image

    from ddfho.cli import main

    root, _ = tiny_dataset
    out = tmp_path / "sheet.png"
    assert main(["synth", "preview", str(root), "-o", str(out), "--columns", "2"]) == 0
    img = Image.open(out)
    assert img.size[0] == 2 * 192 and img.size[1] >= 2 * 192


def test_worker_processes_make_the_same_samples(tiny_dataset, tmp_path, fast_settings):
    src, _ = tiny_dataset
    root = tmp_path / "workers"
    report = run_synth(root, fast_settings(seed=7), num=2, workers=2, progress=False)
    assert sorted(report.made) == [0, 1]
    for i in range(2):
        a, b = read_sample(src, i), read_sample(root, i)
        np.testing.assert_array_equal(a.rays["dist"], b.rays["dist"])
        np.testing.assert_array_equal(a.rgb, b.rgb)  # Cycles on 1 thread per worker, on all cores here
        assert a.meta["hand"] == b.meta["hand"]


def test_broken_user_meshes_are_skipped_with_a_reason(tmp_path, fast_settings):
    objects = tmp_path / "objects" / "can"
    objects.mkdir(parents=True)
    trimesh.creation.cylinder(radius=0.033, height=0.12, sections=48).export(objects / "good.obj")
    (objects / "broken.obj").write_text("v 0 0 nonsense\nf 1 2 3\n")
    report = run_synth(tmp_path / "ds", fast_settings(objects_dir=str(tmp_path / "objects"), grasps_per_object=1),
                       num=2, progress=False)
    made = [read_sample(tmp_path / "ds", i, images=False, rays=False).meta["object"]["instance_id"]
            for i in report.made]
    assert made == ["can-good"]
    (failed, reason), = report.failed.items()
    assert "broken" in reason
    assert json.loads((tmp_path / "ds" / "failures" / f"{failed:07d}.json").read_text())["error"] == reason


def test_a_sample_written_twice_keeps_the_first_and_leaves_no_temporary(tiny_dataset, tmp_path):
    import shutil

    from ddfho.data.sample_format import write_sample

    root = tmp_path / "ds"
    shutil.copytree(tiny_dataset[0], root)
    s = read_sample(root, 0)
    before = (root / "samples" / "0000000" / "meta.json").read_text()
    with pytest.raises(FileExistsError):
        write_sample(root, 0, rgb=s.rgb, segm=s.segm, depth=s.depth, meta={"other": 1}, rays=s.rays)
    assert (root / "samples" / "0000000" / "meta.json").read_text() == before
    assert not list((root / "samples").glob(".*"))


def test_samples_sharing_an_object_go_to_one_worker(fast_settings):
    from ddfho.synth.runner import group_by_object

    s = fast_settings(grasps_per_object=2)
    assert group_by_object([0, 1, 2, 3, 5, 8], s) == [[0, 1], [2, 3], [5], [8]]
    assert group_by_object([4, 3], fast_settings(grasps_per_object=1)) == [[4], [3]]


def test_split_files_follow_a_render_that_is_still_running(tmp_path, fast_settings, monkeypatch):
    """Training or `ddfho rays` can start on the samples already rendered: the split
    files are rewritten while rendering, not only when the run ends."""
    import ddfho.synth.runner as runner

    seen = []
    real = runner.refresh_splits

    def spy(root, settings):
        counts = real(root, settings)
        seen.append(sum(counts.values()))
        return counts

    monkeypatch.setattr(runner, "SPLITS_REFRESH_EVERY", 1)
    monkeypatch.setattr(runner, "refresh_splits", spy)
    run_synth(tmp_path / "ds", fast_settings(seed=7), num=2, progress=False)
    assert seen[0] == 1 and seen[-1] == 2  # after the first sample, and at the end


def test_first_renders_a_later_part_of_the_dataset_and_the_rest_follows(tiny_dataset, tmp_path, fast_settings):
    src, _ = tiny_dataset
    root = tmp_path / "later-first"
    report = run_synth(root, fast_settings(seed=7), num=4, first=3, progress=False)
    assert report.requested == 1 and report.made == [3] and finished_samples(root) == {3}
    a, b = read_sample(src, 3), read_sample(root, 3)
    volatile = ("timings", "render")
    assert {k: v for k, v in a.meta.items() if k not in volatile} == \
           {k: v for k, v in b.meta.items() if k not in volatile}
    for k in a.rays:
        np.testing.assert_array_equal(a.rays[k], b.rays[k])
    with pytest.raises(DdfhoError, match="--first 4"):
        run_synth(root, fast_settings(seed=7), num=4, first=4, progress=False)
