"""Reconstruction quality presets: the one table every interface reads (stdlib only).

The CLI, the worker protocol, the Blender add-on (whose Python has no torch) and the
reconstructor all take their preset names and settings from :data:`QUALITY_PRESETS`.
"""

from __future__ import annotations

from typing import NamedTuple


class QualityPreset(NamedTuple):
    """views: evenly spread view directions; grid: rays per side of each view's
    orthographic ray grid (grid x grid rays per view); resolution: meshing resolution
    (voxels per side of the domain); label, description: as the Blender panel shows them."""

    views: int
    grid: int
    resolution: int
    label: str
    description: str


QUALITY_PRESETS: dict[str, QualityPreset] = {
    "draft": QualityPreset(12, 48, 64, "Draft", "Fewest rays and a coarse mesh (fastest)"),
    "normal": QualityPreset(20, 64, 96, "Normal", "The default balance of detail and time"),
    "high": QualityPreset(42, 96, 128, "High", "Most rays and the finest mesh (slowest)"),
}
#: Preset names, fastest first.
QUALITIES: tuple[str, ...] = tuple(QUALITY_PRESETS)
DEFAULT_QUALITY = "normal"
