"""Cycles settings for ddfho's data renders, and the render device choice.

Device choice (``device='auto'``) follows BlenderProc: try the GPU back-ends in the
order OPTIX, CUDA, HIP, ONEAPI, METAL through the Cycles add-on preferences
(``bpy.context.preferences.addons['cycles'].preferences``), use the first that lists
a device (all its devices enabled, the CPU not added), and fall back to the CPU.
``'gpu'`` insists on a GPU (:class:`DdfhoError` if there is none), ``'cpu'`` never
probes. The preferences are factory-reset with every sample, so the choice is made
again each time; the probe result is cached for the process.

Colour management is ``Standard`` (plain sRGB display transform, no AgX/Filmic
tone curve, no look, exposure 0, no dithering), so an albedo or a background pixel
comes out as chosen.
"""

from __future__ import annotations

import logging

from ddfho.errors import DdfhoError

log = logging.getLogger(__name__)

GPU_BACKENDS = ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL")
DEVICES = ("auto", "cpu", "gpu")

_probe_cache: dict[str, list[tuple[str, str]]] = {}

#: OIDN's prefilter of the albedo and normal guide passes when denoising.  Blender's
#: default, ``ACCURATE``, runs the network on each guide pass too (three passes in
#: all); ``FAST`` keeps the guides as rendered.  On the data renders (256 px, 16
#: samples, docs/render.md) it cuts the denoised beauty render from 7.2 to 3.2 s on one
#: thread (2.7-3.8 s not denoised) and changes the image by 48-50 dB PSNR (a level of
#: 8-bit noise here and there).
DENOISE_PREFILTER = "FAST"


def _gpu_devices(prefs, backend: str) -> list:
    """The enabled-able device entries of ``backend`` (empty if it is unsupported here)."""
    import bpy

    # compute_device_type is a dynamic enum: its items come from this function (the
    # back-ends this Blender build supports), not from bl_rna.
    allowed = {item[0] for item in prefs.get_device_types(bpy.context)}
    if backend not in allowed:
        return []
    if backend in _probe_cache and not _probe_cache[backend]:
        return []
    prefs.compute_device_type = backend
    devices = [d for d in prefs.get_devices_for_type(backend) if d.type == backend]
    _probe_cache[backend] = [(d.name, d.id) for d in devices]
    return devices


def select_device(scene, device: str = "auto") -> str:
    """Set ``scene.cycles.device`` (and the Cycles preferences); return e.g. ``'CPU'`` or
    ``'OPTIX: NVIDIA H100 80GB HBM3'``."""
    import bpy

    if device not in DEVICES:
        raise DdfhoError(f"device {device!r} is not one of {DEVICES}; pass 'auto', 'cpu' or 'gpu'")
    prefs = bpy.context.preferences.addons["cycles"].preferences
    if device != "cpu":
        for backend in GPU_BACKENDS:
            try:
                devices = _gpu_devices(prefs, backend)
            except Exception as exc:  # a broken driver must not stop a CPU render
                log.warning("Cycles %s device query failed (%s); trying the next back-end", backend, exc)
                _probe_cache[backend] = []
                continue
            if devices:
                for d in prefs.devices:
                    d.use = d.type == backend
                scene.cycles.device = "GPU"
                return f"{backend}: " + ", ".join(d.name for d in devices)
        if device == "gpu":
            raise DdfhoError("no Cycles GPU device found (tried " + ", ".join(GPU_BACKENDS)
                             + "); use device='cpu' or 'auto'")
    prefs.compute_device_type = "NONE"
    scene.cycles.device = "CPU"
    return "CPU"


#: CPU threads Cycles renders with; 0: one per core (Blender's "AUTO").  Worker processes
#: of ``ddfho synth --workers N`` set their share (:func:`set_render_threads`), so N
#: workers do not each start a thread per core.
_RENDER_THREADS = 0


def set_render_threads(threads: int) -> None:
    """Render with ``threads`` CPU threads from now on in this process (0: one per core)."""
    global _RENDER_THREADS
    _RENDER_THREADS = max(0, int(threads))


def configure_cycles(scene, samples: int = 16, device: str = "auto", denoise: bool = False) -> str:
    """Configure ``scene`` for a Cycles data render; return the device used.

    Args:
        scene: a ``bpy.types.Scene`` (its resolution is the camera's, set by
            :func:`ddfho.render.scene.build_scene`).
        samples: path-traced samples per pixel (fixed: no adaptive sampling).
        device: ``'auto'`` (GPU if any, else CPU), ``'cpu'`` or ``'gpu'``.
        denoise: OpenImageDenoise on the beauty render, guides prefiltered with
            :data:`DENOISE_PREFILTER` (adds well under a second at 256 px on a CPU).
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise DdfhoError(f"samples = {samples!r} must be a positive integer")
    scene.render.engine = "CYCLES"
    used = select_device(scene, device)
    c = scene.cycles
    c.samples = samples
    c.use_adaptive_sampling = False
    c.use_denoising = bool(denoise)
    if denoise:
        c.denoiser = "OPENIMAGEDENOISE"
        c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
        c.denoising_prefilter = DENOISE_PREFILTER
    c.pixel_filter_type = "BLACKMAN_HARRIS"  # Blender's default, as ObMan rendered
    c.filter_width = 1.5
    # Light transport: enough bounces for skin and glossy objects, no caustics,
    # clamped indirect light against fireflies at low sample counts.
    c.max_bounces = 6
    c.diffuse_bounces = 3
    c.glossy_bounces = 3
    c.transmission_bounces = 4
    c.transparent_max_bounces = 4
    c.volume_bounces = 0
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.sample_clamp_indirect = 10.0
    # Tiles of 256 px (one tile at ObMan's size) keep memory small for big frames.
    c.use_auto_tile = True
    c.tile_size = 256
    r = scene.render
    r.use_persistent_data = False
    r.film_transparent = False
    r.dither_intensity = 0.0
    if _RENDER_THREADS:
        r.threads_mode, r.threads = "FIXED", _RENDER_THREADS
    else:
        r.threads_mode = "AUTO"
    vs = scene.view_settings
    scene.display_settings.display_device = "sRGB"
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    vs.use_curve_mapping = False
    return used
