"""Training runs, checkpoints and resumes exactly; bad checkpoints give clear errors;
user inputs reconstruct to a closed mesh; a briefly trained model reconstructs and
evaluates end to end, well above an untrained one (slow)."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from ddfho.checkpoint import load_model, read_checkpoint, save_checkpoint
from ddfho.cli import main
from ddfho.config import Config
from ddfho.errors import DdfhoError
from ddfho.train import train

pytestmark = pytest.mark.bpy  # the fixture renders with Blender
ROOT = Path(__file__).resolve().parents[2]


def _weights(path):
    return read_checkpoint(path)["model"]


def test_resume_equals_an_uninterrupted_run(train_data, test_cfg, tmp_path):
    full = train(test_cfg, train_data, tmp_path / "full", progress=False)
    assert full["steps"] == 4
    half_cfg = Config.from_dict(test_cfg.to_dict())
    half_cfg.train.max_steps = 2
    train(half_cfg, train_data, tmp_path / "split", progress=False)
    # a resumed run may be given a longer budget (max_steps is the only option allowed to differ)
    resumed = train(test_cfg, train_data, tmp_path / "split", resume=True, progress=False)
    assert resumed["steps"] == 4
    a, b = _weights(tmp_path / "full/checkpoints/last.pt"), _weights(tmp_path / "split/checkpoints/last.pt")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    rows = (tmp_path / "split" / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3", "4"]  # no duplicated steps after resume
    assert (tmp_path / "full" / "curves.png").stat().st_size > 0


def test_existing_run_needs_resume_and_the_same_config(train_data, test_cfg, tmp_path):
    train(test_cfg, train_data, tmp_path / "run", progress=False)
    with pytest.raises(DdfhoError, match="--resume"):
        train(test_cfg, train_data, tmp_path / "run", progress=False)
    other = Config.from_dict(test_cfg.to_dict())
    other.train.lr = 0.5
    with pytest.raises(DdfhoError, match="another config"):
        train(other, train_data, tmp_path / "run", resume=True, progress=False)


def test_a_second_run_into_the_same_folder_is_refused_while_the_first_runs(train_data, test_cfg, tmp_path):
    from ddfho.train import Trainer

    first = Trainer(test_cfg, train_data, tmp_path / "run", progress=False)  # holds the folder until run() ends
    with pytest.raises(DdfhoError, match=r"in use by training run \(pid \d+\).*another output folder"):
        train(test_cfg, train_data, tmp_path / "run", progress=False)
    assert first.run()["steps"] == 4
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3", "4"]


def test_bad_checkpoints_give_one_line_errors(tmp_path, test_cfg):
    from ddfho.model.factory import build_model

    with pytest.raises(DdfhoError, match="not found"):
        load_model(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00not a checkpoint")
    with pytest.raises(DdfhoError, match="damaged or not a ddfho checkpoint"):
        load_model(junk)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(DdfhoError, match="not a ddfho checkpoint"):
        load_model(foreign)
    mismatched = tmp_path / "mismatched.pt"
    model = build_model(test_cfg)
    save_checkpoint(mismatched, model=model, cfg=test_cfg, step=0, epoch=0)
    data = torch.load(mismatched, weights_only=True)
    data["config"]["model"]["mlp_width"] = 96  # weights no longer fit the stored config
    torch.save(data, mismatched)
    with pytest.raises(DdfhoError, match="does not fit"):
        load_model(mismatched)


def _user_inputs(train_data, tmp_path, i=0):
    """A user's photo: the sample's image + hand JSON + camera JSON from its metadata."""
    from ddfho.data.sample_format import read_sample

    s = read_sample(train_data, i, rays=False)
    (tmp_path / "hand.json").write_text(json.dumps({k: s.meta["hand"][k] for k in ("global_orient", "pose", "transl")}))
    (tmp_path / "cam.json").write_text(json.dumps({"K": s.meta["camera"]["K"], "width": 64, "height": 64}))
    return ["--image", str(train_data / "samples" / f"{i:07d}" / "rgb.png"), "--hand", str(tmp_path / "hand.json"),
            "--camera", str(tmp_path / "cam.json")]


def test_user_inputs_reconstruct_to_a_closed_mesh_in_the_hands_domain(train_data, tmp_path):
    """Image + hand JSON + camera JSON through `ddfho reconstruct` with a checkpoint of known
    output (every ray a sure hit at half the domain radius): a watertight mesh, in the
    camera frame, inside the hand's domain ball (the unit ball of the normalised frame),
    as large as those hits make it."""
    import trimesh

    from ddfho.config import Config
    from ddfho.data import batch as B
    from ddfho.data.factory import build_dataset
    from tests.fixed_models import fixed_checkpoint

    ck = fixed_checkpoint(tmp_path / "sure-hit.pt")
    mesh_path = tmp_path / "object.ply"
    assert main(["reconstruct", *_user_inputs(train_data, tmp_path), "--checkpoint", str(ck), "-o", str(mesh_path),
                 "--quality", "draft", "--quiet"]) == 0
    mesh = trimesh.load(mesh_path)
    assert mesh.is_watertight and len(mesh.faces) > 100
    n2c = build_dataset(train_data, "train", Config(), train=False).get(0, extras=False)[B.NORM_TO_CAM].double().numpy()
    radius = np.linalg.norm(n2c[:3, 0])  # metres per normalised unit
    assert np.linalg.norm(mesh.vertices - n2c[:3, 3], axis=1).max() <= 1.02 * radius
    assert mesh.extents.min() > 0.25 * radius  # the blob the sure hits describe, not a speck


@pytest.mark.slow
def test_trained_model_beats_an_untrained_one(train_data, tmp_path, capsys):
    """Trained briefly on the four rendered samples (configs/overfit8.yaml, TRAINED_STEPS
    steps), the model reconstructs them: `ddfho evaluate` scores F@10mm on the mesh well
    above an untrained model of the same config, and `ddfho reconstruct` on a user's
    inputs gives a watertight mesh near the true object (slow: minutes on 2 cores)."""
    import trimesh

    from ddfho.config import load_config
    from ddfho.model.factory import build_model

    cfg = load_config(ROOT / "configs" / "overfit8.yaml")
    cfg.train.max_steps, cfg.train.batch_size, cfg.train.checkpoint_every = TRAINED_STEPS, 4, 10_000
    train(cfg, train_data, tmp_path / "run", progress=False)
    trained = tmp_path / "run" / "checkpoints" / "last.pt"
    torch.manual_seed(0)
    untrained = save_checkpoint(tmp_path / "untrained.pt", model=build_model(cfg), cfg=cfg, step=0, epoch=0)
    scores = {}
    for name, ck in (("trained", trained), ("untrained", untrained)):
        out = tmp_path / f"eval-{name}"
        assert main(["evaluate", "--checkpoint", str(ck), "--data", str(train_data), "--split", "train",
                     "--quality", "draft", "--out", str(out), "--quiet"]) == 0
        assert (out / "report.md").exists() and (out / "report.png").exists()
        scores[name] = json.loads((out / "report.json").read_text())
    f_trained, f_untrained = (scores[k]["summary"]["overall"]["f@10mm"] for k in ("trained", "untrained"))
    assert f_trained >= f_untrained + MIN_GAIN and f_trained >= MIN_F10, (f_trained, f_untrained)
    mesh_path = tmp_path / "object.ply"
    assert main(["reconstruct", *_user_inputs(train_data, tmp_path), "--checkpoint", str(trained), "-o",
                 str(mesh_path), "--quality", "draft", "--quiet"]) == 0, capsys.readouterr().err
    mesh = trimesh.load(mesh_path)
    assert mesh.is_watertight
    truth = _true_object_in_camera(train_data, 0)
    assert np.linalg.norm(mesh.centroid - truth.centroid) < 0.03  # metres; the objects are 5-20 cm


#: Training steps of the slow end-to-end test and what they must reach (F@10mm on the
#: mesh of the four training samples, draft quality) against an untrained model.
TRAINED_STEPS = 100  # measured here: F@10mm 0.62 after 100 steps, 0.45 after 200 (an untrained model: 0)
MIN_F10 = 0.3
MIN_GAIN = 0.3


def _true_object_in_camera(root, i):
    """The true object of training sample ``i`` in its camera frame, metres."""
    import trimesh

    from ddfho.config import Config
    from ddfho.data.factory import build_dataset

    v, f, cam_to_hand = build_dataset(root, "train", Config(), train=False).ground_truth(i)
    hand_to_cam = np.linalg.inv(cam_to_hand)
    return trimesh.Trimesh(v @ hand_to_cam[:3, :3].T + hand_to_cam[:3, 3], f, process=False)


def test_reconstruct_rejects_bad_inputs(tmp_path, capsys):
    from PIL import Image

    Image.new("RGB", (32, 32)).save(tmp_path / "img.png")
    (tmp_path / "hand.json").write_text(json.dumps({"pose": [0] * 44}))
    (tmp_path / "cam.json").write_text(json.dumps({"fx": 100, "fy": 100, "cx": 16, "cy": 16, "width": 64}))
    base = ["reconstruct", "--image", str(tmp_path / "img.png"), "--checkpoint", str(tmp_path / "x.pt"), "-o",
            str(tmp_path / "o.ply")]
    assert main(base + ["--hand", str(tmp_path / "hand.json"), "--camera", str(tmp_path / "cam.json")]) == 2
    assert "width of 64 px but the image has 32" in capsys.readouterr().err
    (tmp_path / "cam.json").write_text(json.dumps({"fx": 100, "fy": 100, "cx": 16, "cy": 16}))
    assert main(base + ["--hand", str(tmp_path / "hand.json"), "--camera", str(tmp_path / "cam.json")]) == 2
    assert "'pose' has 44 values, expected 45" in capsys.readouterr().err
    (tmp_path / "broken.png").write_bytes(b"\x89PNG broken")
    assert main(["reconstruct", "--image", str(tmp_path / "broken.png"), "--hand", "h", "--camera", "c",
                 "--checkpoint", "x", "-o", "o.ply"]) == 2
    assert "broken.png" in capsys.readouterr().err


def test_ddp_two_gloo_processes_run_steps(train_data, tmp_path):
    cfg_path = tmp_path / "ddp.yaml"
    cfg_path.write_text((ROOT / "configs" / "test.yaml").read_text().replace("max_steps: 20", "max_steps: 2"))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29517",
                          "-m", "ddfho.cli", "train", "--config", str(cfg_path), "--data", str(train_data),
                          "--out", str(tmp_path / "ddp"), "--device", "cpu", "--quiet"],
                         capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert read_checkpoint(tmp_path / "ddp" / "checkpoints" / "last.pt")["step"] == 2


def test_config_overrides_from_the_command_line():
    from ddfho.config import load_config

    cpu = Path(__file__).resolve().parents[2] / "configs" / "cpu.yaml"
    cfg = load_config(cpu, ["model.kind=sdf", "train.lr=1e-4", "model.rfa=false"])
    assert (cfg.model.kind, cfg.train.lr, cfg.model.rfa) == ("sdf", 1e-4, False)
    with pytest.raises(DdfhoError, match="section.option=value"):
        load_config(cpu, ["kind=sdf"])
    with pytest.raises(DdfhoError, match="unknown model options \\['foo'\\]"):
        load_config(cpu, ["model.foo=1"])
    assert load_config(cpu, ["data.pose_noise=0.05"]).data.pose_noise == 0.05
    with pytest.raises(DdfhoError, match="data.pose_noise must be a number of radians"):
        load_config(cpu, ["data.pose_noise=-0.1"])


def test_model_export_ships_half_precision_weights(tmp_path, capsys):
    from tests.fixed_models import fixed_checkpoint

    src = fixed_checkpoint(tmp_path / "full.pt")
    with_average = read_checkpoint(src)  # a training checkpoint also keeps its weight average
    with_average["extra"]["ema"] = {"weights": {k: v.clone() for k, v in with_average["model"].items()}}
    torch.save(with_average, src)
    out = tmp_path / "shipped.pt"
    assert main(["model", "export", "--checkpoint", str(src), "-o", str(out), "--info", "command=ddfho train x"]) == 0
    data = read_checkpoint(out)
    assert "optimizer" not in data and "rng" not in data and "ema" not in data["extra"]  # the model alone
    assert data["extra"]["exported"]["command"] == "ddfho train x" and data["extra"]["exported"]["dtype"] == "float16"
    assert all(v.dtype == torch.float16 for v in data["model"].values() if v.is_floating_point())
    full, _ = load_model(src)
    shipped, _ = load_model(out)  # back to float32, equal to the originals rounded to float16
    for (name, a), (_, b) in zip(full.state_dict().items(), shipped.state_dict().items()):
        assert b.dtype == a.dtype, name
        if a.is_floating_point():
            torch.testing.assert_close(b, a.half().float(), rtol=0, atol=0)
    assert main(["model", "export", "--checkpoint", str(src), "-o", str(out), "--info", "novalue"]) == 2


def _interrupted_at_third_sample(calls: list):
    """A Reconstructor.__call__ that records each sample's index in ``calls`` and raises
    KeyboardInterrupt (as Ctrl-C would) at the third, after two samples were done."""
    from ddfho.recon.reconstruct import Reconstructor

    real_call = Reconstructor.__call__

    def interrupted(self, item, progress=None, hand=None):
        calls.append(int(item["index"]))
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_call(self, item, progress, hand)

    return interrupted


def test_interrupted_evaluation_resumes_where_it_stopped(train_data, tmp_path, monkeypatch):
    import csv

    from ddfho.evaluate import PARTIAL_NAME, evaluate
    from ddfho.recon.reconstruct import Reconstructor
    from tests.fixed_models import fixed_checkpoint

    ck = fixed_checkpoint(tmp_path / "fixed.pt")
    whole = evaluate(ck, train_data, tmp_path / "whole", split="train", quality="draft", progress=False)
    real_call, calls = Reconstructor.__call__, []
    interrupted = _interrupted_at_third_sample(calls)

    monkeypatch.setattr(Reconstructor, "__call__", interrupted)
    with pytest.raises(KeyboardInterrupt):
        evaluate(ck, train_data, tmp_path / "resumed", split="train", quality="draft", progress=False)
    assert (tmp_path / "resumed" / PARTIAL_NAME).is_file()
    calls.clear()
    monkeypatch.setattr(Reconstructor, "__call__", lambda self, item, progress=None, hand=None: (
        calls.append(1), real_call(self, item, progress, hand))[1])
    resumed = evaluate(ck, train_data, tmp_path / "resumed", split="train", quality="draft", progress=False)
    assert len(calls) == whole["samples"] - 2  # only the samples not done before
    assert resumed["summary"]["mesh"]["overall"] == whole["summary"]["mesh"]["overall"]
    assert not (tmp_path / "resumed" / PARTIAL_NAME).exists()

    def rows(d):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(open(d / "samples.csv"))]

    assert rows(tmp_path / "resumed") == rows(tmp_path / "whole")


def test_a_resumed_evaluation_redoes_rows_whose_samples_moved(train_data, tmp_path, monkeypatch):
    """A split refrozen between an interrupted evaluation and its resume (a render going on
    can put new samples first) must not lend one sample's scores to another."""
    import shutil

    from ddfho.data.sample_format import finished_samples, write_splits
    from ddfho.evaluate import evaluate
    from ddfho.recon.reconstruct import Reconstructor
    from tests.fixed_models import fixed_checkpoint

    root = tmp_path / "ds"
    shutil.copytree(train_data, root)
    ids = sorted(finished_samples(root))
    write_splits(root, {i: "train" for i in ids[1:]})
    ck = fixed_checkpoint(tmp_path / "fixed.pt")
    real_call, calls = Reconstructor.__call__, []

    def counted(self, item, progress=None, hand=None):
        calls.append(int(item["index"]))
        if len(calls) == 3 and not counted.resumed:
            raise KeyboardInterrupt
        return real_call(self, item, progress, hand)

    counted.resumed = False
    monkeypatch.setattr(Reconstructor, "__call__", counted)
    with pytest.raises(KeyboardInterrupt):  # rows kept for ids[1] and ids[2]
        evaluate(ck, root, tmp_path / "report", split="train", quality="draft", progress=False)
    write_splits(root, {i: "train" for i in ids})  # ids[0] now comes first
    calls.clear()
    counted.resumed = True
    resumed = evaluate(ck, root, tmp_path / "report", split="train", quality="draft", progress=False)
    assert calls == ids  # nothing kept: the first kept row is no longer the first sample
    fresh = evaluate(ck, root, tmp_path / "fresh", split="train", quality="draft", progress=False)
    assert resumed["summary"]["points"]["overall"] == fresh["summary"]["points"]["overall"]


