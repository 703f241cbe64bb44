"""Crops (K round trip, resampling) and image mode conversions."""

import numpy as np
import pytest
import torch
from PIL import Image

from ddfho.data.crop import crop_image, crop_intrinsics, square_box, to_crop_pixels, from_crop_pixels
from ddfho.data.transforms import color_jitter, load_rgb
from ddfho.errors import DdfhoError
from ddfho.geometry.camera import project


def test_crop_k_round_trip():
    rng = np.random.default_rng(0)
    K = np.array([[480.0, 0, 127.5], [0, 470.0, 120.0], [0, 0, 1]])
    pts = np.c_[rng.uniform(-0.1, 0.1, (50, 2)), rng.uniform(0.4, 0.8, 50)]
    for box in [(-0.5, -0.5, 256.0), (30.2, 41.7, 97.3), (-20.0, 100.0, 300.0)]:
        Kc = crop_intrinsics(K, box, 224)
        a = project(torch.from_numpy(pts), torch.from_numpy(Kc)).numpy()
        b = to_crop_pixels(project(torch.from_numpy(pts), torch.from_numpy(K)).numpy(), box, 224)
        np.testing.assert_allclose(a, b, atol=1e-9)
        np.testing.assert_allclose(from_crop_pixels(b, box, 224),
                                   project(torch.from_numpy(pts), torch.from_numpy(K)).numpy(), atol=1e-9)
    # the whole image at its own size is the identity
    np.testing.assert_allclose(crop_intrinsics(K, (-0.5, -0.5, 256.0), 256), K)


def test_crop_image_samples_the_right_pixels_and_pads_zero():
    img = np.arange(40 * 50 * 3, dtype=np.float32).reshape(40, 50, 3)
    # integer-aligned crop at scale 1: exact copy
    out = crop_image(img, (9.5, 4.5, 16.0), 16)
    np.testing.assert_allclose(out.permute(1, 2, 0).numpy(), img[5:21, 10:26], rtol=1e-5)
    # scale 2 nearest: each source pixel twice
    out = crop_image(img, (9.5, 4.5, 8.0), 16, mode="nearest")
    np.testing.assert_allclose(out[0, ::2, ::2].numpy(), img[5:13, 10:18, 0])
    # outside the image: zeros
    out = crop_image(img, (-100.5, -100.5, 20.0), 20)
    assert out.abs().max() == 0


def test_square_box_jitter_seeded():
    box = (10.0, 20.0, 50.0, 40.0)
    l, t, s = square_box(box, 1.5)
    assert s == pytest.approx(60.0) and l + s / 2 == pytest.approx(30.0) and t + s / 2 == pytest.approx(30.0)
    a = square_box(box, 1.5, 0.1, np.random.default_rng(3))
    b = square_box(box, 1.5, 0.1, np.random.default_rng(3))
    assert a == b and a != (l, t, s)


def test_image_modes(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 256, (6, 7, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    np.testing.assert_array_equal(load_rgb(tmp_path / "rgb.png"), rgb)
    grey = rgb[..., 0]
    Image.fromarray(grey, "L").save(tmp_path / "grey.png")
    np.testing.assert_array_equal(load_rgb(tmp_path / "grey.png"), np.repeat(grey[..., None], 3, 2))
    g16 = np.array([[0, 257, 32896, 65535]], dtype=np.uint16)
    Image.fromarray(g16).save(tmp_path / "g16.png")
    out = load_rgb(tmp_path / "g16.png")
    assert out.dtype == np.uint8 and out.shape == (1, 4, 3)
    np.testing.assert_array_equal(out[0, :, 0], [0, 1, 128, 255])
    alpha = np.array([[255, 0], [128, 255]], dtype=np.uint8)
    rgba = np.dstack([np.full((2, 2, 3), 200, np.uint8), alpha])
    Image.fromarray(rgba, "RGBA").save(tmp_path / "rgba.png")
    out = load_rgb(tmp_path / "rgba.png")
    np.testing.assert_array_equal(out[..., 0], [[200, 0], [100, 200]])  # composited on black
    pal = Image.fromarray(rgb).convert("P", palette=Image.Palette.ADAPTIVE, colors=16)
    pal.save(tmp_path / "pal.png")
    out = load_rgb(tmp_path / "pal.png")
    assert out.shape == (6, 7, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out, np.asarray(pal.convert("RGB")))


def test_unreadable_images(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"not an image at all")
    with pytest.raises(DdfhoError, match="bad.png"):
        load_rgb(tmp_path / "bad.png")
    with pytest.raises(DdfhoError, match="missing.png"):
        load_rgb(tmp_path / "missing.png")
    Image.fromarray(np.zeros((64, 64, 3), np.uint8)).save(tmp_path / "t.png")
    data = (tmp_path / "t.png").read_bytes()
    (tmp_path / "trunc.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(DdfhoError, match="trunc.png"):
        load_rgb(tmp_path / "trunc.png")


def test_color_jitter_seeded_and_bounded():
    img = torch.rand(3, 8, 8)
    a = color_jitter(img, 0.3, np.random.default_rng(1))
    b = color_jitter(img, 0.3, np.random.default_rng(1))
    assert torch.equal(a, b) and not torch.equal(a, img)
    assert a.min() >= 0 and a.max() <= 1
    assert torch.equal(color_jitter(img, 0.0, np.random.default_rng(1)), img)
