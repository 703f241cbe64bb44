"""Shipped sample inputs: exported from a rendered test sample, listed, and run by
``ddfho reconstruct --example``."""

import json

import numpy as np
import pytest
import trimesh

from ddfho.cli import main
from ddfho.errors import DdfhoError
from ddfho.examples import FILES, example, export_example, list_examples
from tests.fixed_models import fixed_checkpoint

pytestmark = pytest.mark.bpy  # the train_data fixture renders with Blender


@pytest.fixture(scope="module")
def examples_root(train_data, tmp_path_factory):
    root = tmp_path_factory.mktemp("examples")
    export_example(train_data, 0, "demo", root=root)
    return root


def test_export_writes_an_example_in_the_camera_frame(train_data, examples_root):
    from PIL import Image

    from ddfho.data.sample_format import read_sample

    ex = example("demo", root=examples_root)
    assert list_examples(examples_root) == ["demo"] and all((examples_root / "demo" / f).is_file() for f in FILES)
    s = read_sample(train_data, 0, rays=False)
    assert ex.info["index"] == 0 and ex.info["category"] == s.meta["object"]["category"]
    np.testing.assert_array_equal(np.asarray(Image.open(ex.image)), s.rgb)
    # the true object, projected with the example's K, covers the object's pixels at their depth
    K = np.asarray(json.loads(ex.camera.read_text())["K"])
    v = trimesh.load(ex.ground_truth, process=False).vertices
    uv = v @ K.T
    uv = np.round(uv[:, :2] / uv[:, 2:]).astype(int)
    h, w = s.segm.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    seen = s.segm[uv[inside, 1], uv[inside, 0]]
    assert inside.mean() > 0.9 and np.isin(seen, (1, 2)).mean() > 0.9  # object, or the hand in front of it
    obj = s.segm == 2
    nearest_seen, nearest_true = s.depth[obj].min(), v[:, 2].min()  # the hand may hide the nearest part
    assert nearest_true - 0.005 < nearest_seen < nearest_true + 0.03


def test_reconstruct_example_writes_a_mesh(examples_root, tmp_path, capsys):
    ck = fixed_checkpoint(tmp_path / "fixed.pt")
    out = tmp_path / "out.ply"
    assert main(["reconstruct", "--example", str(examples_root / "demo"), "--checkpoint", str(ck), "-o", str(out),
                 "--quality", "draft", "--quiet"]) == 0
    assert len(trimesh.load(out).vertices) > 100
    assert "example demo" in capsys.readouterr().out


def test_unknown_example_lists_the_available_ones(train_data, examples_root):
    with pytest.raises(DdfhoError, match=r"no example 'nope' \(available: demo\)"):
        example("nope", root=examples_root)
    with pytest.raises(DdfhoError, match="exists"):
        export_example(train_data, 0, "demo", root=examples_root)


def test_example_and_explicit_inputs_exclude_each_other(examples_root, tmp_path, capsys):
    assert main(["reconstruct", "--example", "demo", "--image", "x.png", "-o", str(tmp_path / "o.ply")]) == 2
    assert "drop --image" in capsys.readouterr().err
