"""`ddfho synth --objects` on meshes as users have them: broken ones are rebuilt and
counted, unusable ones refused once with a reason, textures reach the samples,
--up / --scale are settings of the dataset."""

import json
import logging

import numpy as np
import pytest
import trimesh

from ddfho.cli import build_parser, main
from ddfho.data.sample_format import read_json, read_sample
from ddfho.errors import DdfhoError
from ddfho.synth.runner import run_synth
from ddfho.synth.settings import SynthSettings, open_dataset


def _tube(path):
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.11, sections=48)
    trimesh.Trimesh(cyl.vertices, cyl.faces[np.abs(cyl.face_normals[:, 2]) < 0.5], process=False).export(path)


@pytest.mark.bpy
def test_rebuilt_and_refused_objects_are_reported_once(tmp_path, fast_settings, caplog):
    objects = tmp_path / "objects"
    objects.mkdir()
    (objects / "a_broken.obj").write_text("v 0 0 nonsense\nf 1 2 3\n")
    trimesh.creation.box([0.08, 0.05, 0.04]).export(objects / "b_box.ply")
    _tube(objects / "c_tube.ply")
    settings = fast_settings(objects_dir=str(objects), grasps_per_object=2)
    with caplog.at_level(logging.WARNING, logger="ddfho.synth"):
        report = run_synth(tmp_path / "ds", settings, num=6, progress=False)
    assert sorted(report.made) == [2, 3, 4, 5]
    assert sorted(report.failed) == [0, 1] and len(set(report.failed.values())) == 1
    assert report.rebuilt == {str(objects / "c_tube.ply"): "open"}
    (refused, reason), = report.refused.items()
    assert refused.endswith("a_broken.obj") and "export it again" in reason
    warned = [r for r in caplog.records if "a_broken.obj" in r.getMessage()]
    assert len(warned) == 1  # once per object, not per sample
    lines = report.object_lines()
    assert lines[0] == "objects: 3 used, 1 rebuilt watertight (open), 1 refused"
    assert sum("a_broken.obj" in line for line in lines) == 1
    meta = read_sample(tmp_path / "ds", 4, images=False, rays=False).meta["object"]
    assert meta["rebuilt"] == "open" and meta["look"] == "procedural"
    stored = trimesh.load(tmp_path / "ds" / meta["mesh"], process=False)
    assert stored.is_watertight


def test_up_and_scale_are_dataset_settings(tmp_path, fast_settings):
    args = build_parser().parse_args(["synth", "--out", "x", "--num", "1", "--up", "y", "--scale", "mm"])
    assert (args.up, args.scale) == ("y", "mm")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["synth", "--out", "x", "--num", "1", "--up", "w"])
    with pytest.raises(DdfhoError, match="neither a number nor a unit"):
        fast_settings(object_scale="parsecs")
    s = fast_settings(up="y", object_scale="mm")
    assert SynthSettings(**{**s.to_dict(), "categories": s.categories}) == s
    # a dataset written before these settings existed opens with their defaults
    root = tmp_path / "old"
    open_dataset(root, fast_settings())
    data = read_json(root / "dataset.json")
    del data["settings"]["up"], data["settings"]["object_scale"]
    (root / "dataset.json").write_text(json.dumps(data))
    open_dataset(root, fast_settings())
    with pytest.raises(DdfhoError, match="other settings"):
        open_dataset(root, fast_settings(up="y"))


@pytest.mark.bpy
def test_cli_up_turns_y_up_files_and_prints_the_object_summary(tmp_path, capsys):
    objects = tmp_path / "objects" / "bottle"
    objects.mkdir(parents=True)
    tall = trimesh.creation.cylinder(radius=0.03, height=0.2, sections=32)
    tall.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # its axis along y
    tall.export(objects / "y_up.ply")
    rc = main(["synth", "--out", str(tmp_path / "ds"), "--num", "1", "--objects", str(tmp_path / "objects"),
               "--up", "y", "--resolution", "64", "--focal", "120", "--samples", "2", "--rays", "4000", "--quiet"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "objects: 1 used, 0 rebuilt watertight, 0 refused" in out
    meta = read_sample(tmp_path / "ds", 0, images=False, rays=False).meta["object"]
    np.testing.assert_allclose(meta["extents"], [0.06, 0.06, 0.2], atol=2e-3)  # the axis is z now
