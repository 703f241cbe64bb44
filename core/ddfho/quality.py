"""Reconstruction quality presets: the one table every interface reads (stdlib only).

The CLI, the worker protocol, the Blender add-on (whose Python has no torch) and the
reconstructor all take their preset names and settings from :data:`QUALITY_PRESETS`.
"""

from __future__ import annotations

from typing import NamedTuple


class QualityPreset(NamedTuple):
    """views: evenly spread view directions; grid: rays per side of each view's
    orthographic ray grid over the object's bounding ball (found by a coarse first
    pass; the rays within that ball's silhouette are asked, about 0.79 grid x grid per
    view); resolution: meshing resolution (voxels along the longest side of the
    object's box); label, description: as the Blender panel shows them."""

    views: int
    grid: int
    resolution: int
    label: str
    description: str


QUALITY_PRESETS: dict[str, QualityPreset] = {
    "draft": QualityPreset(12, 44, 64, "Draft", "Fewest rays and a coarse mesh (fastest)"),
    "normal": QualityPreset(16, 46, 96, "Normal", "The default balance of detail and time"),
    "high": QualityPreset(32, 64, 128, "High", "Most rays and the finest mesh (slowest)"),
}
#: Preset names, fastest first.
QUALITIES: tuple[str, ...] = tuple(QUALITY_PRESETS)
DEFAULT_QUALITY = "normal"