def test_an_evaluation_in_worker_processes_scores_as_one_process_does_and_resumes(train_data, tmp_path, monkeypatch,
                                                                                    capsys):
    """`ddfho evaluate --workers 2` (real spawned processes, one torch thread each) writes the
    rows one process writes at one thread, in the split's order, and goes on from the partial
    file that an interrupted one-process run left."""
    import csv

    from ddfho.evaluate import PARTIAL_NAME, evaluate
    from ddfho.recon.reconstruct import Reconstructor
    from tests.fixed_models import fixed_checkpoint

    def rows(d):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(open(d / "samples.csv"))]

    ck = fixed_checkpoint(tmp_path / "fixed.pt")
    threads = torch.get_num_threads()
    calls = []
    interrupted = _interrupted_at_third_sample(calls)

    torch.set_num_threads(1)
    try:
        one = evaluate(ck, train_data, tmp_path / "one", split="train", quality="draft", progress=False)
        monkeypatch.setattr(Reconstructor, "__call__", interrupted)
        with pytest.raises(KeyboardInterrupt):  # 2 rows kept
            evaluate(ck, train_data, tmp_path / "pooled", split="train", quality="draft", progress=False)
    finally:
        torch.set_num_threads(threads)
    monkeypatch.undo()
    assert (tmp_path / "pooled" / PARTIAL_NAME).is_file() and one["samples"] >= 4
    monkeypatch.setattr(os, "cpu_count", lambda: 2)  # one thread for each of the two workers
    assert main(["evaluate", "--checkpoint", str(ck), "--data", str(train_data), "--split", "train",
                 "--quality", "draft", "--out", str(tmp_path / "pooled"), "--workers", "2", "--quiet"]) == 0
    assert f"ddfho evaluate: {one['samples']} samples" in capsys.readouterr().out
    assert rows(tmp_path / "pooled") == rows(tmp_path / "one")
    assert not (tmp_path / "pooled" / PARTIAL_NAME).exists()
    with pytest.raises(DdfhoError, match="workers must be at least 1"):
        evaluate(ck, train_data, tmp_path / "none", split="train", workers=0, progress=False)


