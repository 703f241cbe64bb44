"""The random part of a rendered sample: skin, object material, lights, background.

Pure numpy (never imports bpy), so a sample's look can be drawn, stored in its
metadata (:meth:`Appearance.to_dict`) and rebuilt later (:meth:`Appearance.from_dict`)
without Blender. :func:`sample_appearance` draws everything from one
``numpy.random.Generator``: the same generator state gives the same
:class:`Appearance`, and the same appearance renders the same image (the Cycles seed
is part of it).

Colours are **linear** RGB in [0, 1] (what a Principled BSDF takes); lights are
placed relative to the subject (the centre of the hand and object bounding box) in
the OpenCV camera frame, so an appearance is independent of where the geometry is.
"""

from __future__ import annotations

import colorsys
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError

log = logging.getLogger(__name__)

#: Image suffixes looked for in a background folder (formats both Pillow and Blender read).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".tga")

#: Anchor skin tones: the 10 swatches of the Monk Skin Tone scale (sRGB hex, light to
#: dark). Skin colours are drawn continuously between neighbouring anchors.
SKIN_TONES_SRGB_HEX = (
    "f6ede4", "f3e7db", "f7ead0", "eadaba", "d7bd96",
    "a07e56", "825c43", "604134", "3a312a", "292420",
)

#: Measured: rendered linear value of a white Principled BSDF (roughness 1) facing a
#: light, relative to an ideal white Lambertian surface.
WHITE_PRINCIPLED_GAIN = 0.68

PROCEDURAL_BACKGROUNDS = ("noise", "voronoi", "wave", "checker")
OBJECT_TEXTURES = ("noise", "voronoi", "wave", "checker")


