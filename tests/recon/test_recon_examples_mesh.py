"""The meshing on the shipped examples: from a perfect DDF (the true object's, asked on
the very rays each quality level asks) the mesh must keep that accuracy; and what
``ddfho reconstruct`` writes for a user."""

import numpy as np
import pytest
import torch
import trimesh

from ddfho.cli import main
from ddfho.data import batch as keys
from ddfho.ddf.casting import RayCaster
from ddfho.examples import example
from ddfho.hand.pose_file import read_pose_file
from ddfho.metrics import evaluate_points, sample_surface
from ddfho.recon.inputs import inference_item, read_camera
from ddfho.recon.reconstruct import Reconstructor


class TrueDDF(torch.nn.Module):
    """Stands in for a trained model: answers every ray with the true object's first
    hit (Embree), so the reconstruction path alone decides the mesh's accuracy."""

    def __init__(self, mesh_n: trimesh.Trimesh):
        super().__init__()
        self.caster = RayCaster(mesh_n)

    def encode_image(self, batch):
        return None

    def query(self, pyramid, batch, origins, dirs):
        hit, dist = self.caster(origins[0].double().numpy(), dirs[0].double().numpy())
        return {"vis_logit": torch.as_tensor(np.where(hit, 20.0, -20.0))[None], "dist": torch.as_tensor(dist)[None]}


@pytest.fixture(scope="module")
def cfg():
    from ddfho.config import load_config
    from tests.fixed_models import ROOT

    return load_config(ROOT / "configs" / "cpu.yaml")


@pytest.mark.parametrize("quality", ["draft", "normal"])
@pytest.mark.parametrize("name", ["bottle", "camera", "can", "knife"])
def test_the_true_ddf_of_each_example_meshes_to_f5_above_0_95(cfg, name, quality):
    from ddfho.data.transforms import load_rgb

    ex = example(name)
    img = load_rgb(ex.image)
    K = read_camera(ex.camera, img.shape[1], img.shape[0])
    item, _ = inference_item(img, K, read_pose_file(ex.hand), cfg)
    c2n = np.linalg.inv(item[keys.NORM_TO_CAM].double().numpy())
    gt = trimesh.load(ex.ground_truth, force="mesh")
    model = TrueDDF(trimesh.Trimesh(gt.vertices @ c2n[:3, :3].T + c2n[:3, 3], gt.faces, process=False))
    r = Reconstructor(model, cfg, quality=quality, threshold=0.5)(item)
    mesh = trimesh.Trimesh(r.vertices_camera, r.faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    s = evaluate_points(sample_surface(mesh, n=12000, seed=0), sample_surface(gt, n=12000, seed=1))
    assert s["f@5mm"] >= 0.95, s


def test_reconstruct_an_example_writes_a_coloured_watertight_mesh(tmp_path, capsys):
    out = tmp_path / "can.glb"
    assert main(["reconstruct", "--example", "can", "-o", str(out), "--quality", "draft", "--quiet"]) == 0
    mesh = trimesh.load(out, force="mesh", process=False)
    assert trimesh.Trimesh(mesh.vertices, mesh.faces).is_watertight
    assert mesh.visual.kind == "vertex"
    rgb = np.asarray(mesh.visual.vertex_colors)[:, :3].astype(int)
    assert rgb.std(axis=0).max() > 5  # taken from the photo, not one flat colour
    plain = tmp_path / "plain.ply"
    assert main(["reconstruct", "--example", "can", "-o", str(plain), "--quality", "draft", "--quiet",
                 "--no-colour"]) == 0
    assert trimesh.load(plain, process=False).visual.kind != "vertex"


def test_reconstruct_refuses_a_bad_suffix_and_a_missing_image_first(tmp_path, capsys, monkeypatch):
    import ddfho.recon.photo

    def never(*a, **k):
        raise AssertionError("the model ran before the inputs were checked")

    monkeypatch.setattr(ddfho.recon.photo, "reconstruct_mesh", never)
    assert main(["reconstruct", "--example", "can", "-o", str(tmp_path / "out.xyz")]) == 2
    assert "cannot write a mesh as '.xyz'; use .obj, .ply, .stl, .glb or .off" in capsys.readouterr().err
    assert main(["reconstruct", "--image", str(tmp_path / "missing.png"), "-o", str(tmp_path / "out.glb")]) == 2
    err = capsys.readouterr().err
    assert "missing.png is missing; check the path given to --image" in err and "dataset" not in err
    assert not list(tmp_path.iterdir())
