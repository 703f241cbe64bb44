"""Appearance draws are reproducible and sensible; inputs are checked; bpy stays clean."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from render_reference import mesh_of

from ddfho.errors import DdfhoError
from ddfho.render import Appearance, sample_appearance
from ddfho.render.appearance import SKIN_TONES_LINEAR

K64 = np.array([[150.0, 0.0, 31.5], [0.0, 150.0, 31.5], [0.0, 0.0, 1.0]])


def test_sample_appearance_is_deterministic_for_a_seed():
    a = sample_appearance(np.random.default_rng(7))
    b = sample_appearance(np.random.default_rng(7))
    c = sample_appearance(np.random.default_rng(8))
    assert a == b and a.to_dict() == b.to_dict()
    assert a != c


def test_appearance_round_trips_through_json():
    for seed in range(5):
        a = sample_appearance(np.random.default_rng(seed))
        d = json.loads(json.dumps(a.to_dict()))
        assert Appearance.from_dict(d) == a


def test_appearance_ranges():
    tones = []
    for seed in range(200):
        a = sample_appearance(np.random.default_rng(seed))
        tones.append(a.skin.tone)
        assert all(0.0 <= x <= 1.0 for x in a.skin.color)
        assert a.skin.color[0] >= a.skin.color[2]  # skin: red over blue
        om = a.object_material
        assert all(0.0 <= x <= 1.0 for x in om.color) and 0.1 <= om.roughness <= 0.9 and 0 <= om.metallic <= 1
        assert 1 <= len(a.lights) <= 3
        for li in a.lights:
            d = np.array(li.direction)
            assert abs(np.linalg.norm(d) - 1) < 1e-9 and d[2] < 0  # towards the camera side
            assert li.power > 0 and li.kind in ("POINT", "AREA")
        assert a.background.kind == "procedural"
        assert 0 <= a.cycles_seed < 2 ** 31
    # the tones cover the whole scale, light to dark
    assert min(tones) < 1.0 and max(tones) > len(SKIN_TONES_LINEAR) - 2
    lum = [sample_appearance(np.random.default_rng(s)).skin.color[1] for s in range(50)]
    assert max(lum) / min(lum) > 10


def test_sample_appearance_needs_a_generator():
    with pytest.raises(DdfhoError, match="Generator"):
        sample_appearance(7)


def test_invalid_camera_or_mesh_is_a_ddfho_error():
    from ddfho.render import render_sample

    box = mesh_of(trimesh.creation.box((0.05, 0.05, 0.05)), (0, 0, 0.5))
    bad_fx = K64.copy()
    bad_fx[1, 1] = 160.0
    cases = [
        (dict(K=bad_fx, width=64, height=64), "fx"),
        (dict(K=np.eye(4), width=64, height=64), "K"),
        (dict(K=K64, width=0, height=64), "width"),
        (dict(K=K64, width=64, height=64.5), "height"),
        (dict(K=K64, width=64, height=64, R=2 * np.eye(3)), "rotation"),
    ]
    for kw, match in cases:
        with pytest.raises(DdfhoError, match=match):
            render_sample(box, box, **kw)
    with pytest.raises(DdfhoError, match="object_mesh"):
        render_sample(box, (np.zeros((4, 2)), np.zeros((1, 3), int)), K64, 64, 64, device="cpu")
    with pytest.raises(DdfhoError, match="hand_mesh.*outside"):
        render_sample((np.zeros((3, 3)), np.array([[0, 1, 5]])), box, K64, 64, 64, device="cpu")


def test_importing_ddfho_render_does_not_import_bpy():
    code = ("import sys, numpy as np; import ddfho, ddfho.render, ddfho.geometry, ddfho.hand; "
            "from ddfho.render import sample_appearance; sample_appearance(np.random.default_rng(0)); "
            "assert 'bpy' not in sys.modules, 'bpy imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.bpy
def test_render_is_reproducible_and_leaves_blender_empty():
    import bpy
    from ddfho.render import render_sample

    hand = mesh_of(trimesh.creation.icosphere(2, 0.02), (-0.02, 0.0, 0.45))
    obj = mesh_of(trimesh.creation.cylinder(0.02, 0.06), (0.02, 0.0, 0.5))
    app = sample_appearance(np.random.default_rng(11))
    a = render_sample(hand, obj, K64, 64, 64, appearance=app, samples=2, device="cpu")
    b = render_sample(hand, obj, K64, 64, 64, appearance=app, samples=2, device="cpu")
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.segm, b.segm)
    assert a.device == "CPU" and a.seconds > 0 and set(a.timings) >= {"scene", "render_rgb", "render_passes"}
    for coll in (bpy.data.objects, bpy.data.meshes, bpy.data.materials, bpy.data.images, bpy.data.lights):
        assert len(coll) == 0
    # without a given appearance, one is drawn from rng
    c = render_sample(hand, obj, K64, 64, 64, rng=np.random.default_rng(11), samples=2, device="cpu")
    assert c.appearance == app and np.array_equal(c.rgb, a.rgb)


@pytest.mark.bpy
def test_device_choice():
    import bpy
    from ddfho.render import select_device

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    assert select_device(scene, "cpu") == "CPU" and scene.cycles.device == "CPU"
    auto = select_device(scene, "auto")
    with pytest.raises(DdfhoError, match="device"):
        select_device(scene, "tpu")
    if auto == "CPU":  # no GPU here: asking for one is a clear error
        with pytest.raises(DdfhoError, match="no Cycles GPU"):
            select_device(scene, "gpu")
    else:
        assert scene.cycles.device == "GPU" and select_device(scene, "gpu") == auto


@pytest.mark.bpy
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hand_is_lit_like_skin(posed_hand, seed):
    """Across draws (skin tone, lights), the hand is neither black nor blown out and
    keeps a skin hue (red over blue)."""
    from ddfho.render import render_sample

    K = np.array([[110.0, 0.0, 47.5], [0.0, 110.0, 47.5], [0.0, 0.0, 1.0]])
    obj = mesh_of(trimesh.creation.box((0.04, 0.04, 0.04)), (0.07, 0.0, 0.5))
    res = render_sample(posed_hand, obj, K, 96, 96, appearance=sample_appearance(np.random.default_rng(seed)),
                        samples=4, device="cpu")
    px = res.rgb[res.segm == 1].astype(float)
    assert len(px) > 500
    assert (px.max(1) >= 254).mean() < 0.05  # not blown out
    assert px.mean() > 8  # not black
    assert px[:, 0].mean() > px[:, 2].mean()


@pytest.mark.bpy
def test_denoised_render_keeps_the_colours_without_the_grain(posed_hand):
    """``ddfho synth`` renders denoised (a photo-trained hand detector needs it): the
    denoiser must remove the path tracer's pixel noise on the skin, not change its
    colour (the guides are prefiltered the fast way, ddfho.render.cycles)."""
    from scipy import ndimage

    from ddfho.render import render_sample

    K = np.array([[110.0, 0.0, 47.5], [0.0, 110.0, 47.5], [0.0, 0.0, 1.0]])
    obj = mesh_of(trimesh.creation.box((0.04, 0.04, 0.04)), (0.07, 0.0, 0.5))
    app = sample_appearance(np.random.default_rng(3))
    raw, clean = (render_sample(posed_hand, obj, K, 96, 96, appearance=app, samples=4, device="cpu", denoise=d)
                  for d in (False, True))
    inner = ndimage.binary_erosion(raw.segm == 1, iterations=2)  # the skin, off its edges
    assert inner.sum() > 150 and np.array_equal(raw.segm, clean.segm)

    def grain(rgb):  # pixel-to-pixel noise: the high-pass residue of a 3x3 median
        g = rgb.astype(float).mean(axis=2)
        return np.abs(g - ndimage.median_filter(g, size=3))[inner].mean()

    assert grain(clean.rgb) < 0.3 * grain(raw.rgb)
    assert np.abs(clean.rgb[inner].astype(float).mean(0) - raw.rgb[inner].astype(float).mean(0)).max() < 4
