"""How a run starts: warm start (``ddfho train --init``) from another checkpoint's weights,
float16 exports included (another model refused in one line), and val samples the config
cannot read refused before any training."""

import pytest
import torch

from ddfho.checkpoint import export_model, read_checkpoint
from ddfho.errors import DdfhoError
from ddfho.train import Trainer, train


@pytest.mark.bpy  # the train_data fixture renders with Blender
def test_a_warm_started_run_begins_from_the_exported_weights(train_data, test_cfg, tmp_path):
    first = train(test_cfg, train_data, tmp_path / "a", progress=False)
    exported = export_model(first["checkpoint"], tmp_path / "a16.pt")  # float16, as shipped
    source = read_checkpoint(exported)["model"]
    trainer = Trainer(test_cfg, train_data, tmp_path / "b", progress=False, init=exported)
    try:
        own = trainer.model.state_dict()
        for k, v in source.items():
            assert own[k].dtype == torch.float32 or not v.is_floating_point()
            torch.testing.assert_close(own[k], v.to(own[k].dtype), rtol=0, atol=0)
        assert trainer.step == 0  # the run itself starts afresh
    finally:
        trainer.release()
    result = trainer.run()
    assert read_checkpoint(result["checkpoint"])["extra"]["init"] == str(exported)
    # a fresh run without --init starts from other (random) weights
    cold = Trainer(test_cfg, train_data, tmp_path / "c", progress=False)
    try:
        assert any(not torch.equal(cold.model.state_dict()[k], source[k].float())
                   for k in source if source[k].is_floating_point())
    finally:
        cold.release()


@pytest.mark.bpy
def test_warm_start_from_another_model_is_refused(train_data, test_cfg, tmp_path):
    first = train(test_cfg, train_data, tmp_path / "a", progress=False)
    test_cfg.model.mlp_width = test_cfg.model.mlp_width * 2
    with pytest.raises(DdfhoError, match="does not fit this model"):
        Trainer(test_cfg, train_data, tmp_path / "b", progress=False, init=first["checkpoint"])


@pytest.mark.bpy
def test_val_samples_the_config_cannot_read_fail_before_training(train_data, test_cfg, tmp_path):
    """A val split without the ray kinds data.ray_mix asks for is refused when the run is
    set up (with the ddfho rays command to run), not at the first validation hours later."""
    import shutil

    from ddfho.data.sample_format import read_split, write_splits
    from ddfho.ddf.dataset_rays import update_dataset_rays

    root = tmp_path / "ds"
    shutil.copytree(train_data, root)
    ids = sorted(read_split(root, "train"))
    write_splits(root, {**{i: "train" for i in ids[:-1]}, ids[-1]: "val"})
    update_dataset_rays(root, {"near_miss": 500}, splits=["train"])  # the val sample keeps the original kinds
    test_cfg.data.ray_mix = {"uniform": 0.5, "near_miss": 0.5}
    test_cfg.train.val_samples = 1
    with pytest.raises(DdfhoError, match="ddfho rays"):
        Trainer(test_cfg, root, tmp_path / "run", progress=False)
    update_dataset_rays(root, {"near_miss": 500}, splits=["val"])
    Trainer(test_cfg, root, tmp_path / "run2", progress=False).release()  # now it starts


@pytest.mark.bpy
def test_samples_seen_add_up_over_warm_starts_and_resumes(train_data, test_cfg, tmp_path):
    """A model trained in sittings (warm start from the shipped model, then resumes) says how
    many samples it has seen in all, so the long run's budget counts every sitting."""
    from ddfho.checkpoint import samples_seen

    first = train(test_cfg, train_data, tmp_path / "a", progress=False)  # 4 steps of 2
    exported = export_model(first["checkpoint"], tmp_path / "a16.pt")
    assert samples_seen(read_checkpoint(exported)) == 8
    test_cfg.train.max_steps = 2
    Trainer(test_cfg, train_data, tmp_path / "b", progress=False, init=exported).run()
    test_cfg.train.max_steps = 4
    resumed = Trainer(test_cfg, train_data, tmp_path / "b", progress=False, resume=True).run()
    data = read_checkpoint(resumed["checkpoint"])
    assert data["step"] == 4 and data["extra"]["init"] == str(exported)
    assert samples_seen(data) == 8 + 4 * 2
    assert samples_seen(read_checkpoint(export_model(resumed["checkpoint"], tmp_path / "b16.pt"))) == 16