def srgb_to_linear(c) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear (the IEC 61966-2-1 curve)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c) -> np.ndarray:
    """Linear values in [0, 1] -> sRGB-encoded (inverse of :func:`srgb_to_linear`)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def _hex_to_srgb(h: str) -> np.ndarray:
    return np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)], dtype=np.float64) / 255.0


SKIN_TONES_LINEAR = np.stack([srgb_to_linear(_hex_to_srgb(h)) for h in SKIN_TONES_SRGB_HEX])


def _tuple(x) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(x, dtype=np.float64).ravel())


@dataclass
class SkinSpec:
    """Principled BSDF skin: base colour (linear RGB), subsurface, roughness, variation.

    ``tone`` is the continuous position on the Monk scale (0 = lightest anchor,
    9 = darkest). ``subsurface_scale`` is in metres (the hand is in metres), and
    ``variation`` the amplitude of a low-frequency noise that darkens/reddens the
    colour in patches (0 = uniform), at ``variation_scale`` cycles per metre.
    """

    tone: float
    color: tuple[float, float, float]
    subsurface_weight: float
    subsurface_radius: tuple[float, float, float]
    subsurface_scale: float
    roughness: float
    specular: float
    variation: float
    variation_scale: float


@dataclass
class TextureSpec:
    """A procedural texture mixing two colours: ``kind`` in noise/voronoi/wave/checker."""

    kind: str
    color: tuple[float, float, float]  # second colour (linear RGB); the first is the base colour
    scale: float
    detail: float
    distortion: float


@dataclass
class ObjectMaterialSpec:
    """Principled BSDF for the object: base colour (linear RGB), roughness, metallic,
    optional procedural texture (in the object's generated 0..1 box coordinates)."""

    color: tuple[float, float, float]
    roughness: float
    metallic: float
    texture: TextureSpec | None = None


@dataclass
class LightSpec:
    """One light, placed relative to the subject centre ``c`` (OpenCV camera frame).

    The light sits at ``c + distance * direction`` (``direction`` a unit vector in
    the camera frame pointing from the subject to the light; its z is negative, i.e.
    towards the camera side) and faces ``c``. ``kind`` is ``'POINT'`` (``size`` =
    radius, m) or ``'AREA'`` (``size`` = side of a square, m); ``power`` in Blender
    watts; ``color`` linear RGB.
    """

    kind: str
    direction: tuple[float, float, float]
    distance: float
    power: float
    size: float
    color: tuple[float, float, float]


@dataclass
class BackgroundSpec:
    """What the camera sees behind the subject (never in masks or depth).

    ``kind='image'``: ``path`` shown to fill the frame (centre crop keeping its aspect,
    then ``zoom`` >= 1 with the crop centre moved by ``offset`` (fractions of the free
    range, -1..1) and an optional horizontal ``flip``). ``kind='procedural'``: a
    ``texture`` (noise/voronoi/wave/checker) between ``color`` and ``texture.color``.
    ``ambient_color`` / ``ambient_strength``: the uniform world light that reaches the
    subject (the background itself is seen only by camera rays).
    """

    kind: str
    ambient_color: tuple[float, float, float]
    ambient_strength: float
    path: str | None = None
    image_size: tuple[int, int] | None = None  # (width, height) in pixels
    zoom: float = 1.0
    offset: tuple[float, float] = (0.0, 0.0)
    flip: bool = False
    color: tuple[float, float, float] | None = None
    texture: TextureSpec | None = None


@dataclass
class Appearance:
    """Everything random about a rendered sample except its geometry and camera."""

    skin: SkinSpec
    object_material: ObjectMaterialSpec
    lights: list[LightSpec]
    background: BackgroundSpec
    cycles_seed: int
    extras: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain-JSON form (lists, floats, strings) for sample metadata."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Appearance":
        """Inverse of :meth:`to_dict`."""

        def tex(x):
            return None if x is None else TextureSpec(**{**x, "color": tuple(x["color"])})

        skin = dict(d["skin"])
        skin["color"] = tuple(skin["color"])
        skin["subsurface_radius"] = tuple(skin["subsurface_radius"])
        om = dict(d["object_material"])
        om["color"], om["texture"] = tuple(om["color"]), tex(om.get("texture"))
        lights = [LightSpec(**{**li, "direction": tuple(li["direction"]), "color": tuple(li["color"])})
                  for li in d["lights"]]
        bg = dict(d["background"])
        bg["ambient_color"] = tuple(bg["ambient_color"])
        bg["offset"] = tuple(bg.get("offset", (0.0, 0.0)))
        for k in ("image_size", "color"):
            if bg.get(k) is not None:
                bg[k] = tuple(bg[k])
        bg["texture"] = tex(bg.get("texture"))
        return cls(skin=SkinSpec(**skin), object_material=ObjectMaterialSpec(**om), lights=lights,
                   background=BackgroundSpec(**bg), cycles_seed=int(d["cycles_seed"]),
                   extras=dict(d.get("extras", {})))


# --------------------------------------------------------------------------- draws

def _hsv_linear(rng: np.random.Generator, s_range, v_range) -> tuple[float, float, float]:
    """A random colour drawn in (display) HSV, returned as linear RGB."""
    h = rng.uniform(0.0, 1.0)
    s = rng.uniform(*s_range)
    v = rng.uniform(*v_range)
    return _tuple(srgb_to_linear(colorsys.hsv_to_rgb(h, s, v)))


def sample_skin(rng: np.random.Generator) -> SkinSpec:
    """A skin material with a tone drawn uniformly along the Monk scale (light to dark)."""
    tone = rng.uniform(0.0, len(SKIN_TONES_LINEAR) - 1.0)
    i = min(int(tone), len(SKIN_TONES_LINEAR) - 2)
    f = tone - i
    lin = (1 - f) * SKIN_TONES_LINEAR[i] + f * SKIN_TONES_LINEAR[i + 1]
    # The swatches are display colours; an albedo is a little darker. Jitter brightness
    # and redness slightly so that two draws of the same tone differ.
    lin = lin * rng.uniform(0.7, 0.85)
    # Living skin is redder than the swatches (blood under the surface; the lightest
    # swatches would otherwise render as grey plaster, which hand detectors miss).
    red = rng.uniform(0.04, 0.14)
    lin = lin * np.array([1.0, 1.0 - red, 1.0 - 1.4 * red])
    return SkinSpec(
        tone=float(tone),
        color=_tuple(np.clip(lin, 0.0, 1.0)),
        subsurface_weight=float(rng.uniform(0.3, 0.7)),
        subsurface_radius=_tuple(np.array([1.0, 0.55, 0.4]) * rng.uniform(0.9, 1.1, size=3)),
        subsurface_scale=float(rng.uniform(0.0015, 0.004)),
        roughness=float(rng.uniform(0.35, 0.6)),
        specular=float(rng.uniform(0.3, 0.6)),
        variation=float(rng.uniform(0.0, 0.15)),
        variation_scale=float(rng.uniform(20.0, 80.0)),
    )


def _sample_texture(rng: np.random.Generator, kinds, scale_range) -> TextureSpec:
    return TextureSpec(
        kind=str(kinds[rng.integers(len(kinds))]),
        color=_hsv_linear(rng, (0.0, 1.0), (0.1, 0.95)),
        scale=float(rng.uniform(*scale_range)),
        detail=float(rng.uniform(0.0, 6.0)),
        distortion=float(rng.uniform(0.0, 3.0)),
    )


def sample_object_material(rng: np.random.Generator, texture_probability: float = 0.5) -> ObjectMaterialSpec:
    """Random HSV base colour, roughness in [0.1, 0.9]; mostly dielectric, a quarter metallic."""
    color = _hsv_linear(rng, (0.05, 1.0), (0.15, 0.95))
    roughness = float(rng.uniform(0.1, 0.9))
    metallic = float(rng.uniform(0.5, 1.0)) if rng.uniform() < 0.25 else float(rng.uniform(0.0, 0.1))
    texture = _sample_texture(rng, OBJECT_TEXTURES, (2.0, 15.0)) if rng.uniform() < texture_probability else None
    return ObjectMaterialSpec(color=color, roughness=roughness, metallic=metallic, texture=texture)


def _white_light_color(rng: np.random.Generator) -> tuple[float, float, float]:
    """Between warm (tungsten-ish) and cool (overcast-ish) white, max channel 1."""
    f = rng.uniform()
    warm, cool = np.array([1.0, 0.82, 0.64]), np.array([0.85, 0.92, 1.0])
    c = (1 - f) * warm + f * cool
    return _tuple(c / c.max())


def sample_lights(rng: np.random.Generator, n_range=(1, 3), max_angle_deg: float = 70.0) -> list[LightSpec]:
    """1-3 point/area lights on the camera side of the subject.

    Directions are uniform (by area) on the spherical cap of half-angle
    ``max_angle_deg`` around the subject->camera axis (-z of the camera frame), at
    0.3-1.0 m from the subject. Power is set from a target exposure: a white
    Principled BSDF patch facing the lights renders at about linear value ``level``
    in [0.4, 0.9] (shared between the lights; plus ambient), so lighting is neither
    blown out nor black whatever the distance.
    """
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    total_level = rng.uniform(0.4, 0.9)
    weights = rng.dirichlet(np.full(n, 2.0))
    cos_max = np.cos(np.radians(max_angle_deg))
    lights = []
    for k in range(n):
        cos_t = rng.uniform(cos_max, 1.0)
        sin_t = np.sqrt(1.0 - cos_t ** 2)
        phi = rng.uniform(0.0, 2.0 * np.pi)
        direction = np.array([sin_t * np.cos(phi), sin_t * np.sin(phi), -cos_t])
        distance = float(rng.uniform(0.3, 1.0))
        kind = "AREA" if rng.uniform() < 0.5 else "POINT"
        size = float(rng.uniform(0.1, 0.5)) if kind == "AREA" else float(rng.uniform(0.01, 0.08))
        level = total_level * weights[k]
        # Blender lights: a white Lambertian patch facing a point light of power P at
        # distance r has radiance P / (4 pi^2 r^2); an area light (small against r)
        # P / (pi^2 r^2) (it emits into a hemisphere only, with cosine falloff). A
        # white Principled BSDF (roughness 1) renders at 0.68 of that (measured with
        # Cycles 5.0, both kinds), hence WHITE_PRINCIPLED_GAIN.
        factor = 4.0 * np.pi ** 2 if kind == "POINT" else np.pi ** 2
        power = float(level * factor * distance ** 2 / WHITE_PRINCIPLED_GAIN)
        lights.append(LightSpec(kind=kind, direction=_tuple(direction), distance=distance, power=power,
                                size=size, color=_white_light_color(rng)))
    return lights


def list_background_images(folder: str | os.PathLike) -> list[Path]:
    """Image files (by suffix) directly in ``folder``, sorted by name (for reproducibility)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DdfhoError(f"background folder '{folder}' does not exist; pass a folder of images")
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def _read_image_info(path: Path) -> tuple[tuple[int, int], np.ndarray] | None:
    """(width, height) and the mean linear colour of an image, or None if it can't be read."""
    try:
        from PIL import Image

        with Image.open(path) as im:
            size = im.size
            im.draft("RGB", (64, 64))  # fast path for JPEG
            small = im.convert("RGB").resize((16, 16))
        if size[0] <= 0 or size[1] <= 0:
            return None
        mean = srgb_to_linear(np.asarray(small, dtype=np.float64) / 255.0).reshape(-1, 3).mean(0)
        return size, mean
    except Exception as exc:  # Pillow raises many kinds (OSError, SyntaxError, ValueError, ...)
        log.warning("skipping unreadable background image %s (%s)", path, exc)
        return None


def _background_list(backgrounds) -> tuple[list[Path], str]:
    """Normalise ``backgrounds`` (a folder or a list of paths) -> (paths, description)."""
    if isinstance(backgrounds, (str, os.PathLike)):
        paths = list_background_images(backgrounds)
        return paths, f"background folder '{backgrounds}'"
    paths = [Path(p) for p in backgrounds]
    folders = sorted({str(p.parent) for p in paths})
    where = f"background folder '{folders[0]}'" if len(folders) == 1 else f"background images in {folders}"
    return paths, where


def sample_background(rng: np.random.Generator, backgrounds=None, image_probability: float = 1.0) -> BackgroundSpec:
    """A background image from ``backgrounds`` (folder or list of paths) or a procedural one.

    With ``backgrounds`` given, an image is used with probability ``image_probability``
    (default: always). Unreadable images are skipped with a logged warning and another
    is drawn; if none can be read, :class:`DdfhoError` names the folder.
    """
    ambient_strength = float(rng.uniform(0.05, 0.4))
    if backgrounds is not None:
        paths, where = _background_list(backgrounds)
        if not paths:
            raise DdfhoError(f"{where} has no images ({', '.join(IMAGE_SUFFIXES)}); add images or pass another folder")
        use_image = rng.uniform() < image_probability
        if use_image:
            order = rng.permutation(len(paths))
            for i in order:
                info = _read_image_info(paths[i])
                if info is None:
                    continue
                size, mean = info
                # Ambient light tinted by the picture (half way to white), as an environment would.
                amb = 0.5 * mean / max(mean.max(), 1e-3) + 0.5
                return BackgroundSpec(
                    kind="image", path=str(paths[i]), image_size=(int(size[0]), int(size[1])),
                    zoom=float(rng.uniform(1.0, 1.3)), offset=_tuple(rng.uniform(-1.0, 1.0, size=2)),
                    flip=bool(rng.uniform() < 0.5),
                    ambient_color=_tuple(amb / amb.max()), ambient_strength=ambient_strength,
                )
            raise DdfhoError(f"{where} has no readable images (all {len(paths)} failed to open); "
                             "replace the broken files or pass another folder")
    color = _hsv_linear(rng, (0.0, 0.9), (0.1, 0.9))
    texture = _sample_texture(rng, PROCEDURAL_BACKGROUNDS, (2.0, 30.0))
    amb = 0.5 * (np.array(color) + np.array(texture.color)) + 0.5
    return BackgroundSpec(kind="procedural", color=color, texture=texture,
                          ambient_color=_tuple(amb / amb.max()), ambient_strength=ambient_strength)


def sample_appearance(rng: np.random.Generator, backgrounds=None) -> Appearance:
    """Draw a full :class:`Appearance` from ``rng`` (reproducible for a generator state).

    Args:
        rng: a ``numpy.random.Generator``; all randomness comes from it.
        backgrounds: ``None`` (procedural backgrounds), a folder of images, or a list
            of image paths.
    """
    if not isinstance(rng, np.random.Generator):
        raise DdfhoError("rng must be a numpy.random.Generator; pass numpy.random.default_rng(seed)")
    skin = sample_skin(rng)
    material = sample_object_material(rng)
    lights = sample_lights(rng)
    background = sample_background(rng, backgrounds)
    seed = int(rng.integers(0, 2 ** 31 - 1))
    return Appearance(skin=skin, object_material=material, lights=lights, background=background, cycles_seed=seed)