def test_sigterm_stops_an_evaluation_after_its_sample_and_the_rerun_goes_on(train_data, tmp_path, monkeypatch):
    import signal

    from ddfho.evaluate import PARTIAL_NAME, EvaluationStopped, evaluate
    from ddfho.recon.reconstruct import Reconstructor
    from tests.fixed_models import fixed_checkpoint

    ck = fixed_checkpoint(tmp_path / "fixed.pt")
    real_call, calls = Reconstructor.__call__, []

    def call_then_sigterm(self, item, progress=None, hand=None):
        calls.append(1)
        if len(calls) == 2:  # as `kill PID` would, in the middle of the second sample
            os.kill(os.getpid(), signal.SIGTERM)
        return real_call(self, item, progress, hand)

    monkeypatch.setattr(Reconstructor, "__call__", call_then_sigterm)
    with pytest.raises(EvaluationStopped, match="stopped by SIGTERM; 2 of .* rerun the same command") as stopped:
        evaluate(ck, train_data, tmp_path / "report", split="train", quality="draft", progress=False)
    assert stopped.value.done == 2 and len(calls) == 2
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is gone with the run
    assert len((tmp_path / "report" / PARTIAL_NAME).read_text().splitlines()) == 1 + 2
    monkeypatch.undo()
    assert evaluate(ck, train_data, tmp_path / "report", split="train", quality="draft", progress=False)["samples"] \
        == stopped.value.total


