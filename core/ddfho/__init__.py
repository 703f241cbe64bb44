"""ddfho: hand-held object reconstruction from one RGB image and a posed hand (DDF-HO).

The library is pure Python/torch; only :mod:`ddfho.render` imports Blender's ``bpy``.
Units are metres throughout; conventions are documented in ``docs/conventions.md``.
"""

__version__ = "0.1.0"

from ddfho.errors import DdfhoError

__all__ = ["DdfhoError", "__version__"]
