"""Learning-rate schedules (warm-up, cosine / linear decay) and the weight average (EMA):
their values, the EMA's checkpoint round trip, and exact resumes with both on."""

import csv
import math

import pytest
import torch
from torch import nn

from ddfho.checkpoint import read_checkpoint, save_checkpoint
from ddfho.config import Config
from ddfho.errors import DdfhoError
from ddfho.model.ema import WeightAverage
from ddfho.train import lr_factor, train


def test_lr_factor_warms_up_then_decays_to_the_final_fraction():
    total, warm = 111, 10  # p = (step - warm) / (total - 1 - warm): one half at step warm + 50
    f = [lr_factor(s, total, "cosine", warm, 0.1) for s in range(total)]
    assert f[:warm] == pytest.approx([(s + 1) / warm for s in range(warm)])
    assert f[warm] == pytest.approx(1.0) and f[-1] == pytest.approx(0.1)
    assert f[warm + 50] == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 0.5)))
    assert all(a >= b for a, b in zip(f[warm:], f[warm + 1:]))  # never rises after the warm-up
    lin = [lr_factor(s, 11, "linear", 0, 0.0) for s in range(11)]
    assert lin == pytest.approx([1 - s / 10 for s in range(11)])
    assert {lr_factor(s, 50, "constant", 0, 0.0) for s in range(50)} == {1.0}
    with pytest.raises(DdfhoError, match="lr_schedule"):
        lr_factor(20, 50, "step", 0, 0.0)


def test_weight_average_follows_the_weights_and_survives_a_checkpoint(tmp_path):
    net = nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4))
    ema = WeightAverage(net, 0.9)
    w0 = net[0].weight.detach().clone()
    with torch.no_grad():
        net[0].weight.add_(1.0)
    net.train()(torch.randn(8, 3))  # batch-norm statistics move too
    ema.update(net)
    torch.testing.assert_close(ema.weights["0.weight"], w0 + 0.1)  # 0.9 old + 0.1 new
    assert ema.weights["1.num_batches_tracked"] == 1
    torch.testing.assert_close(ema.weights["1.running_mean"], 0.9 * 0 + 0.1 * net[1].running_mean)
    # round trip through a real checkpoint file
    cfg = Config()
    save_checkpoint(tmp_path / "c.pt", model=net, cfg=cfg, step=1, epoch=0, extra={"ema": ema.state_dict()})
    back = WeightAverage(net, 0.5)
    back.load_state_dict(read_checkpoint(tmp_path / "c.pt")["extra"]["ema"])
    assert back.decay == 0.9
    for k, v in ema.weights.items():
        torch.testing.assert_close(back.weights[k], v, rtol=0, atol=0)
    # applied: the average in the model for a block, the model's own weights after it
    own = net[0].weight.detach().clone()
    with back.applied(net):
        torch.testing.assert_close(net[0].weight, ema.weights["0.weight"])
    torch.testing.assert_close(net[0].weight, own, rtol=0, atol=0)
    with pytest.raises(DdfhoError, match="ema_decay"):
        WeightAverage(net, 1.0)


@pytest.mark.bpy  # the train_data fixture renders with Blender
def test_resume_with_a_schedule_and_the_average_equals_an_uninterrupted_run(train_data, test_cfg, tmp_path,
                                                                            monkeypatch):
    from ddfho.train import Trainer

    test_cfg.train.lr_schedule, test_cfg.train.warmup_steps, test_cfg.train.lr_final = "cosine", 1, 0.2
    test_cfg.train.ema_decay = 0.8
    train(test_cfg, train_data, tmp_path / "full", progress=False)

    # the same run killed during step 3 (after the checkpoint of step 2), then resumed
    log = Trainer._log

    def dies_at_step_3(self, row):
        if row["step"] == 3:
            raise KeyboardInterrupt
        log(self, row)

    monkeypatch.setattr(Trainer, "_log", dies_at_step_3)
    with pytest.raises(KeyboardInterrupt):
        train(test_cfg, train_data, tmp_path / "split", progress=False)
    monkeypatch.setattr(Trainer, "_log", log)
    assert read_checkpoint(tmp_path / "split" / "checkpoints" / "last.pt")["step"] == 2
    train(test_cfg, train_data, tmp_path / "split", resume=True, progress=False)

    full = read_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")
    split = read_checkpoint(tmp_path / "split" / "checkpoints" / "last.pt")
    assert split["step"] == 4
    for k, v in full["model"].items():
        torch.testing.assert_close(split["model"][k], v, rtol=0, atol=0, msg=k)
    for k, v in full["extra"]["ema"]["weights"].items():
        torch.testing.assert_close(split["extra"]["ema"]["weights"][k], v, rtol=0, atol=0, msg=k)
        if v.is_floating_point() and v.numel() > 1 and k.endswith("weight"):
            assert not torch.equal(v, full["model"][k]), k  # the average is not the last weights
    with open(tmp_path / "full" / "metrics.csv", newline="") as fh:
        lrs = [float(r["lr"]) for r in csv.DictReader(fh) if r["split"] == "train"]
    assert lrs == pytest.approx([test_cfg.train.lr * lr_factor(s, 4, "cosine", 1, 0.2) for s in range(4)])

    # a decaying schedule is planned over the budget: resuming with another one is refused
    longer = Config.from_dict(test_cfg.to_dict())
    longer.train.max_steps = 6
    with pytest.raises(DdfhoError, match="another config"):
        train(longer, train_data, tmp_path / "split", resume=True, progress=False)