def test_sigterm_to_a_pooled_evaluation_ends_its_workers_and_the_rerun_goes_on(train_data, tmp_path):
    """SIGTERM to the whole process group (as `pkill` or a service manager sends it) kills the
    pool's workers mid-sample; the main process must notice, not wait for their rows forever."""
    import signal
    import subprocess

    from ddfho.evaluate import PARTIAL_NAME
    from tests.fixed_models import fixed_checkpoint
    from tests.processes import group_ends

    ck, out = fixed_checkpoint(tmp_path / "fixed.pt"), tmp_path / "report"
    cmd = [sys.executable, "-m", "ddfho.cli", "evaluate", "--checkpoint", str(ck), "--data", str(train_data),
           "--split", "train", "--quality", "high", "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    partial, deadline = out / PARTIAL_NAME, time.monotonic() + 300
    while not (partial.is_file() and len(partial.read_text().splitlines()) >= 2):  # a first row
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "stopped by SIGTERM" in stdout and "rerun the same command to resume" in stdout
    assert "Traceback" not in stderr
    assert group_ends(proc.pid, within=10), "a worker outlived the run"
    done = len(partial.read_text().splitlines()) - 1
    rerun = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert rerun.returncode == 0, rerun.stderr
    assert not partial.exists() and (out / "samples.csv").is_file()
    assert done < len((out / "samples.csv").read_text().splitlines()) - 1  # it stopped before the end


def test_a_pool_worker_that_cannot_start_reports_why_at_its_first_sample(tmp_path):
    """A worker whose start fails (here: the checkpoint is gone) must not be restarted over
    and over by the pool: its error reaches the main process with the first sample."""
    import signal

    from ddfho import evaluate as ev

    before = signal.getsignal(signal.SIGINT)
    try:
        ev._init_pool_scorer({"checkpoint": str(tmp_path / "gone.pt"), "device": "cpu"}, threads=torch.get_num_threads())
    finally:
        signal.signal(signal.SIGINT, before)
    try:
        with pytest.raises(DdfhoError, match="gone.pt"):
            ev._score_in_pool_worker(0)
    finally:
        ev._POOL_SCORER = None


def test_evaluation_partial_file_drops_a_torn_line_and_other_runs(tmp_path):
    from ddfho.evaluate import _Partial

    p = _Partial(tmp_path / "part.jsonl", {"checkpoint": "a"})
    p.append({"index": 0, "x": float("inf")})
    p.append({"index": 1})
    with open(p.path, "a") as fh:
        fh.write('{"index": 2, "x"')  # killed mid-write
    assert [r["index"] for r in p.rows()] == [0, 1] and p.rows()[0]["x"] == float("inf")
    p.append({"index": 2})
    assert [r["index"] for r in p.rows()] == [0, 1, 2]
    assert _Partial(p.path, {"checkpoint": "b"}).rows() == []  # another checkpoint starts afresh


def test_a_run_resumed_after_the_train_split_grew_goes_on_over_all_of_it(train_data, test_cfg, tmp_path, caplog):
    """Training may start while the dataset still renders: a resume after the split grew
    ends the part-done epoch and goes on over every sample, not past the old count."""
    import shutil

    from ddfho.data.sample_format import finished_samples, write_splits

    root = tmp_path / "ds"
    shutil.copytree(train_data, root)
    ids = sorted(finished_samples(root))
    write_splits(root, {i: "train" for i in ids[:2]})
    first = Config.from_dict(test_cfg.to_dict())
    first.train.max_steps, first.train.batch_size, first.train.val_samples = 3, 1, 0
    train(first, root, tmp_path / "run", progress=False)  # 2 samples: epoch 0 = steps 1-2, epoch 1 begun
    write_splits(root, {i: "train" for i in ids})
    more = Config.from_dict(first.to_dict())
    more.train.max_steps = 3 + len(ids)
    with caplog.at_level("WARNING"):
        out = train(more, root, tmp_path / "run", resume=True, progress=False)
    assert "the train split has" in caplog.text
    data = read_checkpoint(out["checkpoint"])
    assert data["extra"]["train_samples"] == len(ids)
    assert data["epoch"] == 3 and data["extra"]["epoch_start"] == 3 + len(ids)  # epoch 2: every sample once


def test_a_model_trained_on_added_ray_kinds_scores_a_fresh_render(train_data, tmp_path):
    """Evaluation and calibration score against the object's mesh: a model whose config
    trains on the kinds `ddfho rays` adds (configs/cpu.yaml) scores a fresh render that
    lacks them, with no `ddfho rays` first (training on it is refused, as it should be)."""
    from ddfho.calibration import calibrate
    from ddfho.checkpoint import save_checkpoint
    from ddfho.evaluate import evaluate
    from tests.fixed_models import fixed_checkpoint

    data = read_checkpoint(fixed_checkpoint(tmp_path / "fixed.pt"))
    cfg = Config.from_dict(data["config"])
    cfg.data.ray_mix = {"uniform": 0.5, "near_miss": 0.5}  # train_data stores no near_miss rays
    model = __import__("ddfho.model.factory", fromlist=["build_model"]).build_model(cfg)
    model.load_state_dict(data["model"])
    ck = save_checkpoint(tmp_path / "mix.pt", model=model, cfg=cfg, step=0, epoch=0)
    report = evaluate(ck, train_data, tmp_path / "eval", split="train", limit=1, quality="draft", progress=False)
    assert report["samples"] == 1
    record = calibrate(ck, train_data, split="train", limit=1, progress=False, work=tmp_path / "cal")
    assert record["visibility_threshold"]["draft"] > 0
    with pytest.raises(DdfhoError, match="ddfho rays"):
        train(cfg, train_data, tmp_path / "run", progress=False)


def test_sigterm_stops_after_the_step_in_progress_and_the_resume_loses_nothing(train_data, test_cfg, tmp_path,
                                                                              monkeypatch):
    import signal

    import ddfho.train as train_module

    full = train(test_cfg, train_data, tmp_path / "full", progress=False)
    cfg = Config.from_dict(test_cfg.to_dict())
    cfg.train.checkpoint_every = 100  # no checkpoint would fall at the stop
    real_loss, calls = train_module.compute_loss, []

    def loss_then_sigterm(model, *a, **k):
        calls.append(model.training)  # validation calls it too
        if calls.count(True) == 2 and model.training:  # as `kill PID` would, in the middle of step 2
            os.kill(os.getpid(), signal.SIGTERM)
        return real_loss(model, *a, **k)

    monkeypatch.setattr(train_module, "compute_loss", loss_then_sigterm)
    stopped = train(cfg, train_data, tmp_path / "run", progress=False)
    monkeypatch.setattr(train_module, "compute_loss", real_loss)
    assert stopped["stopped_by"] == "SIGTERM" and stopped["steps"] == 2
    assert read_checkpoint(tmp_path / "run/checkpoints/last.pt")["step"] == 2
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is gone with the run
    resumed = train(cfg, train_data, tmp_path / "run", resume=True, progress=False)
    assert resumed["steps"] == full["steps"] == 4 and resumed["stopped_by"] is None
    a, b = _weights(tmp_path / "full/checkpoints/last.pt"), _weights(tmp_path / "run/checkpoints/last.pt")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def _dead(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in "ZX"
    except FileNotFoundError:
        return True


def test_a_sigterm_to_the_data_workers_too_still_stops_cleanly(train_data, test_cfg, tmp_path, monkeypatch):
    """As `pkill -f "ddfho train"` or a service manager does: every process of the run gets it."""
    import signal

    import ddfho.train as train_module

    cfg = Config.from_dict(test_cfg.to_dict())
    cfg.train.num_workers, cfg.train.checkpoint_every, cfg.train.batch_size = 1, 100, 1  # the worker mid-epoch
    real_loss, steps, survived = train_module.compute_loss, [], []

    def children():  # this process's DataLoader workers (other tests may have left other children)
        pid = os.getpid()
        kids = [int(c) for t in os.listdir(f"/proc/{pid}/task")
                for c in Path(f"/proc/{pid}/task/{t}/children").read_text().split()]
        return [k for k in kids if Path(f"/proc/{k}/comm").read_text().strip() == "pt_data_worker"]

    def loss_then_sigterm_all(model, *a, **k):
        if model.training:
            steps.append(1)
            if len(steps) == 2:
                workers = children()
                assert workers, "the loader should run a worker process"
                for pid in workers:
                    os.kill(pid, signal.SIGTERM)
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.3)  # a killed worker is a zombie within milliseconds
                survived.extend(not _dead(pid) for pid in workers)
        return real_loss(model, *a, **k)

    monkeypatch.setattr(train_module, "compute_loss", loss_then_sigterm_all)
    stopped = train(cfg, train_data, tmp_path / "run", progress=False)
    assert survived and all(survived)  # the workers left the signal to the trainer, which ended them itself
    assert stopped["stopped_by"] == "SIGTERM" and stopped["steps"] == 2
    assert read_checkpoint(tmp_path / "run/checkpoints/last.pt")["step"] == 2
