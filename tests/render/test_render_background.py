"""Background images: shown in the RGB, oriented like the picture, never in masks or depth;
broken or missing images give clear errors."""

import dataclasses
import logging

import numpy as np
import pytest
import trimesh
from PIL import Image

from render_reference import mesh_of

from ddfho.errors import DdfhoError
from ddfho.render import sample_appearance

W = H = 96
K96 = np.array([[200.0, 0.0, 47.5], [0.0, 200.0, 47.5], [0.0, 0.0, 1.0]])


def _scene():
    hand = mesh_of(trimesh.creation.icosphere(3, 0.03), (-0.03, 0.0, 0.45))
    obj = mesh_of(trimesh.creation.box((0.05, 0.05, 0.05)), (0.03, 0.0, 0.5))
    return hand, obj


def _render(app):
    from ddfho.render import render_sample

    hand, obj = _scene()
    return render_sample(hand, obj, K96, W, H, appearance=app, samples=2, device="cpu")


@pytest.mark.bpy
def test_red_background_image_appears_in_rgb_not_in_masks(tmp_path):
    Image.new("RGB", (64, 48), (255, 0, 0)).save(tmp_path / "red.png")
    red = _render(sample_appearance(np.random.default_rng(1), backgrounds=tmp_path))
    assert red.appearance.background.kind == "image"
    bg = red.rgb[red.segm == 0].astype(int)
    assert len(bg) > 0.5 * W * H
    assert np.median(bg[:, 0]) > 240 and np.median(bg[:, 1]) < 15 and np.median(bg[:, 2]) < 15
    # the same geometry with a procedural background: identical masks and depth
    other = _render(sample_appearance(np.random.default_rng(1)))
    assert other.appearance.background.kind == "procedural"
    assert np.array_equal(red.segm, other.segm)
    assert np.array_equal(red.depth, other.depth)
    assert np.array_equal(red.object_full_mask, other.object_full_mask)


@pytest.mark.bpy
@pytest.mark.parametrize("flip", [False, True])
def test_background_image_orientation(tmp_path, flip):
    """A wide four-colour picture (red | green over blue | white) fills the frame
    upright (centre crop), mirrored left-right when ``flip``."""
    img = np.zeros((60, 120, 3), np.uint8)
    img[:30, :60] = (255, 0, 0)
    img[:30, 60:] = (0, 255, 0)
    img[30:, :60] = (0, 0, 255)
    img[30:, 60:] = (255, 255, 255)
    Image.fromarray(img).save(tmp_path / "quad.png")
    app = sample_appearance(np.random.default_rng(2), backgrounds=[tmp_path / "quad.png"])
    app.background = dataclasses.replace(app.background, zoom=1.0, offset=(0.0, 0.0), flip=flip)
    res = _render(app)
    corners = {"tl": res.rgb[3, 3], "tr": res.rgb[3, -4], "bl": res.rgb[-4, 3], "br": res.rgb[-4, -4]}
    assert (res.segm[[3, 3, -4, -4], [3, -4, 3, -4]] == 0).all()
    want = {"tl": (255, 0, 0), "tr": (0, 255, 0), "bl": (0, 0, 255), "br": (255, 255, 255)}
    if flip:
        want = {"tl": want["tr"], "tr": want["tl"], "bl": want["br"], "br": want["bl"]}
    for k in corners:
        assert np.abs(corners[k].astype(int) - want[k]).max() < 10, (k, corners[k])


def test_empty_background_folder_names_the_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("not an image")
    with pytest.raises(DdfhoError, match=str(tmp_path)):
        sample_appearance(np.random.default_rng(0), backgrounds=tmp_path)
    with pytest.raises(DdfhoError, match="does not exist"):
        sample_appearance(np.random.default_rng(0), backgrounds=tmp_path / "missing")


def test_unreadable_images_are_skipped_with_a_warning(tmp_path, caplog):
    (tmp_path / "a_broken.png").write_bytes(b"not a png at all")
    (tmp_path / "b_broken.jpg").write_bytes(b"\xff\xd8 truncated")
    with pytest.raises(DdfhoError, match=f"{tmp_path}.*no readable images"):
        sample_appearance(np.random.default_rng(0), backgrounds=tmp_path)
    Image.new("RGB", (8, 8), (0, 0, 255)).save(tmp_path / "c_good.png")
    with caplog.at_level(logging.WARNING, logger="ddfho.render"):
        for seed in range(6):
            app = sample_appearance(np.random.default_rng(seed), backgrounds=tmp_path)
            assert app.background.path.endswith("c_good.png")
    assert "unreadable background image" in caplog.text
