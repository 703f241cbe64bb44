"""The eight ObMan object categories and their hand-held size ranges.

ObMan takes its objects from eight ShapeNet categories; ddfho builds procedural
stand-ins for each.  ``SIZE_RANGES`` bounds the *largest* bounding-box extent of an
object of each category, in metres, chosen so that one adult hand can hold it.
"""

from __future__ import annotations

from ddfho.errors import DdfhoError

#: ObMan's categories; "remote" is ObMan's "remote control".
CATEGORIES: tuple[str, ...] = ("bottle", "bowl", "camera", "can", "cellphone", "jar", "knife", "remote")

#: Allowed range (metres) of each category's largest bounding-box extent.
SIZE_RANGES: dict[str, tuple[float, float]] = {
    "bottle": (0.15, 0.30),
    "bowl": (0.10, 0.22),
    "camera": (0.09, 0.15),
    "can": (0.09, 0.17),
    "cellphone": (0.12, 0.17),
    "jar": (0.08, 0.18),
    "knife": (0.15, 0.30),
    "remote": (0.13, 0.24),
}

#: Range (metres) used to rescale a user mesh whose category is unknown.
GENERIC_SIZE_RANGE: tuple[float, float] = (0.08, 0.25)

#: Other spellings accepted wherever a category name is read.
ALIASES: dict[str, str] = {
    "remote_control": "remote",
    "remote control": "remote",
    "remote-control": "remote",
    "remotecontrol": "remote",
    "phone": "cellphone",
    "cell_phone": "cellphone",
    "mobile_phone": "cellphone",
    "cellular_telephone": "cellphone",
}


def match_category(name: str) -> str | None:
    """The canonical category for ``name`` (case-insensitive, aliases allowed), or None."""
    key = str(name).strip().lower()
    if key in CATEGORIES:
        return key
    return ALIASES.get(key)


def canonical_category(name: str) -> str:
    """Like :func:`match_category` but raises :class:`DdfhoError` for an unknown name."""
    if not isinstance(name, str):
        raise DdfhoError(f"object category must be a string, got {type(name).__name__}; use one of {', '.join(CATEGORIES)}")
    category = match_category(name)
    if category is None:
        raise DdfhoError(f"unknown object category '{name}'; use one of {', '.join(CATEGORIES)} (or 'remote_control')")
    return category
